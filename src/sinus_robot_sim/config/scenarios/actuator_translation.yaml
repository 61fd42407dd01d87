# Translation drive adds +0.008 N*m (50 % of its 0.016 N*m max_torque, plant.yaml) to every
# command from t = 1 s: a current-sensor offset in the drive. The insertion is under way.
# The integral action recovers after a transient: tip error under FLC 2.7 mm peak,
# 0.29 mm mean over 1-3 s against ~0.01 mm normally (in-process check).
description: actuator bias +0.008 N*m (50 % of max_torque) on translation from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_bias
    joint: translation
    onset_s: 1.0
    magnitude: 0.008
