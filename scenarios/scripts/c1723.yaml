# Replays the bundled JSBSim script scripts/c1723.xml as it is (its own aircraft and dt), with the
# default sensors (tactical IMU, 1 Hz GNSS) and filter (psi15).
name: script-c1723
description: "JSBSim's bundled script c1723.xml replayed as it is, default sensors and filter"
seed: 1
duration_s: 200
truth:
  source: jsbsim
  script: scripts/c1723.xml
imu:
  grade: tactical
  rate_hz: 120
gnss:
  enabled: true
  rate_hz: 1
filter:
  model: psi15
