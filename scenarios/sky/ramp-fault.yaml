# A slow ramp on one satellite during an approach: the circuit's whole c172x flight with raw
# GNSS, and from 440 s (on the 3 deg glide path) PRN 14's pseudorange drifts at 0.5 m/s until
# the touchdown. The receiver's snapshot RAIM/FDE watches every epoch (integrity.csv); tightly
# coupled, the filter tests each satellite's innovations too (filter.integrity innovation).
# Compare: --set filter.integrity=none (the receiver's RAIM alone), innovation,
# solution_separation (with --set filter.zupt=false); and --set filter.coupling=loose (the
# filter refuses the fixes its receiver could not clear).
name: sky-ramp-fault
description: "0.5 m/s ramp on PRN 14 on the approach: snapshot RAIM and the tight filter's innovation monitor"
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
  mode: pseudorange
  rate_hz: 1
  pseudorange:
    elevation_weighting: true
  faults:
    - {prn: 14, kind: ramp, start_s: 440, end_s: 515, rate_mps: 0.5}
filter:
  model: psi15
  zupt: true
  coupling: tight
  integrity: innovation
integrity: {p_fa: 1.0e-5, p_md: 1.0e-3, alert_limit_h_m: 40, alert_limit_v_m: 50}
