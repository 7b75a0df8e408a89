# What the harness adds to JSBSim's bundled c182 (keys: harness/truth/aircraft.py).
#
# With the c172x's roll loop (roll_kp 2, roll_ki 0.3) the c182 held 31.8 deg in a 30 deg turn and
# its S-turns came out 3.4 deg off: its ailerons need more integral to hold a bank against its
# roll stability. With these: 0.9 deg in turns and S-turns, 0.8 deg of heading in holds
# (measured at 100 kts, 1000 m: a 30 deg turn, 20 deg S-turns, a 25 deg turn, holds between).
imu_lever_arm_m: [0.0, 0.0, 0.0]
gnss_lever_arm_m: [0.0, 0.0, 0.0]
stall_speed_kts: 50
autopilot:
  roll_kp: 3.0
  roll_ki: 1.0
