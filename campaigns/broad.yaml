# The broad generalisation campaign: every fault kind on every joint (gridded), under
# every profile, onsets spread over the whole 20 s manoeuvre, magnitudes log-uniform over
# one to two decades relative to the joint, one fault in two of three runs and two
# simultaneous faults in the others, the three controllers and four observers sampled,
# six threshold scales (the ROC curves), and healthy runs for the false-alarm rates.
# 42 samples x 12 kinds x 4 joints + 48 healthy = 2064 runs of 20 s.
name: broad
description: every kind, joint and profile; onsets over 20 s; 2064 runs
seed: 2026                       # the campaign's seed: same file and seed, same runs
samples: 42                      # sampled fault sets, each on every kind x joint
healthy: 48                      # fault-free runs (false alarms, ROC)
duration_s: 20.0                 # the whole manoeuvre [s]
trajectory: sinus_access
rate_hz: 500.0                   # control rate [Hz]
grid: [kind, joint]              # the first fault's kind and joint; the rest sampled
paired: false                    # each kind x joint draws its own onset, magnitude, controller...
controller: [flc, oflc, adaptive]
observer: [flo, rflo, ts_rflo, gmo]
seed_range: {low: 0, high: 99999}   # run seeds (plant perturbation, noise)
threshold_scale: [0.5, 0.7, 1.0, 1.4, 2.0, 3.0]   # diagnosis thresholds times this
faults:
  count: [1, 1, 2]               # one fault in two of three runs, two in the others
  kind: all
  joint: all
  profile: [abrupt, incipient, intermittent]   # incipient is left out for stuck kinds
  onset_s: {low: 0.5, high: 19.5}    # [s] over the whole manoeuvre
  ramp_s: {low: 0.2, high: 3.0}      # incipient: ramp time [s]
  on_s: {low: 0.05, high: 1.0}       # intermittent: active window [s]
  off_s: {low: 0.05, high: 1.0}      # intermittent: inactive window [s]
  magnitude:                     # relative to the joint: sinus_bringup.campaign.plan.REFERENCE
    actuator_loss: {low: 0.1, high: 0.95}                        # fraction of the command
    actuator_bias: {low: 0.01, high: 0.5, scale: log, sign: both}   # of max_torque
    actuator_stuck: {low: 0.05, high: 0.5, scale: log, sign: both}  # of max_torque
    actuator_drift: {low: 0.005, high: 0.5, scale: log, sign: both} # of max_torque per s
    encoder_bias: {low: 0.0005, high: 0.05, scale: log, sign: both} # of the travel
    encoder_drift: {low: 0.0001, high: 0.01, scale: log, sign: both} # of the travel per s
    encoder_scale: {low: 0.01, high: 0.5, scale: log, sign: both}   # relative scale error
    encoder_noise: {low: 0.0001, high: 0.01, scale: log}            # std, of the travel
    torque_bias: {low: 0.02, high: 1.0, scale: log, sign: both}     # of max_torque
    torque_noise: {low: 0.01, high: 0.5, scale: log}                # std, of max_torque
