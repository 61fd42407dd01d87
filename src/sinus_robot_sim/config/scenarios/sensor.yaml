# The paper's sensor-fault condition: the deflection encoder reads 0.04 rad (2.3 deg) too
# much from t = 1 s. The controller tracks the biased reading, so the module bends 0.04 rad
# less than asked: about 1 mm at the tip with the nearly straight module of 1-3 s.
# Tip error under FLC ~1.0 mm mean over 1-3 s against ~0.01 mm normally (in-process check).
description: sensor fault on deflection (encoder bias +0.04 rad) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: encoder_bias
    joint: deflection
    onset_s: 1.0
    magnitude: 0.04
