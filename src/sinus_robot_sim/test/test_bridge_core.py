"""What the bridge decides, driven with plain data (no rclpy, no DDS): who may be relayed,
the faults at scenario time, the master link's delivery, and when truth and the input
status are due (messages are plain JointStates). Expected values are derived by hand
from the rules in bridge_core.py."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.params import from_mapping
from sinus_common.reading import MessageError
from sinus_robot_sim.bridge_core import BridgeCore, ready_text
from sinus_robot_sim.faults import FaultSpec
from sinus_robot_sim.link import LinkFault
from sinus_robot_sim.params import BridgeConfig

DT = 2_000_000  # 500 Hz lock-step stamps [ns]
MS = 1_000_000
S = 1_000_000_000
U = np.array([0.001, -0.0005, 0.0002, 0.0001])
Q = np.array([0.010, 0.3, 1.2, 0.5])
V = np.array([0.004, -0.1, 0.2, 0.05])
TAU = np.array([0.0011, -0.0004, 0.0003, 0.00005])
COMMANDS = contract.SERVO_JF.name
SETPOINTS = contract.MASTER_SETPOINT_JS.name
MEASURED = contract.PLANT_MEASURED_JS.name
OK, WARN = 0, 1


def joints(t_ns: int, **channels: np.ndarray) -> JointState:
    return joint_state(t_ns, **channels)


def core(
    *,
    lockstep: bool = True,
    faults: tuple[FaultSpec, ...] = (),
    link: tuple[LinkFault, ...] = (),
    **params: Any,
) -> BridgeCore:
    params.setdefault("input_clock_tolerance_s", 1e9)  # hand-made stamps
    return BridgeCore(
        from_mapping(BridgeConfig, params),
        lockstep=lockstep,
        physical=None,
        faults=faults,
        link_faults=link,
        adopt_after_ns=250 * MS,
        clear_after_ns=500 * MS,
    )


def nobody(_topic: str) -> list[str]:
    return []


# --- who is relayed ------------------------------------------------------------------------


def test_a_second_publisher_is_not_relayed_nor_the_expected_one_meanwhile() -> None:
    bridge = core()
    wall = 10 * S
    assert bridge.sender(COMMANDS, 6000, wall, nobody) is None  # the first stream: adopted
    assert bridge.sender(COMMANDS, 1, wall, nobody) == (
        "a second publisher on /slave/servo_jf: 1 of its messages refused: not relayed"
    )
    assert bridge.sender(COMMANDS, 6001, wall, nobody) == (
        "a second publisher on /slave/servo_jf: 1 of its messages refused: not relayed, "
        "nor the expected one's meanwhile"
    )
    assert bridge.withheld == {COMMANDS: 1, SETPOINTS: 0}
    assert bridge.sender(SETPOINTS, 1, wall, nobody) is None  # the other stream: its own guard
    # clear 0.5 s after the intruder's last message
    assert bridge.sender(COMMANDS, 6002, wall + 500 * MS, nobody) is not None
    assert bridge.sender(COMMANDS, 6003, wall + 500 * MS + 1, nobody) is None
    assert bridge.sender(COMMANDS, None, wall + S, nobody) is None  # no number: nothing to tell


def test_a_restarted_publisher_is_relayed_once_the_graph_names_it() -> None:
    bridge = core()
    assert bridge.sender(SETPOINTS, 900, 0, nobody) is None
    later = 3 * S  # the master was silent for 3 s; its successor numbers from 1
    assert bridge.sender(SETPOINTS, 1, later, nobody) == (
        "new publisher on /master/setpoint_js: not relayed until the graph names it"
    )
    assert bridge.sender(SETPOINTS, 2, later, lambda t: ["/master"]) is None
    assert bridge.sender_guards[SETPOINTS].adoptions == 1 and bridge.withheld[SETPOINTS] == 0


# --- the gates and scenario time -------------------------------------------------------------


def test_accept_gives_the_channels_and_tracks_the_newest_stamp() -> None:
    bridge = core()
    t, values = bridge.accept(MEASURED, joints(4 * DT, position=Q, velocity=V, effort=TAU), 0)
    assert t == 4 * DT and bridge.message_ns == 4 * DT
    assert_array_equal(values["position"], Q)
    bridge.accept(COMMANDS, joints(2 * DT, effort=U), 0)  # its own gate: not out of order
    assert bridge.message_ns == 4 * DT
    with pytest.raises(MessageError, match="non-finite"):
        bridge.accept(COMMANDS, joints(3 * DT, effort=U * math.nan), 0)
    assert bridge.gates[COMMANDS].rejected["malformed"] == 1


def test_lockstep_faults_act_from_their_onset_in_stamp_time() -> None:
    bias = FaultSpec(0, "actuator_bias", "deflection", onset_s=1.0, magnitude=0.0012)
    encoder = FaultSpec(1, "encoder_bias", "rotation", onset_s=1.0, magnitude=0.04)
    bridge = core(faults=(bias, encoder))
    assert_array_equal(bridge.command(499 * DT, U), U)
    assert_allclose(bridge.command(500 * DT, U), U + np.array([0, 0, 0.0012, 0]))
    q, v, tau = bridge.measured(500 * DT, Q, V, TAU)
    assert_allclose(q, Q + np.array([0, 0.04, 0, 0]))
    assert_array_equal(v, V)
    assert_array_equal(tau, TAU)


def test_real_time_scenario_time_counts_from_the_first_message() -> None:
    bias = FaultSpec(0, "actuator_bias", "translation", onset_s=1.0, magnitude=0.01)
    bridge = core(lockstep=False, faults=(bias,))
    wall0 = 1_765_000_000 * S
    assert bridge.scenario_ns(wall0 + 7) == 0 and bridge.origin_ns == wall0 + 7
    assert bridge.command(wall0 + 7 + S - 1, U)[0] == U[0]
    assert bridge.command(wall0 + 7 + S, U)[0] == pytest.approx(U[0] + 0.01)


# --- the master link ------------------------------------------------------------------------


def test_lockstep_a_burst_leaves_ticks_without_a_setpoint() -> None:
    burst = LinkFault(0, "burst", onset_s=0.004, end_s=0.008)
    bridge = core(link=(burst,))
    sent = [object() for _ in range(6)]
    got = [bridge.setpoint_lockstep(k * DT, p) for k, p in enumerate(sent)]
    assert got == [sent[0], sent[1], None, None, sent[4], sent[5]]
    with pytest.raises(ValueError, match="real time"):
        core(lockstep=False).setpoint_lockstep(0, object())


def test_real_time_a_delayed_setpoint_is_held_until_its_stamp_plus_the_delay() -> None:
    delay = LinkFault(0, "delay", onset_s=1.0, end_s=2.0, delay_s=0.05)
    bridge = core(lockstep=False, link=(delay,))
    t0 = 1_765_000_000 * S
    assert bridge.send_real_time(t0, "first", t0)  # scenario time 0: on time
    assert not bridge.send_real_time(t0 + S, "late", t0 + S)
    assert len(bridge.in_flight) == 1
    assert bridge.due_setpoints(t0 + S + 50 * MS - 1) == []
    assert bridge.due_setpoints(t0 + S + 50 * MS) == ["late"]
    # already due when it is received (the clock is past stamp + delay): at once
    assert bridge.send_real_time(t0 + S + DT, "stale", t0 + S + DT + 50 * MS)


def test_real_time_a_lost_setpoint_is_neither_sent_nor_held() -> None:
    burst = LinkFault(0, "burst", onset_s=0.0, end_s=None)
    bridge = core(lockstep=False, link=(burst,))
    assert not bridge.send_real_time(5 * S, "x", 5 * S)
    assert len(bridge.in_flight) == 0 and bridge.link.lost == 1


# --- when truth and the input status are due -------------------------------------------------


def test_truth_is_due_first_on_a_change_and_at_its_period_never_back_in_time() -> None:
    encoder = FaultSpec(0, "encoder_bias", "translation", onset_s=0.05, magnitude=0.001)
    bridge = core(faults=(encoder,), truth_period_s=0.1)
    due = [k * DT for k in range(0, 100) if bridge.truth(k * DT) is not None]
    assert due == [0, 50 * MS, 150 * MS]  # first, the onset, then the period
    assert bridge.truth(20 * MS) is None  # older than the last published
    joints_truth, link = bridge.truth(250 * MS) or ((), None)
    assert link is None  # no link faults: no link status
    assert [j.ids for j in joints_truth] == [(0,), (), (), ()]


def test_the_link_truth_comes_with_link_faults() -> None:
    drop = LinkFault(0, "drop", onset_s=0.01, end_s=0.02, probability=0.5)
    bridge = core(link=(drop,))
    stamps = [k * DT for k in range(15)]
    due = [(t, got[1]) for t in stamps if (got := bridge.truth(t)) is not None]
    assert [t for t, _ in due] == [0, 10 * MS, 20 * MS]  # first, onset, end (exclusive)
    assert [link is not None and link.faulty for _, link in due] == [False, True, False]


def test_the_input_status_on_its_first_evaluation_a_change_and_its_period() -> None:
    bridge = core(diagnostics_period_s=0.01)
    bridge.accept(COMMANDS, joints(0, effort=U), 0)
    first = bridge.input_status(0, 0)
    assert first is not None and first[:3] == (0, OK, "all 1 messages accepted")
    assert bridge.input_status(8 * MS, 0) is None
    assert bridge.input_status(10 * MS, 0) is not None  # the period
    with pytest.raises(MessageError):
        bridge.accept(COMMANDS, joints(12 * MS, effort=U * math.inf), 99 * S)
    dropped = bridge.input_status(None, 99 * S)  # after a rejection: the newest stamp
    assert dropped is not None and dropped[:2] == (0, WARN)
    assert dropped[3]["dropped_malformed"] == 1
    assert bridge.input_status(None, 99 * S) is None  # same level, no period from None
    empty = core()
    assert (empty.input_status(None, 42) or ())[:2] == (42, OK)  # nothing accepted yet


def test_the_ready_line_names_the_faults_the_seed_and_the_ranges() -> None:
    bias = FaultSpec(0, "actuator_bias", "rotation", onset_s=1.0, magnitude=1.0)
    delay = LinkFault(0, "delay", onset_s=1.0, end_s=2.0, delay_s=0.05)
    assert ready_text("s.yaml", (bias,), (delay,), 7, "plant.yaml") == (
        "bridge ready: 1 fault(s) from s.yaml: actuator_bias on rotation at 1 s, "
        "1 link fault(s): delay 50 ms from 1 s to 2 s, seed 7, input ranges from plant.yaml"
    )
    assert ready_text("", (), (), 0, "p.yaml") == (
        "bridge ready: 0 fault(s) from (no scenario), 0 link fault(s), seed 0, "
        "input ranges from p.yaml"
    )
