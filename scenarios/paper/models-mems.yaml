# The flight used to compare the filter models on the MEMS IMU (the paper's claim: the
# simplified model, eq. 4-6, loses nothing against the full psi-angle model, eq. 3, and costs
# less). `make paper` runs it with filter.model simplified9, psi9 and psi15.
extends: gnss-mems-compensated.yaml
name: paper-models-mems
description: "Li & Landry: the flight for comparing filter models (simplified9, psi9, psi15) on the MEMS IMU"
gnss: {outages: [{start_s: 100, end_s: 160}]}
filter: {model: simplified9}
