"""Scoring rules: detection, identification, wrong joints, false alarms, estimate error."""

from __future__ import annotations

import numpy as np
import pytest

from sinus_bringup.analysis.fdi_score import (
    JointEvents,
    Recording,
    TruthFault,
    score,
    true_fault_values,
)
from sinus_bringup.bench.benchmark import aggregate

MS = 1_000_000
DEFLECTION, GRIPPER = 2, 3


def recording(faults: list[TruthFault], steps: int = 1000) -> Recording:
    stamps = np.arange(steps, dtype=np.int64) * 2 * MS
    zeros = np.zeros((steps, 4))
    commands = {int(t): np.zeros(4) for t in stamps}
    applied = {int(t): np.zeros(4) for t in stamps}
    for f in faults:
        if f.kind == "actuator_bias":
            for t in stamps[stamps >= f.onset_ns]:
                applied[int(t)] = applied[int(t)] + np.eye(4)[f.joint] * 0.001
    return Recording(
        stamps=stamps,
        measured=zeros.copy(),
        measured_velocity=zeros.copy(),
        measured_effort=zeros.copy(),
        plant_position=zeros.copy(),
        plant_effort=zeros.copy(),
        commands=commands,
        plant_commands=applied,
        truth=faults,
        end_ns=int(stamps[-1]),
    )


def events(**by_joint: JointEvents) -> list[JointEvents]:
    names = ("translation", "rotation", "deflection", "gripper")
    return [by_joint.get(n, JointEvents()) for n in names]


def test_a_fault_found_on_its_joint_with_its_class_is_correct() -> None:
    rec = recording([TruthFault(0, "actuator_bias", DEFLECTION, 1000 * MS)])
    result = score(
        rec,
        events(deflection=JointEvents([1004 * MS], 1010 * MS, "actuator")),
    )
    (f,) = result["faults"]
    assert f["detection_delay_ms"] == pytest.approx(4.0)
    assert f["identification_delay_ms"] == pytest.approx(10.0)
    assert f["identified_correctly"] is True
    assert f["identified_joint"] == "deflection"
    assert result["false_alarms"] == 0


def test_the_wrong_class_or_joint_is_not_correct() -> None:
    rec = recording([TruthFault(0, "actuator_bias", DEFLECTION, 1000 * MS)])
    wrong_class = score(rec, events(deflection=JointEvents([1004 * MS], 1010 * MS, "sensor")))
    assert wrong_class["faults"][0]["identified_correctly"] is False
    wrong_joint = score(rec, events(gripper=JointEvents([1004 * MS], 1010 * MS, "actuator")))
    f = wrong_joint["faults"][0]
    assert f["detected_s"] is None  # nothing on its own joint
    assert f["identified_joint"] == "gripper"
    assert f["identified_correctly"] is False
    # and the healthy gripper's alarm counts against the diagnosis too (strict rule)
    assert wrong_joint["false_alarms"] == 1


def test_detections_before_the_onset_or_on_healthy_joints_are_false_alarms() -> None:
    rec = recording([TruthFault(0, "encoder_bias", DEFLECTION, 1000 * MS)])
    result = score(
        rec,
        events(
            deflection=JointEvents([500 * MS, 1002 * MS], 1008 * MS, "sensor"),
            translation=JointEvents([200 * MS]),
        ),
    )
    assert result["false_alarms"] == 2
    assert {e["joint"] for e in result["false_alarm_events"]} == {"deflection", "translation"}
    assert result["faults"][0]["detection_delay_ms"] == pytest.approx(2.0)


def test_two_faults_on_one_joint_need_both_classes() -> None:
    rec = recording(
        [
            TruthFault(0, "actuator_bias", DEFLECTION, 1000 * MS),
            TruthFault(1, "encoder_bias", DEFLECTION, 1000 * MS),
        ]
    )
    only_one = score(rec, events(deflection=JointEvents([1000 * MS], 1006 * MS, "actuator")))
    assert [f["identified_correctly"] for f in only_one["faults"]] == [False, False]
    both = score(rec, events(deflection=JointEvents([1000 * MS], 1006 * MS, "actuator_sensor")))
    assert [f["identified_correctly"] for f in both["faults"]] == [True, True]


def test_estimate_error_is_relative_to_the_true_fault() -> None:
    rec = recording([TruthFault(0, "actuator_bias", GRIPPER, 1000 * MS)])
    truth = true_fault_values(rec)
    assert truth["actuator"][-1, GRIPPER] == pytest.approx(0.001)
    exact = {
        "actuator": truth["actuator"].copy(),
        "encoder": truth["encoder"],
        "torque_sensor": truth["torque_sensor"],
    }
    half = {**exact, "actuator": truth["actuator"] * 0.5}
    ev = events(gripper=JointEvents([1002 * MS], 1006 * MS, "actuator"))
    assert score(rec, ev, exact)["faults"][0]["estimate_nrmse"] == pytest.approx(0.0)
    assert score(rec, ev, half)["faults"][0]["estimate_nrmse"] == pytest.approx(0.5)


def test_benchmark_aggregate_counts_and_delays() -> None:
    def fault(delay: float | None, correct: bool, profile: str = "abrupt") -> dict[str, object]:
        return {
            "kind": "actuator_bias",
            "detected_s": None if delay is None else 1.0 + delay / 1000,
            "detection_delay_ms": delay,
            "identification_delay_ms": None if delay is None else delay + 6,
            "identified_correctly": correct,
            "estimate_nrmse": 0.1,
            "profile": profile,
        }

    per_run = [
        {
            "scenario": "actuator",
            "observers": {"x": {"faults": [fault(2, True)], "false_alarms": 0}},
        },
        {
            "scenario": "actuator",
            "observers": {"x": {"faults": [fault(40, False)], "false_alarms": 1}},
        },
        {
            "scenario": "sensor",
            "observers": {"x": {"faults": [fault(None, False)], "false_alarms": 0}},
        },
        {"scenario": "normal", "observers": {"x": {"faults": [], "false_alarms": 2}}},
    ]
    out = aggregate(per_run, "x")
    assert (out["faults"], out["detected"], out["identified_correctly"]) == (3, 2, 1)
    assert out["detection_delay_ms"] == {"median": 21.0, "max": 40}
    assert out["false_alarms"] == 2 and out["normal_runs"] == 1
    assert out["false_alarms_all_runs"] == 3
    assert out["fault_estimate_rmse"] == pytest.approx(0.1)


def test_fault_lines_say_when_and_as_what_each_fault_was_found() -> None:
    from sinus_bringup.analysis.fdi_score import fault_lines

    fault = {
        "kind": "encoder_bias",
        "joint": "deflection",
        "onset_s": 1.0,
        "detection_delay_ms": 2.0,
        "identified_as": "sensor",
        "identified_joint": "deflection",
        "identified_correctly": True,
    }
    missed = {
        **fault,
        "detection_delay_ms": None,
        "identified_as": None,
        "identified_joint": None,
        "identified_correctly": False,
    }
    lines = fault_lines({"faults": [fault, missed], "false_alarms": 1})
    assert lines == [
        "fault encoder_bias on deflection at 1.000 s: detected after 2 ms, identified as "
        "sensor on deflection (correct)",
        "fault encoder_bias on deflection at 1.000 s: not detected, identified as None on "
        "None (wrong)",
        "false alarms: 1",
    ]
