# The deflection encoder scale is 50 % too large from t = 1 s (reading = 1.5 * angle, a
# wrong gear-ratio calibration): at the 0.05 rad bend of 1-3 s the reading is 0.025 rad
# high and the module bends that much less (~0.6 mm at the tip); it would grow with the
# bend of the full manoeuvre.
# Tip error under FLC ~0.4 mm mean over 1-3 s (in-process check).
description: sensor fault on deflection (encoder scale error +50 %) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: encoder_scale
    joint: deflection
    onset_s: 1.0
    magnitude: 0.5
