# A slow master link: from 1 s to 2 s every setpoint reaches the slave 50 ms late (a long
# teleoperation line). 50 ms is above the controller's 30 ms setpoint timeout, so at the
# onset the slave sees no new setpoint for 50 ms (lock-step: 25 empty ticks) and holds,
# then tracks setpoints 50 ms old; at 2 s the setpoint sent then arrives at once and the
# 25 still in flight are superseded. The robot itself is healthy (no joint faults).
description: master link delayed by 50 ms from 1 s to 2 s (normal robot)
trajectory: sinus_access
duration_s: 3.0
faults: []
link:
  - {kind: delay, onset_s: 1.0, end_s: 2.0, delay_s: 0.05}
