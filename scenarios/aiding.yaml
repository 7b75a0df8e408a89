# An aircraft's aiding sensors: a c172x in an 8 m/s wind from 300 deg flies two full turns to the
# right, then a long straight leg east with a 60 s GNSS outage in it. Commercial MEMS IMU at
# 100 Hz, GNSS at 1 Hz; a barometric altimeter, a magnetometer (the World Magnetic Model's
# field: -13.6 deg of declination here) and air data; filter psi15 aided by baro height (with a
# baro-bias state), magnetic heading and true airspeed (with wind states).
name: aiding
description: "baro, magnetometer and air data (TAS, alpha, beta) through a 60 s GNSS outage in wind; commercial MEMS"
seed: 1
duration_s: 420
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 1000, heading_deg: 90, speed_kts: 100}
  environment:
    wind: {from_deg: 300, speed_mps: 8}
    atmosphere: {delta_t_k: 10, sea_level_pressure_pa: 101800}
  manoeuvres:
    - {type: hold, duration_s: 40}
    - {type: turn, heading_deg: 270, bank_deg: 25, direction: right}
    - {type: turn, heading_deg: 90, bank_deg: 25, direction: right}
    - {type: turn, heading_deg: 270, bank_deg: 25, direction: right}
    - {type: turn, heading_deg: 90, bank_deg: 25, direction: right}
    - {type: hold, duration_s: 600}
imu:
  grade: commercial_mems
  rate_hz: 100
gnss:
  enabled: true
  rate_hz: 1
  outages: [{start_s: 300, end_s: 360}]
baro: {enabled: true}
mag: {enabled: true}
airdata: {enabled: true}
filter:
  model: psi15
  aiding: [baro, mag, airspeed]
