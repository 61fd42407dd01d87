# The paper's actuator-fault condition, on deflection from t = 1 s, permanent: the drive
# adds +0.0012 N*m (30 % of deflection's 0.004 N*m max_torque, plant.yaml) to every
# command, as an additive actuator fault (the kind the paper's observers estimate).
# Why a bias and not a loss of effectiveness: the module holds a 0.05 rad bend during
# 1-3 s, where the deflection command is only ~2e-5 N*m, so even a 95 % loss changes the
# applied torque by next to nothing (tip error 0.06 mm). The bias is ~60x the holding
# torque; the FLC's authority on the light module is small and the tip error grows to
# ~7.6 mm (mean over 1-3 s, in-process check) against ~0.01 mm normally.
description: actuator fault on deflection (bias +0.0012 N*m, 30 % of max_torque) from 1 s
trajectory: sinus_access
duration_s: 3.0
faults:
  - kind: actuator_bias
    joint: deflection
    onset_s: 1.0
    magnitude: 0.0012
