# Incipient actuator fault: a bias on the deflection drive growing linearly from 0 at
# t = 1 s to 0.0016 N*m (40 % of its 0.004 N*m max_torque) at t = 2 s, then held.
# Tip error under FLC ~7.7 mm mean over 1-3 s, rising through the ramp (in-process check).
description: incipient actuator bias on deflection, ramped 0 -> 0.0016 N*m over 1 s from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_bias
    joint: deflection
    onset_s: 1.0
    magnitude: 0.0016
    profile: incipient
    ramp_s: 1.0
