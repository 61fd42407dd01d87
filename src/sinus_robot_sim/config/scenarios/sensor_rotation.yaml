# The rotation encoder reads 0.05 rad (2.9 deg) too much from t = 1 s. With the module
# nearly straight in 1-3 s the tip lies ~1.3 mm off the rotation axis, so the tip moves
# only ~0.07 mm; the joint error is the full 0.05 rad.
# Tip error under FLC ~0.06 mm mean against ~0.01 mm normally (in-process check).
description: sensor fault on rotation (encoder bias +0.05 rad) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: encoder_bias
    joint: rotation
    onset_s: 1.0
    magnitude: 0.05
