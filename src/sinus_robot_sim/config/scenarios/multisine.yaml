# Healthy multi-sine excitation for system identification (paper section 2.2).
description: multi-sine excitation of all four joints around mid-range, no faults
trajectory: multisine
duration_s: 30.0
faults: []
