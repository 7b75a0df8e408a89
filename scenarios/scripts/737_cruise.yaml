# Replays the bundled JSBSim script scripts/737_cruise.xml as it is (its own aircraft and dt), with the
# default sensors (tactical IMU, 1 Hz GNSS) and filter (psi15).
name: script-737_cruise
description: "JSBSim's bundled script 737_cruise.xml replayed as it is, default sensors and filter"
seed: 1
duration_s: 100
truth:
  source: jsbsim
  script: scripts/737_cruise.xml
imu:
  grade: tactical
  rate_hz: 120
gnss:
  enabled: true
  rate_hz: 1
filter:
  model: psi15
