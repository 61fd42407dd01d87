# Incipient sensor fault: the translation encoder drifts at +0.5 mm/s from t = 1 s (a
# slipping encoder coupling), reaching 1 mm of error at the end of the run.
# Tip error under FLC grows from 0 to 1.0 mm, 0.5 mm mean over 1-3 s (in-process check).
description: incipient sensor fault on translation (encoder drift +0.5 mm/s) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: encoder_drift
    joint: translation
    onset_s: 1.0
    magnitude: 0.0005
