# ArduPilot in the loop: ArduPlane's SITL flies a c172x in JSBSim through its JSON simulator
# interface, on the harness's sensors: it takes off from runway 09 of a 50 m high airfield, flies
# a left-hand circuit of five waypoints, loses GNSS for 60 s on the downwind leg, and lands on a
# 3 deg approach. ArduPilot's EKF3 gets the harness's tactical IMU in the JSON frames and its
# receiver's fixes as GPS_INPUT; the harness's own filter runs on the same samples, and both are
# graded against the truth (autopilot_nav.csv, summary.json autopilot). Needs an ArduPlane SITL
# binary: autopilot.ardupilot.binary or HARNESS_ARDUPILOT (docs/ardupilot.md).
name: ardupilot-circuit
description: "ArduPlane flies a c172x circuit in JSBSim on the harness's sensors; EKF3 graded beside ours"
seed: 1
duration_s: 640
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 50, heading_deg: 90, on_ground: true}
  manoeuvres:
    - {type: takeoff, climb_m: 60}
    - type: route
      waypoints:
        - {lat_deg: 45.500000, lon_deg: -73.574000, alt_m: 200}
        - {lat_deg: 45.500000, lon_deg: -73.548777, alt_m: 300}
        - {lat_deg: 45.526992, lon_deg: -73.548777, alt_m: 350}
        - {lat_deg: 45.526992, lon_deg: -73.651223, alt_m: 350}
        - {lat_deg: 45.500000, lon_deg: -73.651223, alt_m: 280}
    - {type: approach, glide_deg: 3, touchdown_m: 300}
    - {type: land}
autopilot:
  type: ardupilot
  ardupilot: {params: ardupilot-circuit.parm}
imu:
  grade: tactical
  rate_hz: 200
gnss:
  enabled: true
  rate_hz: 5
  outages: [{start_s: 300, end_s: 360}]
filter:
  model: psi15
