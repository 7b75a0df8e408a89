# What the harness adds to JSBSim's bundled 737: autopilot gains for a jet (keys: harness/truth/aircraft.py).
#
# The climb-rate loop commands pitch per m/s of climb-rate error; a given pitch change moves the
# climb rate by the true airspeed, so the c172x's gains (0.03, 0.01) make a loop several times
# stiffer at the 737's speeds: at 9000 m and 250 kt it porpoised (pitch -5 to +12 deg every few
# seconds in a level hold). Scaled to its speed, the hold is steady (0.3 deg peak to peak);
# measured by flying hold, climb, turn, s-turns, descent, hold at 250-300 kt, 1000-9000 m.
# It trims from about 200 kt (calibrated) at 1000 m; below that JSBSim's trim fails, so its own
# trim point, used when a scenario gives no speed, is 250 kt. roll_ki 1.0: with the c172x's 0.3
# its S-turns were 2.1 deg off; now turns and S-turns hold their bank within 0.4 deg, holds
# their heading within 0.2 deg.
imu_lever_arm_m: [0.0, 0.0, 0.0]
gnss_lever_arm_m: [0.0, 0.0, 0.0]
stall_speed_kts: 130
autopilot:
  climb_kp: 0.008
  climb_ki: 0.003
  roll_ki: 1.0
trim: {speed_kts: 250, alt_m: 1000}
