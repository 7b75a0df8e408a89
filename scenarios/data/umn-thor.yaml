# A real fixed-wing UAV flight (University of Minnesota "Thor", 10 Oct 2012, 696 s; MIT licence,
# ../shared/data/umn_thor): its 50 Hz IMU, 1 Hz GPS, static pressure and airspeed, read from the
# flight computer's .mat file (imu.format umn_mat). The filter aligns itself (levelled, heading
# from the GPS course once flying), is aided by the recorded barometer and airspeed and scored
# against the GPS at its fixes; the onboard 15-state filter's solution, in the same file, goes
# to autopilot_nav.csv and summary.json autopilot. The GPS is withheld for 30 s in flight.
name: umn-thor
description: "a real fixed-wing UAV (UMN Thor): 50 Hz IMU, 1 Hz GPS, recorded baro and airspeed, a 30 s GPS outage (needs ../shared/data)"
duration_s: 696
truth:
  source: recorded
  # its GPS fixes as the reference: graded at the fixes (between them the straight line is not the flight)
  file: ../../../shared/data/umn_thor/thor_flight75_WaypointTracker_150squareWaypointNew_2012_10_10.mat
imu:
  file: ../../../shared/data/umn_thor/thor_flight75_WaypointTracker_150squareWaypointNew_2012_10_10.mat
  format: umn_mat
  grade: commercial_mems
  # the GPS's fixes reach the flight computer late: estimated from the load factor (0.089 s; calibration.py)
  time_offset_s: auto
gnss:
  # the log gives no accuracies: a 2012 single-frequency receiver's
  pos_sigma_m: [2.5, 2.5, 5]
  vel_sigma_mps: [0.3, 0.3, 0.5]
  outages: [{start_s: 200, end_s: 230}]
baro: {enabled: true, rate_hz: 5, noise_pa: 20}
# a pitot alone as far as the filter is told (the file's angle of attack and sideslip come from a
# five-hole probe whose calibration it does not hold); its noise as the filter is told it
airdata: {enabled: true, rate_hz: 5, vanes: false, airspeed_noise_mps: 1.0}
filter:
  model: psi15
  init: align
  # the magnetometer is left out: its heading scatters by tens of degrees in flight (the motor's
  # field), which the README's table shows; mag.csv is not written
  aiding: [baro, airspeed]
