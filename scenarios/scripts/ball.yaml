# Replays the bundled JSBSim script scripts/ball.xml as it is (its own aircraft and dt), with the
# default sensors (tactical IMU, 1 Hz GNSS) and filter (psi15).
name: script-ball
description: "JSBSim's bundled script ball.xml (a falling ball) replayed as it is, default sensors and filter"
seed: 1
duration_s: 300
truth:
  source: jsbsim
  script: scripts/ball.xml
imu:
  grade: tactical
  rate_hz: 100
gnss:
  enabled: true
  rate_hz: 1
filter:
  model: psi15
