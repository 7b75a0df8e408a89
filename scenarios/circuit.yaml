# A whole flight: a c172x at rest on runway 09 of a 50 m high airfield taxis onto the runway,
# takes off, flies a left-hand traffic circuit at 300 m above the field, descends on a 3 deg
# glide path, lands, rolls out braking to a stop and taxis off to the south. Tactical IMU at
# 100 Hz, GNSS at 1 Hz, filter psi15 with ZUPTs while the aircraft stands still.
name: circuit
description: "a whole c172x flight: taxi, takeoff, traffic circuit, 3 deg approach, landing, rollout and taxi off"
seed: 1
duration_s: 620
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 50, heading_deg: 90, on_ground: true}
  manoeuvres:
    - {type: taxi, heading_deg: 90, distance_m: 60, speed_mps: 4}
    - {type: takeoff, climb_m: 150}
    - {type: climb, alt_m: 350, rate_mps: 3}
    - {type: turn, heading_deg: 0, bank_deg: 20, direction: left}
    - {type: hold, duration_s: 30}
    - {type: turn, heading_deg: 270, bank_deg: 20, direction: left}
    - {type: hold, duration_s: 120}
    - {type: descend, alt_m: 250, rate_mps: 3}
    - {type: turn, heading_deg: 180, bank_deg: 20, direction: left}
    - {type: hold, duration_s: 20}
    - {type: turn, heading_deg: 90, bank_deg: 20, direction: left}
    - {type: approach, glide_deg: 3, touchdown_m: 300}
    - {type: land, brake: 0.6}
    - {type: taxi, heading_deg: 180, distance_m: 40, speed_mps: 3}
imu:
  grade: tactical
  rate_hz: 100
gnss:
  enabled: true
  rate_hz: 1
ins:
  compensation: none
filter:
  model: psi15
  zupt: true
