# The airframe hides the sky in a bank: a c172x flies S-turns at 40 deg of bank with its GNSS
# antenna on the cabin roof; satellites below the wing plane tilted up by the aircraft's margin
# (5 deg, aircraft/<name>/harness.yaml gnss_mask_margin_deg) are lost on the high wing's side and
# come back as it rolls out (gnss_raw.csv's mask column, plots/sky.png). Raw GNSS with the
# broadcast ionosphere and the troposphere removed by the receiver, elevation-weighted noise;
# commercial MEMS IMU at 100 Hz, filter psi15, loosely coupled (--set filter.coupling=tight).
name: sky-banked-s-turns
description: "tight coupling while the airframe hides satellites in 40 deg banks; multipath per channel"
seed: 1
duration_s: 200
truth:
  source: jsbsim
  aircraft: c172x
  rate_hz: 200
  initial: {lat_deg: 45.5, lon_deg: -73.6, alt_m: 1000, heading_deg: 90, speed_kts: 100}
  manoeuvres:
    - {type: hold, duration_s: 30}
    - {type: s_turns, bank_deg: 40, half_period_s: 20, count: 6}
    - {type: hold, duration_s: 600}
imu:
  grade: commercial_mems
  rate_hz: 100
gnss:
  enabled: true
  mode: pseudorange
  rate_hz: 1
  pseudorange:
    elevation_weighting: true
    iono_residual_fraction: 0.1
filter:
  model: psi15
  coupling: loose
