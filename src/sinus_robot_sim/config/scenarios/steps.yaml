# Step sequence on each joint, no faults: for looking at the closed-loop step response.
description: smoothed steps on each joint, no faults
trajectory: steps
duration_s: 12.0
faults: []
