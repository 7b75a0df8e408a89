# A real ArduCopter 3.3 flight (../shared/data/ardupilot_dataflash/log171.bin, from
# dronekit-la-testdata; CC BY-SA 3.0), read from its DataFlash log: IMU at 50 Hz (filtered samples),
# GPS at 5 Hz, barometer; the filter's estimate beside the autopilot's EKF (EKF1). The run ends
# before the log's last seconds, where the copter tumbles (rates of 35 rad/s, 10 g).
name: ardupilot-copter
description: "a real ArduCopter DataFlash log: 50 Hz IMU, 5 Hz GPS, baro, beside ArduPilot's EKF (needs ../shared/data)"
duration_s: 150
truth: {source: recorded}
imu:
  file: ../../../shared/data/ardupilot_dataflash/log171.bin
  format: dataflash
  grade: commercial_mems
  time_offset_s: auto          # the GPS's latency (ArduPilot's EKF assumes 0.2 s): found 0.28 s
gnss:
  vel_sigma_mps: [0.3, 0.3, 0.5]    # GPS messages of ArduPilot 3.3 carry no accuracies
baro: {enabled: true, rate_hz: 10, noise_pa: 10}
filter:
  model: psi15
  init: align
  aiding: [baro]
