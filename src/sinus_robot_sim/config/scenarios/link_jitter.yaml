# A jittery master link: from 1 s to 2 s each setpoint is late by a uniform 0 .. 20 ms
# (seeded). 20 ms is ten 2 ms periods, so setpoints overtake one another (real time:
# reordered; lock-step: older ones superseded, ticks without a new one), but it stays
# below the controller's 30 ms setpoint timeout: a communication warning, no hold. The
# robot itself is healthy (no joint faults).
description: master link jitter of 0..20 ms from 1 s to 2 s (normal robot)
trajectory: sinus_access
duration_s: 3.0
faults: []
link:
  - {kind: jitter, onset_s: 1.0, end_s: 2.0, jitter_s: 0.02}
