# The default scenario: a c172x flight of about 10 minutes starting airborne, with climbs,
# level turns both ways, S-turns and a descent; tactical IMU at 100 Hz, GNSS at 1 Hz with one
# 60 s outage, filter psi15.
name: default
description: "10 minutes of c172x climbs, turns, S-turns and a descent; tactical IMU, 1 Hz GNSS, one 60 s outage"
seed: 1
duration_s: 600
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 1000, heading_deg: 90, speed_kts: 100}
  manoeuvres:
    - {type: hold, duration_s: 30}
    - {type: climb, alt_m: 1200, rate_mps: 3}
    - {type: turn, heading_deg: 0, bank_deg: 25, direction: left}
    - {type: hold, duration_s: 30}
    - {type: turn, heading_deg: 180, bank_deg: 30, direction: right}
    - {type: s_turns, bank_deg: 20, half_period_s: 15, count: 3}
    - {type: roll_doublet, bank_deg: 30, duration_s: 6}
    - {type: descend, alt_m: 900, rate_mps: 3}
    - {type: turn, heading_deg: 90, bank_deg: 20, direction: left}
    - {type: hold, duration_s: 600}
imu:
  grade: tactical
  rate_hz: 100
gnss:
  enabled: true
  rate_hz: 1
  outages: [{start_s: 300, end_s: 360}]
ins:
  compensation: none
filter:
  model: psi15
