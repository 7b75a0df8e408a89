# The reference flight of the paper scenarios (Li & Landry fig. 2: a few kilometres of climbing,
# turning and level flight): a c172x at 100 kts, 5 minutes, about 15 km. The GNSS blockage of
# the outage scenarios (100-160 s) covers a level turn and the roll-out after it.
# Every file in scenarios/paper/ extends this one.
name: paper-flight
description: "the paper scenarios' reference flight: a c172x at 100 kts for 5 minutes"
seed: 1
duration_s: 300
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 800, heading_deg: 45, speed_kts: 100}
  manoeuvres:
    - {type: hold, duration_s: 20}
    - {type: climb, alt_m: 1000, rate_mps: 4}
    - {type: turn, heading_deg: 180, bank_deg: 25, direction: right}
    - {type: hold, duration_s: 15}
    - {type: turn, heading_deg: 300, bank_deg: 30, direction: right}
    - {type: s_turns, bank_deg: 20, half_period_s: 12, count: 2}
    - {type: descend, alt_m: 850, rate_mps: 3}
    - {type: hold, duration_s: 300}
imu:
  rate_hz: 100
gnss:
  enabled: true
  rate_hz: 1
  outages: []
