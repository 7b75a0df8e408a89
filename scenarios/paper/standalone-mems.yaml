# Paper fig. 3-5: the MEMS IMU of Table 3 (Summit Instruments 65210A) alone, no GNSS aiding and
# no compensation: the free INS diverges.
extends: flight.yaml
name: paper-standalone-mems
description: "Li & Landry fig. 3-5: the free MEMS INS, no GNSS, no compensation: it diverges"
imu: {grade: summit_65210a}
gnss: {enabled: false}
ins: {compensation: none}
filter: {model: none}
