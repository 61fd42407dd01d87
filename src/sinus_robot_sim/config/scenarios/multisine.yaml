# Healthy excitation for system identification (paper section 2.2): the multi-sine
# setpoint moves every joint over its range (the slow, configuration-dependent part of the
# dynamics), and the controller adds a pseudo-random binary torque dither independent of
# its feedback (the fast, inertial part, which a smooth closed-loop run leaves
# unidentifiable). The dither is about 1 % of each motor's max_torque (config/plant.yaml):
# it moves the joints by well under a millimetre or a few milliradians.
description: multi-sine setpoint plus PRBS torque dither on all four joints, no faults
trajectory: multisine
duration_s: 30.0
dither_nm: [1.6e-4, 8.0e-5, 4.0e-5, 4.0e-5]
faults: []
