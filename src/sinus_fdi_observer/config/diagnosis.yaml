# Diagnosis settings (sinus_fdi_observer.settings). SI units, joint order
# [translation, rotation, deflection, gripper]; torques are motor-side N*m.
# Threshold minimums (*_threshold) calibrated by
#   python -m sinus_bringup.calibrate_fdi --seeds 100 101 102 103 104 --duration 20 --margin 2
# on 2026-12-14: 2 x the largest healthy magnitude of each channel
# over normal-scenario runs with those seeds (FLC, lock-step, sensor noise, perturbed plant).
# Everything else here is set by hand; see docs/architecture.md.
dt: 0.002
torque_threshold: [0.0005111, 5.349e-05, 5.603e-05, 5.059e-05]
shape: {slew: 2.0, lam: 20.0, gain: 0.5, cap: 1.0}
settle_s: 0.006
release_s: 0.2
torque_filter_steps: 3
rewind_steps: 100
observers:
  flo:
    encoder_std: &id001 [2.0e-06, 0.0002, 0.0002, 0.0002]
    model_std: &id002 [2.0e-06, 0.0002, 0.0002, 0.0002]
    fault_rate: &id003 [0.08, 0.04, 0.02, 0.02]
    position_threshold: [2.324e-05, 0.003151, 0.003229, 0.002832]
    sensor_threshold: [2.317e-05, 0.003217, 0.003233, 0.00283]
    fault_threshold: [0.002466, 0.0006832, 0.0006176, 0.0002143]
  rflo:
    encoder_std: *id001
    model_std: *id002
    fault_rate: *id003
    position_threshold: [2.356e-05, 0.003252, 0.003301, 0.002968]
    sensor_threshold: [2.308e-05, 0.003314, 0.003302, 0.002949]
    fault_threshold: [0.002675, 0.0008158, 0.0006736, 0.0002762]
  ts_rflo:
    encoder_std: *id001
    model_std: *id002
    fault_rate: *id003
    position_threshold: [2.353e-05, 0.003243, 0.003294, 0.002955]
    sensor_threshold: [2.308e-05, 0.003313, 0.0033, 0.002947]
    fault_threshold: [0.002672, 0.000804, 0.000673, 0.0002754]
  gmo:
    encoder_std: [2.0e-06, 0.0002, 0.0002, 0.0002]
    model_std: [2.0e-06, 0.0002, 0.0002, 0.0002]
    fault_rate: [0.08, 0.04, 0.02, 0.02]
    position_threshold: [0.0005464, 0.000135, 0.0004015, 3.491e-05]
    sensor_threshold: [0.0007776, 0.0001557, 0.0004191, 6.497e-05]
    fault_threshold: [0.0007557, 0.0001763, 0.000156, 5.021e-05]
