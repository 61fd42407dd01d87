# The deflection drive's torque drifts upward at 0.001 N*m/s (25 % of its 0.004 N*m
# max_torque per second; 50 % after 2 s) from t = 1 s: a thermally drifting current loop.
# The FLC's small authority on the light module cannot follow: tip error ~6 mm mean,
# 14 mm at the end of the run (in-process check).
description: actuator drift +0.001 N*m/s on deflection from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_drift
    joint: deflection
    onset_s: 1.0
    magnitude: 0.001
