# Paper fig. 11-15: as the uncompensated case, with the deterministic biases removed by the
# sensor error model before the INS.
extends: flight.yaml
name: paper-gnss-mems-compensated
imu: {grade: summit_65210a}
ins: {compensation: bias}
filter: {model: simplified9}
