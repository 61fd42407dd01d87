"""The batch engine: the lock-step graph's node cores in one process, without ROS.

- `engine.step`: one lock-step step, `Ring.step(k) -> StepRecord` (plant and sensors,
  bridge sensor faults, master setpoint, pairing and diagnosis, controller, bridge
  actuator faults, one plant period), and `TimedRing` (perf's core measurement);
- `engine.nodes`: the node parameters the engine takes (the nodes' defaults, merged with
  a run's overrides) and `build_ring`, the ring's objects built as the nodes build them;
- `engine.batch`: `run` (a run's arrays, events, truth and summary), `run_many`;
- `engine.compare`: `compare_with_bag`, a run against a lock-step graph run's bag.

The command line is `python -m sinus_bringup.batch`.
"""
