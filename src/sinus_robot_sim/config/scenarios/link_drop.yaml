# A lossy master link: from 1 s to 2 s each setpoint is lost with probability 0.3
# (seeded), about 150 of the 500 sent. Fifteen losses in a row (the controller's 30 ms
# setpoint timeout at 500 Hz) have a probability of 0.3^15 ~ 1e-8, so the controller
# sees gaps and warns but does not hold. The robot itself is healthy (no joint faults).
description: master link losing 30 % of the setpoints from 1 s to 2 s (normal robot)
trajectory: sinus_access
duration_s: 3.0
faults: []
link:
  - {kind: drop, onset_s: 1.0, end_s: 2.0, probability: 0.3}
