# Healthy identification data over the operating range the other scenarios use: the
# sinus-access manoeuvre (insertion, rotation, bending from 0.05 rad to pi, grasp) with the
# same PRBS torque dither as `multisine` (about 1 % of each motor's max_torque), so the
# identified model has seen the configurations it is used in. `make model` fits the
# shipped model on this run and the multisine run together.
description: sinus-access manoeuvre plus PRBS torque dither, no faults (identification data)
trajectory: sinus_access
duration_s: 20.0
dither_nm: [1.6e-4, 8.0e-5, 4.0e-5, 4.0e-5]
faults: []
