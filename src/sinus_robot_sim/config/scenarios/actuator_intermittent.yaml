# Intermittent actuator fault (a loose connector in the drive's current feedback): the
# deflection drive adds +0.0012 N*m (30 % of max_torque) for 0.3 s, works for 0.3 s, and
# so on from t = 1 s. Tip error under FLC ~4.4 mm mean over 1-3 s (in-process check).
description: intermittent actuator bias +0.0012 N*m on deflection, 0.3 s on / 0.3 s off from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_bias
    joint: deflection
    onset_s: 1.0
    magnitude: 0.0012
    intermittent: {on_s: 0.3, off_s: 0.3}
