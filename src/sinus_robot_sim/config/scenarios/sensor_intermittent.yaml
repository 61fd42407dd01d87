# Intermittent sensor fault (a flaky encoder line): the translation encoder reads 1 mm
# too much for 0.3 s, correctly for 0.3 s, and so on from t = 1 s.
# Tip error under FLC jumps between ~0.01 and 1 mm, 0.63 mm mean over 1-3 s
# (in-process check).
description: intermittent encoder bias +1 mm on translation, 0.3 s on / 0.3 s off from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: encoder_bias
    joint: translation
    onset_s: 1.0
    magnitude: 0.001
    intermittent: {on_s: 0.3, off_s: 0.3}
