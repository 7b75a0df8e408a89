# A real CubeOrange flight log (../shared/data/px4_ulog/sample_log_small.ulg, from pyulog's tests;
# BSD-3): about 6 s of sensor_combined at 205 Hz around a short hop, 32 GPS fixes. Its PX4 quirks
# are handled by the reader (sensor_baro in hPa, a dropped stretch of the IMU, a local-only EKF2
# position); the estimate's attitude is compared with EKF2's.
name: px4-cubeorange
description: "a real CubeOrange ULog, a 6 s hop: ULog sensors, heading from the magnetometer, beside EKF2 (needs ../shared/data)"
duration_s: 6.3
truth: {source: recorded}
imu:
  file: ../../../shared/data/px4_ulog/sample_log_small.ulg
  format: ulog
  grade: commercial_mems
baro: {enabled: true}
mag: {enabled: true}
filter:
  model: psi15
  init: align
  aiding: [baro]
  zupt: true
