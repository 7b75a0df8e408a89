# Navigation in the loop: a c172x takes off from runway 09 of a 50 m high airfield, flies a
# left-hand circuit of four track-to-fix legs to RNP 0.3 (climb-out, crosswind, downwind, base),
# turns onto the final approach (RNP 0.3, 3 deg glide path) and lands, its autopilot flying on the
# navigator's estimate (autopilot.flies_on: estimate). path.csv and summary.json's path block give
# the total system error and its parts, navigation system error and flight technical error.
name: route
description: "a c172x circuit of four RNP 0.3 legs and an RNP 0.3 approach, flown on the estimate"
seed: 1
duration_s: 560
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 50, heading_deg: 90, on_ground: true}
  manoeuvres:
    - {type: takeoff, climb_m: 150}
    - type: route
      rnp_nm: 0.3
      waypoints:
        - {lat_deg: 45.500000, lon_deg: -73.587194, alt_m: 200}
        - {lat_deg: 45.500000, lon_deg: -73.548777, alt_m: 300}
        - {lat_deg: 45.526992, lon_deg: -73.548777, alt_m: 350}
        - {lat_deg: 45.526992, lon_deg: -73.651223, alt_m: 350}
        - {lat_deg: 45.500000, lon_deg: -73.651223, alt_m: 280}
    - {type: approach, glide_deg: 3, touchdown_m: 300, rnp_nm: 0.3}
    - {type: land, brake: 0.6}
autopilot:
  flies_on: estimate
imu:
  grade: tactical
  rate_hz: 100
gnss:
  enabled: true
  rate_hz: 1
filter:
  model: psi15
  zupt: true
