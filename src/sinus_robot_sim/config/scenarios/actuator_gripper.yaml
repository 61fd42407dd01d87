# The gripper drive loses 80 % of its effectiveness from t = 1 s. The jaw angle does not
# move the tip (kinematics: the tip is the gripper's tip), so this shows in the gripper's
# joint error and in the diagnosis, not in the tip error.
# Gripper joint error 7e-3 rad peak against 3.5e-4 rad normally (in-process check).
description: actuator fault on the gripper (loss of effectiveness 0.8) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_loss
    joint: gripper
    onset_s: 1.0
    magnitude: 0.8
