# Paper fig. 6-10: INS/GNSS with the MEMS IMU; the filter (the paper's simplified model, eq. 4-6)
# handles the random noise; the biases are not compensated.
extends: flight.yaml
name: paper-gnss-mems-uncompensated
description: "Li & Landry fig. 6-10: INS/GNSS with the MEMS IMU, biases not compensated"
imu: {grade: summit_65210a}
ins: {compensation: none}
filter: {model: simplified9}
