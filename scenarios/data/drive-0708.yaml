# A real car drive (../shared/data/rtklibexplorer/drive_0708, BSD-3): a consumer MEMS IMU at
# 100 Hz and a u-blox RTK solution at 4 Hz. The filter runs on the recorded IMU (no error model
# added), aligns itself (levelled at rest, heading from GNSS velocity once moving) and is
# scored against the RTK fixed solution; GNSS is withheld for 15 s every 60 s.
name: drive-0708
description: "a real car drive: consumer MEMS IMU at 100 Hz, u-blox RTK at 4 Hz (needs ../shared/data)"
duration_s: 600
truth:
  source: recorded
  file: ../../../shared/data/rtklibexplorer/drive_0708/gnss_1934_sf.pos     # RTK fixed epochs as reference
  lever_arm_m: [0, -0.05, -0.65]      # ... of the GNSS antenna: moved to the IMU before grading
imu:
  file: ../../../shared/data/rtklibexplorer/drive_0708/imu_1934.csv
  format: rtklibexplorer
  # the published offset (-0.125 s) plus 0.32 s found by matching the gyro's yaw rate with the
  # GNSS course rate (the tag-file timing leaves a latency); the course from the file's velocities
  # re-timed (they lag its positions by 0.135 s: gnss.velocity_lag_s auto), which had made it 0.48 s
  time_offset_s: 0.195
  mounting_rpy_deg: [[180, 0, 180], [0, -6.79, 5.35]]     # IMU -> body, as published
  lever_arm_m: [0, 0, -0.65]
  grade: commercial_mems
  # what the filter is told of this part: the published noise (0.0038 deg/s/sqrt(Hz), 70 ug/sqrt(Hz));
  # biases unknown (turn-on sigmas), 0.5 % scale factors and 5 mrad misalignments
  gyro:
    bias_dph: [0, 0, 0]
    bias_turnon_dph: [360, 360, 360]
    bias_instability_dph: [36, 36, 36]
    noise_dph_rthz: 13.7
    scale_factor_ppm: [5000, 5000, 5000]
    misalignment_mrad: [[0, 5, 5], [5, 0, 5], [5, 5, 0]]
    g_sensitivity_dph_per_g: [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    pulse_weight_arcsec: 0
  accel:
    bias_ug: [0, 0, 0]
    bias_turnon_ug: [20000, 20000, 20000]
    bias_instability_ug: [2000, 2000, 2000]
    noise_ug_rthz: 70
    scale_factor_ppm: [5000, 5000, 5000]
    misalignment_mrad: [[0, 5, 5], [5, 0, 5], [5, 5, 0]]
    pulse_weight_mps: 0
gnss:
  file: ../../../shared/data/rtklibexplorer/drive_0708/gnss_1934_sf.pos
  lever_arm_m: [0, -0.05, -0.65]
  outages: [{start_s: 60, end_s: 75}, {start_s: 120, end_s: 135}, {start_s: 180, end_s: 195},
            {start_s: 240, end_s: 255}, {start_s: 300, end_s: 315}, {start_s: 360, end_s: 375},
            {start_s: 420, end_s: 435}, {start_s: 480, end_s: 495}]
filter:
  model: psi15
  init: align
  initial_sigma: {att_deg: [2, 2, 5]}
  zupt: true                 # zero-velocity updates while the car stands
