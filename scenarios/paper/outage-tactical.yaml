# Paper fig. 20: the same blockage with a tactical-grade IMU (Table 1, Tactic).
extends: outage-mems.yaml
name: paper-outage-tactical
imu: {grade: tactical}
