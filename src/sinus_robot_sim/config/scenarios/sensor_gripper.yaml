# The gripper's joint torque sensor reads +0.002 N*m (50 % of the gripper's 0.004 N*m
# max_torque) from t = 1 s. The FLC does not read the torque sensor and the jaw does not
# move the tip, so the tip error is unchanged: a pure diagnosis case (torque channel).
description: sensor fault on the gripper's joint torque sensor (bias +0.002 N*m) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: torque_bias
    joint: gripper
    onset_s: 1.0
    magnitude: 0.002
