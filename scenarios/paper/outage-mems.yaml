# Paper fig. 16-19: the compensated MEMS case with GNSS blocked from 100 s to 160 s.
extends: gnss-mems-compensated.yaml
name: paper-outage-mems
description: "Li & Landry fig. 16-19: compensated MEMS INS/GNSS with GNSS blocked from 100 to 160 s"
gnss: {outages: [{start_s: 100, end_s: 160}]}
