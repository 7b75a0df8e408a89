# Paper fig. 20: the same blockage with a tactical-grade IMU (Table 1, Tactic).
extends: outage-mems.yaml
name: paper-outage-tactical
description: "Li & Landry fig. 20: the same 100-160 s blockage with a tactical-grade IMU"
imu: {grade: tactical}
