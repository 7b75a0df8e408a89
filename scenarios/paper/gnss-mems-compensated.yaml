# Paper fig. 11-15: as the uncompensated case, with the deterministic biases removed by the
# sensor error model before the INS.
extends: flight.yaml
name: paper-gnss-mems-compensated
description: "Li & Landry fig. 11-15: INS/GNSS with the MEMS IMU, biases compensated"
imu: {grade: summit_65210a}
ins: {compensation: bias}
filter: {model: simplified9}
