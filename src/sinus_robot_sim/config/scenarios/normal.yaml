# The normal condition (paper Fig. 18): the sinus-access manoeuvre, no faults.
description: sinus-access manoeuvre (insert, rotate, bend into the maxillary sinus, close the gripper, withdraw), no faults
trajectory: sinus_access   # master_node `trajectory` parameter
duration_s: 20.0           # default run length [s] when --duration is not given
faults: []                 # injected faults (the fault-injecting bridge reads these)
