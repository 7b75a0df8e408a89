# What the harness adds to JSBSim's bundled f16 (keys: harness/truth/aircraft.py).
#
# The first speed of the harness's ladder that trims is 150 kts, deep in the f16's high-alpha
# range, where its pitch swung 11-21 deg peak to peak in a hold. Its own trim point is 300 kts,
# used when a scenario gives no speed; the climb-rate loop is scaled to that speed as the 737's
# is. Measured there: bank within 0.9 deg in turns and S-turns, heading within 0.1 deg in holds.
imu_lever_arm_m: [0.0, 0.0, 0.0]
gnss_lever_arm_m: [0.0, 0.0, 0.0]
trim: {speed_kts: 300, alt_m: 1000}
autopilot:
  pitch_kp: 1.0
  pitch_kd: 0.3
  pitch_ki: 0.2
  climb_kp: 0.008
  climb_ki: 0.003
