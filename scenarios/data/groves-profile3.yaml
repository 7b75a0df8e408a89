# Groves' aircraft motion profile (418 s at 10 km, 200 m/s; ../shared/data/groves, BSD licence)
# as trajectory truth: the IMU is synthesised from it by inverse kinematics, then the tactical
# error model, GNSS with a 60 s outage and the psi15 filter, as for a JSBSim flight.
name: groves-profile3
description: "Groves' 10 km, 200 m/s aircraft profile as trajectory truth; tactical IMU, 60 s outage (needs ../shared/data)"
duration_s: 418
truth:
  source: trajectory
  file: ../../../shared/data/groves/Profile_3.csv
imu: {grade: tactical, rate_hz: 100}
gnss: {rate_hz: 1, outages: [{start_s: 200, end_s: 260}]}
filter: {model: psi15}
