# Smoke campaign: a few short runs over both fault classes, one healthy run, two
# observers and two threshold scales; a minute on two cores. What the tests and a first
# try run:
#   ./env.sh python -m sinus_bringup.campaign run campaigns/smoke.yaml --out bags/campaigns/smoke
name: smoke
description: six short sampled runs, one healthy, for a first try and the tests
seed: 1                     # the campaign's seed: this file and seed always give these runs
samples: 5                  # sampled fault sets
healthy: 1                  # fault-free runs besides (the false-alarm rate)
duration_s: 3.0             # simulated seconds of every run
trajectory: sinus_access    # the master's manoeuvre (its first 3 s here)
rate_hz: 500.0              # control rate [Hz]
controller: [flc, adaptive] # sampled per run
observer: [ts_rflo, gmo]
run_seed: [0, 1, 2]         # the runs' seeds (plant perturbation, sensor noise)
threshold_scale: [1.0, 2.0] # the diagnosis thresholds times this
faults:
  count: [1, 2]             # one or two simultaneous faults
  kind: [actuator_bias, encoder_bias, torque_stuck, actuator_drift]
  joint: [rotation, deflection]
  profile: [abrupt, incipient, intermittent]
  onset_s: {low: 0.8, high: 2.0}    # [s]
  ramp_s: {low: 0.2, high: 0.8}     # incipient: ramp time [s]
  on_s: 0.2                         # intermittent: on 0.2 s, off 0.2 s [s]
  off_s: 0.2
  magnitude:                # relative to the joint (sinus_bringup.campaign.plan.REFERENCE)
    actuator_bias: {low: 0.05, high: 0.5, scale: log, sign: both}   # of max_torque
    actuator_drift: {low: 0.05, high: 0.5, scale: log}              # of max_torque per s
    encoder_bias: {low: 0.002, high: 0.02, scale: log}              # of the joint's travel
