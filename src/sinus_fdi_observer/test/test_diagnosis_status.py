"""What the diagnosis node says on /diagnostics and when, tested on plain data (no rclpy).

The node-level behaviour (through its callbacks) is in test_diagnosis_input.py; here each
decision alone, with hand-derived expected values.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES
from sinus_common.params import ParameterError, from_mapping, names
from sinus_fdi_observer.diagnosis import ERROR, OK, STALE, WARN, DiagnosisStep, JointVerdict
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.status import (
    INPUT_STATUS,
    REPEAT_NS,
    DiagnosticsThrottle,
    InputStatus,
    StaleWatch,
    joint_statuses,
    stale_statuses,
)

S = 1_000_000_000


def step(t_ns: int, verdicts: list[JointVerdict] | None = None) -> DiagnosisStep:
    """A step whose arrays are 0.1 j + k (k the field's number) at joint j."""
    arrays = [np.arange(4) * 0.1 + k for k in range(13)]
    return DiagnosisStep(
        t_ns,
        *arrays,
        flags=np.array([0, 1, 2, 7]),
        verdicts=verdicts or [JointVerdict() for _ in JOINT_NAMES],
        changed=False,
    )


# --- the statuses -----------------------------------------------------------------------


def test_a_joint_status_carries_the_verdict_and_the_channels() -> None:
    verdicts = [JointVerdict() for _ in JOINT_NAMES]
    verdicts[2] = JointVerdict(
        level=ERROR,
        detected_ns=1_500_000_000,
        identified_ns=1_512_345_678,
        identified_as="actuator",
    )
    verdicts[3] = JointVerdict(level=WARN, detected_ns=2 * S)
    statuses = joint_statuses(step(3 * S, verdicts), "ts_rflo")
    assert [s.name for s in statuses] == [f"diagnosis: {j}" for j in JOINT_NAMES]
    assert [s.hardware_id for s in statuses] == list(JOINT_NAMES)
    assert [s.level for s in statuses] == [OK, OK, ERROR, WARN]
    assert statuses[0].message == "no fault"
    assert statuses[2].message == "actuator fault identified"
    assert statuses[3].message == "fault detected, not yet identified"
    bend = statuses[2].values
    assert list(bend) == [
        "observer",
        "detected_stamp",
        "identified_stamp",
        "identified_as",
        "sensor_channel",
        "flags",
        "residual_position",
        "threshold_position",
        "residual_sensor",
        "threshold_sensor",
        "residual_torque",
        "threshold_torque",
        "threshold_fault",
        "actuator_fault_estimate",
        "encoder_fault_estimate",
        "torque_sensor_fault_estimate",
    ]
    assert bend["observer"] == "ts_rflo"
    assert (bend["detected_stamp"], bend["identified_stamp"]) == ("1.500", "1.512")
    assert statuses[0].values["detected_stamp"] == ""  # nothing detected
    assert bend["flags"] == 2
    # joint 2 of field k is k + 0.2: residual_position is field 0, threshold_fault 6,
    # actuator_fault 9, encoder_fault 11, torque_sensor_fault 12
    assert bend["residual_position"] == "0.2"
    assert bend["threshold_position"] == "3.2"
    assert bend["threshold_fault"] == "6.2"
    assert bend["actuator_fault_estimate"] == "9.2"
    assert bend["encoder_fault_estimate"] == "11.2"
    assert bend["torque_sensor_fault_estimate"] == "12.2"


def test_stale_statuses_name_every_joint() -> None:
    statuses = stale_statuses("no measurement for 0.5 s", "gmo")
    assert [(s.name, s.hardware_id, s.level) for s in statuses] == [
        (f"diagnosis: {j}", j, STALE) for j in JOINT_NAMES
    ]
    assert all(s.message == "no measurement for 0.5 s" for s in statuses)
    assert all(s.values == {"observer": "gmo"} for s in statuses)


# --- the input status -------------------------------------------------------------------


def message_at(t_ns: int) -> SimpleNamespace:
    """What an InputGate without channels reads of a message: its header stamp."""
    stamp = SimpleNamespace(sec=t_ns // S, nanosec=t_ns % S)
    return SimpleNamespace(header=SimpleNamespace(stamp=stamp))


def gates() -> dict[str, InputGate]:
    return {"/a": InputGate("/a", ()), "/b": InputGate("/b", ())}


def test_the_input_status_of_a_step_counts_what_came_before_it() -> None:
    g = gates()
    inputs = InputStatus(g, "diagnosis")
    for t in (1, 2, 3):  # /a accepted at 1, 2, 3 s; /b at 1 s
        g["/a"].accept(message_at(t * S))
        inputs.accepted("/a", t * S)
    g["/b"].accept(message_at(S))
    inputs.accepted("/b", S)
    status = inputs.status(now_ns=7, before_ns=2 * S)
    assert status.name == INPUT_STATUS and status.hardware_id == "diagnosis"
    assert (status.level, status.message) == (OK, "all 2 messages accepted")  # /a 1 s, /b 1 s
    assert status.values["accepted"] == 2
    assert inputs.status(now_ns=8).message == "all 4 messages accepted"
    assert g["/a"].accepted == 3  # the view did not touch the gate
    assert (inputs.level_sent, inputs.sent_ns) == (OK, 8)


def test_a_drop_alone_sends_the_input_status_on_a_level_change_or_once_a_second() -> None:
    g = gates()
    inputs = InputStatus(g, "diagnosis")
    assert inputs.due_alone(0)  # never sent
    inputs.status(now_ns=0)
    assert not inputs.due_alone(1)  # OK, sent at 0
    with pytest.raises(ValueError):
        g["/a"].accept(object())  # dropped: WARN now
    assert inputs.due_alone(2)
    warn = inputs.status(now_ns=2)
    assert warn.level == WARN and warn.values["dropped"] == 1
    assert not inputs.due_alone(2 + REPEAT_NS - 1)
    assert inputs.due_alone(2 + REPEAT_NS)


# --- when a step's array goes out --------------------------------------------------------


def test_the_step_arrays_go_out_each_period_of_message_time_and_on_change() -> None:
    throttle = DiagnosticsThrottle(period_ns=100)
    due = [throttle.due(t, changed=t == 130) for t in range(0, 260, 10)]
    sent = [t for t, d in zip(range(0, 260, 10), due, strict=True) if d]
    # the first at once, 100 later, the change at 130, then 100 after it
    assert sent == [0, 100, 130, 230]


def test_the_period_is_the_parameter_in_ns() -> None:
    assert DiagnosisNodeConfig().diagnostics_period_ns == 100_000_000
    assert DiagnosisNodeConfig(duration_s=2.5).duration_ns == 2_500_000_000
    assert DiagnosisNodeConfig(input_clock_tolerance_s=0.25).input_clock_tolerance_ns == 250_000_000


# --- STALE -------------------------------------------------------------------------------


def watch(lockstep_stale_after_s: float = 3.0, duration_ns: int = 0) -> StaleWatch:
    """Stale after 0.5 s (real time), the last measurement at 0 on both clocks."""
    return StaleWatch(0.5, lockstep_stale_after_s, duration_ns, 0, 0)


def test_real_time_goes_stale_after_stale_after_s_and_repeats_every_second() -> None:
    w = watch()
    assert w.real_time(S // 2 - 1) is None
    assert w.real_time(S // 2) == "no measurement for 0.5 s"
    assert w.real_time(S // 2 + REPEAT_NS - 1) is None
    assert w.real_time(S // 2 + REPEAT_NS) == "no measurement for 0.5 s"
    w.stepped(7, now_ns=5 * S, steady_ns=0)  # a measurement: fresh again
    assert not w.stale and w.real_time(5 * S + S // 2 - 1) is None
    assert w.real_time(5 * S + S // 2) is not None  # at once, not a second after the last


def test_lockstep_goes_stale_on_wall_time_between_the_first_and_the_last_step() -> None:
    w = watch(lockstep_stale_after_s=0.2, duration_ns=10 * S)
    assert w.lockstep(100 * S) is None  # nothing owed before the first measurement
    w.stepped(S, now_ns=S, steady_ns=50 * S)
    assert w.lockstep(50 * S + 199_999_999) is None
    message = "no measurement for 0.2 s of wall time (/clock stands still)"
    assert w.lockstep(50 * S + 200_000_000) == message
    assert w.lockstep(51 * S) is None  # again only a second later
    assert w.lockstep(51 * S + 200_000_000) == message
    w.stepped(10 * S, now_ns=10 * S, steady_ns=60 * S)  # the run's last step
    assert w.lockstep(1000 * S) is None


# --- the parameters ----------------------------------------------------------------------


def test_the_node_parameters_and_their_checks() -> None:
    assert names(DiagnosisNodeConfig) == (
        "observer",
        "model",
        "model_file",
        "settings_file",
        "params_file",
        "diagnostics_period_s",
        "input_clock_tolerance_s",
        "stale_after_s",
        "lockstep_stale_after_s",
        "duration_s",
    )
    config = from_mapping(DiagnosisNodeConfig, {"observer": "gmo", "duration_s": 3})
    assert (config.observer, config.duration_s) == ("gmo", 3.0)
    with pytest.raises(ParameterError, match=r"^parameter observer: 'kalman' is not one of"):
        from_mapping(DiagnosisNodeConfig, {"observer": "kalman"})
    with pytest.raises(ParameterError, match=r"^parameter model: 'nn' is not one of"):
        from_mapping(DiagnosisNodeConfig, {"model": "nn"})
    with pytest.raises(ParameterError, match=r"^diagnostics_period_s: 0.0 out of range"):
        from_mapping(DiagnosisNodeConfig, {"diagnostics_period_s": 0.0})
