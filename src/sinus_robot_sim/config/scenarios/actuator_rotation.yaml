# The rotation motor's torque sticks at 0.003 N*m (37.5 % of its 0.008 N*m max_torque)
# from t = 1 s whatever the controller commands (a failed drive output stage): the
# module turns away from 0 rad and the controller cannot hold it.
# Rotation runs to its pi stop: tip error under FLC ~1.2 mm (the nearly straight module's
# tip is ~1.3 mm off the axis) against ~0.01 mm normally (in-process check).
description: actuator stuck at 0.003 N*m (37.5 % of max_torque) on rotation from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_stuck
    joint: rotation
    onset_s: 1.0
    magnitude: 0.003
