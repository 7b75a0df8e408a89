# PX4 SITL (../shared/data/px4_ulog/sample_px4_events.ulg, from pyulog's tests; BSD-3): 31 s of a
# simulated vehicle on the ground. Its sensor_combined (250 Hz), GPS, barometer and magnetometer
# from the ULog; standing, the filter takes its heading from the magnetometer, and its estimate is
# compared with EKF2's (vehicle_global_position, vehicle_attitude) in autopilot_nav.csv.
name: px4-sitl
description: "PX4 SITL ULog, a vehicle standing: ULog sensors, heading from the magnetometer, beside EKF2 (needs ../shared/data)"
duration_s: 21.9
truth: {source: recorded}
imu:
  file: ../../../shared/data/px4_ulog/sample_px4_events.ulg
  format: ulog
  grade: commercial_mems
baro: {enabled: true}
mag: {enabled: true}
filter:
  model: psi15
  init: align
  aiding: [baro, mag]
  zupt: true
