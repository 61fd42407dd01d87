"""`check(bag)`: the bag's /fdi streams and diagnoses against the diagnosis core replayed
on the bag's inputs, exactly (test_fdi runs it in a fresh process)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sinus_bringup.analysis.fdi_score import events_from_steps, load_recording
from sinus_bringup.analysis.rundir import header_stamp as stamp
from sinus_bringup.record.bag_io import read_messages
from sinus_fdi_observer.model import default_model_path, load_model
from sinus_fdi_observer.pipeline import build_core, replay
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file

OBSERVER = "ts_rflo"


def check(bag_path: str) -> None:
    bag = Path(bag_path)
    rec = load_recording(bag)
    core = build_core(
        OBSERVER,
        default_settings_path(),
        None,
        load_plant_params(default_plant_file()),
        identified=load_model(default_model_path()),
    )
    steps = replay(
        core, rec.stamps, rec.measured, rec.measured_velocity, rec.measured_effort, rec.commands
    )
    residuals = {
        stamp(msg): (np.asarray(msg.position), np.asarray(msg.velocity), np.asarray(msg.effort))
        for _topic, _t, msg in read_messages(bag, topics=["/fdi/residuals"])
    }
    estimates = {
        stamp(msg): np.asarray(msg.effort)
        for _topic, _t, msg in read_messages(bag, topics=["/fdi/state_estimate"])
    }
    assert len(steps) == len(residuals) == len(estimates)
    for s in steps:
        position, sensor, torque = residuals[s.t_ns]
        np.testing.assert_array_equal(s.residual_position, position)
        np.testing.assert_array_equal(s.residual_sensor, sensor)
        np.testing.assert_array_equal(s.residual_torque, torque)
        np.testing.assert_array_equal(s.actuator_fault, estimates[s.t_ns])
    replayed = events_from_steps(steps)
    assert rec.diagnostics is not None
    for mine, theirs in zip(replayed, rec.diagnostics, strict=True):
        assert mine.detections == theirs.detections
        assert mine.identified_ns == theirs.identified_ns
        assert mine.identified_as == theirs.identified_as
    print(f"steps {len(steps)}")
