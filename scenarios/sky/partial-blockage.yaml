# A partial blockage: the default flight's c172x with raw GNSS, and from 300 to 360 s sky masks
# (terrain to the north and south: a valley running east-west) hide every satellite but three
# low ones to the east and the west, too few for the receiver's own fix. Loosely coupled, the filter coasts on its IMU;
# tightly coupled (--set filter.coupling=tight) it keeps updating with the three. Tactical IMU
# at 100 Hz, filter psi15.
name: sky-partial-blockage
description: "a valley hides all but three satellites for 60 s: loose coasts, tight keeps pseudoranges"
seed: 1
duration_s: 380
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
    - {type: hold, duration_s: 600}
imu:
  grade: tactical
  rate_hz: 100
gnss:
  enabled: true
  mode: pseudorange
  rate_hz: 1
  pseudorange:
    elevation_weighting: true
    sky_mask:
      - {from_deg: 100, to_deg: 280, start_s: 300, end_s: 360}
      - {from_deg: 300, to_deg: 40, start_s: 300, end_s: 360}
filter:
  model: psi15
  coupling: loose
