# The translation encoder freezes at its reading of t = 1 s (a stuck encoder) while the
# insertion goes on. The controller sees no progress and keeps pushing, the module runs
# on to the 40 mm stop: the classic runaway of a stuck position sensor (tip error tens
# of mm under FLC). No magnitude: the reading holds the value it had at onset.
# Tip error under FLC ~25 mm mean over 1-3 s, 36 mm peak (in-process check).
description: sensor fault on translation (encoder stuck at its reading) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: encoder_stuck
    joint: translation
    onset_s: 1.0
