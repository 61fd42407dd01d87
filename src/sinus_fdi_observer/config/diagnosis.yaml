# Diagnosis settings (sinus_fdi_observer.settings). SI units, joint order
# [translation, rotation, deflection, gripper]; torques are motor-side N*m.
# Threshold minimums: placeholders until calibrated.
dt: 0.002
torque_threshold: [6.0e-4, 6.0e-5, 6.0e-5, 6.0e-5]
shape: {slew: 2.0, lam: 20.0, gain: 0.5, cap: 1.0}
settle_s: 0.010
release_s: 0.200
torque_filter_steps: 3
rewind_steps: 100
observers:
  flo: &model_observer
    encoder_std: [2.0e-6, 2.0e-4, 2.0e-4, 2.0e-4]
    model_std: [2.0e-6, 2.0e-4, 2.0e-4, 2.0e-4]
    fault_rate: [0.08, 0.04, 0.02, 0.02]
    position_threshold: [2.0e-5, 2.0e-3, 2.0e-3, 2.0e-3]
    sensor_threshold: [2.0e-5, 2.0e-3, 2.0e-3, 2.0e-3]
    fault_threshold: [3.0e-3, 6.0e-4, 5.0e-4, 2.0e-4]
  rflo: *model_observer
  ts_rflo: *model_observer
  gmo:
    encoder_std: [2.0e-6, 2.0e-4, 2.0e-4, 2.0e-4]
    model_std: [2.0e-6, 2.0e-4, 2.0e-4, 2.0e-4]
    fault_rate: [0.08, 0.04, 0.02, 0.02]
    position_threshold: [3.0e-4, 1.0e-4, 4.0e-4, 4.0e-5]
    sensor_threshold: [3.0e-4, 1.0e-4, 4.0e-4, 4.0e-5]
    fault_threshold: [3.0e-4, 1.0e-4, 4.0e-4, 4.0e-5]
