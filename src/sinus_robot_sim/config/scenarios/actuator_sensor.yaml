# The paper's simultaneous condition: the faults of `actuator` and `sensor` together, on
# deflection, same onset t = 1 s: drive bias +0.0012 N*m (30 % of max_torque) and encoder
# bias +0.04 rad. Tip error under FLC ~6.7 mm mean over 1-3 s (in-process check).
description: simultaneous actuator (bias +0.0012 N*m) and sensor (encoder bias +0.04 rad) faults on deflection from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_bias
    joint: deflection
    onset_s: 1.0
    magnitude: 0.0012
  - kind: encoder_bias
    joint: deflection
    onset_s: 1.0
    magnitude: 0.04
