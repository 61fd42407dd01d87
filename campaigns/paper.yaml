# The paper's conditions (Figs. 18-24): the normal manoeuvre and the deflection faults of
# the catalogue (`actuator`: drive bias 30 % of max_torque; `sensor`: encoder bias
# 0.04 rad; `actuator_sensor`: both, from 1 s), over the whole 20 s manoeuvre, under the
# three controllers, ten seeds each: the FTC benchmark's matrix as a campaign (120 runs).
name: paper
description: the paper's four conditions x three controllers x ten seeds, 20 s, T-S fuzzy RFLO
seed: 0                          # nothing is sampled: every axis is gridded
samples: 1
duration_s: 20.0                 # the whole manoeuvre [s]
trajectory: sinus_access
rate_hz: 500.0                   # control rate [Hz]
scenarios: [normal, actuator, sensor, actuator_sensor]   # catalogued fault lists
controller: [flc, oflc, adaptive]
observer: [ts_rflo]
run_seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
grid: [scenario, controller, run_seed]
