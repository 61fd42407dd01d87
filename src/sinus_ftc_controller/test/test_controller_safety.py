"""The controller's fail-safe behaviour: hold and recovery, input gates, watchdogs,
intruders, the master link status.

The pure pieces (controller_core.HoldReference, LinkMonitor) are driven directly; the
node's callbacks are called with hand-made messages, its publishers replaced by lists and
its clocks (steady, wall, node) and graph query by fakes, so nothing sleeps and every
expected command is computed by a twin ControllerCore fed with the reference the node
should track.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ftc_harness import EPOCH, MASTER_SETPOINT, SLAVE_SETPOINT, ControllerHarness, effort, stamp
from numpy.testing import assert_allclose, assert_array_equal

from sinus_common.conversions import joint_state
from sinus_ftc_controller.controller_core import (
    ControllerCore,
    HoldReference,
    LinkMonitor,
    build_law,
    smoothstep,
)
from sinus_robot_sim.dynamics import load_plant_params

SCENARIOS = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "scenarios"
PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"
DT_NS = 2_000_000  # 500 Hz
MS = 1_000_000
HOME = np.array([0.002, 0.0, 0.05, 0.9])
ZERO = np.zeros(4)
Q_D = HOME + np.array([0.001, 0.02, 0.03, 0.01])
QD_D = np.array([0.002, 0.05, -0.04, 0.01])


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


def twin(nominal: Any, kind: str = "flc") -> ControllerCore:
    return ControllerCore(build_law(kind, nominal), nominal.max_torque)


# --- HoldReference: the hold and the way back ---------------------------------------------


def test_smoothstep_is_clamped_and_symmetric() -> None:
    assert smoothstep(-1.0) == 0.0 and smoothstep(0.0) == 0.0
    assert smoothstep(1.0) == 1.0 and smoothstep(7.0) == 1.0
    assert smoothstep(0.5) == 0.5
    xs = np.linspace(0.0, 1.0, 101)
    ys = np.array([smoothstep(float(x)) for x in xs])
    assert np.all(np.diff(ys) >= 0.0)
    assert_allclose(ys + ys[::-1], 1.0, atol=1e-15)


def test_without_a_hold_the_live_setpoint_passes_unchanged() -> None:
    hold = HoldReference(0.3)
    q_d, qd_d = hold.reference(0, Q_D, QD_D)
    assert q_d is Q_D and qd_d is QD_D  # the same arrays: bit for bit
    assert hold.phase(0) == "live" and not hold.release(0)
    with pytest.raises(ValueError, match="recover_s"):
        HoldReference(-0.1)


def test_hold_freezes_at_the_hold_point_with_zero_velocity() -> None:
    hold = HoldReference(0.3)
    assert hold.hold(HOME, 10 * MS)
    assert not hold.hold(HOME + 1.0, 12 * MS)  # holding already: the point stays
    for live in (Q_D, Q_D + 0.5):
        q_d, qd_d = hold.reference(20 * MS, live, QD_D)
        assert_array_equal(q_d, HOME)
        assert_array_equal(qd_d, ZERO)
    assert hold.reference(20 * MS, None, None)[0].tolist() == HOME.tolist()
    assert hold.phase(20 * MS) == "holding" and hold.holds == 1


def test_recovery_blends_continuously_and_reaches_the_live_setpoint() -> None:
    recover_s = 0.3
    hold = HoldReference(recover_s)
    hold.hold(HOME, 0)
    t0 = 100 * MS
    assert hold.release(t0)
    # a moving live setpoint: q_live(t) = Q_D + QD_D * (t - t0)
    dt_ns = 1 * MS
    times = [t0 + k * dt_ns for k in range(0, 400)]
    qs, qds = [], []
    for t in times:
        live_q = Q_D + QD_D * ((t - t0) * 1e-9)
        q_d, qd_d = hold.reference(t, live_q, QD_D)
        qs.append(q_d)
        qds.append(qd_d)
        tau = (t - t0) * 1e-9 / recover_s
        if tau >= 1.0:
            assert q_d is live_q  # back on the live setpoint itself
        else:
            s = 3 * tau**2 - 2 * tau**3
            assert_allclose(q_d, HOME + s * (live_q - HOME), rtol=0, atol=1e-15)
    q_arr, qd_arr = np.array(qs), np.array(qds)
    # starts at the hold point at rest, no jump anywhere
    assert_array_equal(q_arr[0], HOME)
    assert_array_equal(qd_arr[0], ZERO)
    steps = np.abs(np.diff(q_arr, axis=0))
    biggest = np.abs(Q_D - HOME) * 1.5 / recover_s * 1e-3 + np.abs(QD_D) * 2e-3
    assert np.all(steps <= biggest), steps.max(axis=0)
    # the velocity is the derivative of the position (central differences inside the
    # blend: the acceleration steps where it ends), and continuous where it ends
    numeric = (q_arr[2:300] - q_arr[:298]) / (2 * dt_ns * 1e-9)
    assert_allclose(qd_arr[1:299], numeric, rtol=0, atol=1e-5)
    assert_allclose(qd_arr[299], QD_D, rtol=0, atol=5e-3)
    assert_array_equal(qd_arr[300], QD_D)
    assert hold.phase(times[-1]) == "live"
    assert hold.phase(t0 + 150 * MS) == "recovering"
    assert hold.blend(t0 + 150 * MS) == pytest.approx(0.5)


def test_a_hold_during_recovery_freezes_where_it_is_told() -> None:
    hold = HoldReference(0.3)
    hold.hold(HOME, 0)
    hold.release(0)
    hold.reference(100 * MS, Q_D, QD_D)
    assert hold.hold(Q_D - 0.001, 100 * MS)
    assert_array_equal(hold.reference(110 * MS, Q_D, QD_D)[0], Q_D - 0.001)
    immediate = HoldReference(0.0)
    immediate.hold(HOME, 0)
    immediate.release(5 * MS)
    assert immediate.reference(5 * MS, Q_D, QD_D)[0] is Q_D


def test_core_desired_acceleration_override_and_dt_never_negative(nominal) -> None:  # type: ignore[no-untyped-def]
    plain, held = twin(nominal), twin(nominal)
    plain.command(0, HOME, ZERO, Q_D, QD_D)
    held.command(0, HOME, ZERO, Q_D, QD_D)
    # without the override the acceleration is the difference of the setpoint velocities
    a = plain.command(DT_NS, HOME, ZERO, HOME, ZERO)
    b = held.command(DT_NS, HOME, ZERO, HOME, ZERO, desired_acceleration=ZERO)
    assert not np.array_equal(a, b)
    law = build_law("flc", nominal)
    law.step(HOME, ZERO, Q_D, QD_D, ZERO, 0.0)
    assert_array_equal(b, law.step(HOME, ZERO, HOME, ZERO, ZERO, DT_NS * 1e-9))
    # an earlier stamp (a real-time hold command stamped by the node clock, then a state
    # stamped a moment before it): integrates over dt = 0, not backwards
    c = held.command(DT_NS - 1000, HOME, ZERO, HOME + 0.01, ZERO, desired_acceleration=ZERO)
    assert_array_equal(c, law.step(HOME, ZERO, HOME + 0.01, ZERO, ZERO, 0.0))


# --- LinkMonitor ---------------------------------------------------------------------------


def test_link_monitor_lockstep_counts_missed_ticks_and_clears_after_a_clean_while() -> None:
    link = LinkMonitor(DT_NS, 20 * MS, 500 * MS)
    link.delivered(0, 0)
    assert not link.faulty(0) and link.message(0) == "master link clean"
    for k in (1, 2, 3):
        link.missed(k * DT_NS)
    link.delivered(4 * DT_NS, 4 * DT_NS)
    assert link.faulty(4 * DT_NS)
    assert link.message(4 * DT_NS) == (
        "communication fault: 3 setpoint(s) missing (longest gap 8 ms)"
    )
    assert link.faulty(3 * DT_NS + 499 * MS)
    assert not link.faulty(3 * DT_NS + 500 * MS)
    assert link.message(3 * DT_NS + 500 * MS) == "master link clean again"
    link.missed(600 * MS)  # a new episode: its own counts, the totals go on
    assert link.message(600 * MS).startswith("communication fault: 1 setpoint(s) missing")
    assert link.values()["missing"] == 4 and link.values()["episodes"] == 2


def test_link_monitor_real_time_gaps_late_and_reordered() -> None:
    link = LinkMonitor(DT_NS, 20 * MS, 500 * MS)
    link.delivered(0, 1 * MS, age_ns=1 * MS, count_gaps=True)
    link.delivered(DT_NS + 500_000, 3 * MS, age_ns=1 * MS, count_gaps=True)  # jitter: fine
    assert not link.faulty(3 * MS)
    link.delivered(10 * DT_NS, 25 * MS, age_ns=5 * MS, count_gaps=True)  # 8 missing
    link.delivered(11 * DT_NS, 60 * MS, age_ns=38 * MS, count_gaps=True)  # late
    link.reordered(61 * MS)
    text = link.message(61 * MS)
    assert text.startswith("communication fault: 8 setpoint(s) missing (longest gap 18 ms)")
    assert "1 late (up to 38 ms old, limit 20 ms)" in text and "1 reordered" in text
    values = link.values()
    assert (values["missing"], values["late"], values["reordered"]) == (8, 1, 1)
    assert values["max_age_ms"] == 38.0


# --- the node --------------------------------------------------------------------------------


class Captured(ControllerHarness):
    """The node with stamps in ns; setpoints default to (Q_D, QD_D), states to HOME at rest."""

    def state(self, t: int, q: np.ndarray = HOME, qd: np.ndarray = ZERO) -> None:
        self.node.on_state(joint_state(t, q, qd, ZERO))

    def setpoint(self, t: int, q_d: np.ndarray = Q_D, qd_d: np.ndarray = QD_D) -> None:
        self.node.on_setpoint(joint_state(t, q_d, qd_d))

    def empty(self, t: int) -> None:
        self.node.on_setpoint(joint_state(t))  # names only: nothing delivered


def moving(k: int) -> np.ndarray:
    """A measured position that changes every step (so a frozen reference shows)."""
    return HOME + np.array([1e-5, 1e-3, -1e-3, 5e-4]) * k


def test_node_declares_the_safety_parameters(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)
    node = cap.node
    expected = {
        "setpoint_timeout_s": 0.030,
        "state_timeout_periods": 3,
        "intruder_poll_s": 0.2,
        "intruder_adopt_after_s": 0.25,
        "intruder_clear_after_s": 0.5,
        "lockstep_setpoint_wait_s": 1.0,
        "lockstep_state_wait_s": 3.0,
        "recover_s": 0.3,
        "link_age_warn_s": 0.02,
    }
    for name, value in expected.items():
        assert node.get_parameter(name).value == pytest.approx(value), name
        assert node.describe_parameter(name).read_only, name
    cap.close()


def test_nan_state_is_dropped_and_never_used_the_good_one_of_its_stamp_is(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    node = cap.node
    cap.setpoint(0)
    bad = HOME.copy()
    bad[2] = math.nan
    cap.state(0, bad)
    assert cap.commands == [] and node.core.commands == 0
    assert node.dropped["/slave/measured_js"] == 1
    far = HOME + np.array([0.0, 0.0, 100.0, 0.0])  # outside the physical range
    cap.state(0, far)
    assert cap.commands == [] and node.dropped["/slave/measured_js"] == 2
    cap.state(0, moving(1))  # the real state of stamp 0 still comes: taken
    assert len(cap.commands) == 1
    assert_array_equal(
        effort(cap.commands[0]), twin(nominal).command(0, moving(1), ZERO, Q_D, QD_D)
    )
    level, message, values = cap.status("controller: input")
    assert level == 1 and "dropped 2 bad message(s)" in message
    assert values["dropped_malformed"] == "1" and values["dropped_out_of_range"] == "1"
    assert values["dropped /slave/measured_js"] == "2"
    cap.close()


def test_bad_setpoints_with_the_same_or_a_later_stamp_do_not_block_the_real_one(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    ref = twin(nominal)
    cap.state(0)
    nan = Q_D.copy()
    nan[0] = math.nan
    cap.setpoint(0, nan)
    cap.setpoint(5 * DT_NS, nan)  # a bad one from the future: dropped, gate unmoved
    cap.node.on_setpoint(joint_state(0, Q_D[:3], QD_D[:3], names=["translation", "x", "y"]))
    assert cap.commands == []
    cap.setpoint(0)
    assert len(cap.commands) == 1
    assert_array_equal(effort(cap.commands[0]), ref.command(0, HOME, ZERO, Q_D, QD_D))
    assert cap.node.dropped[SLAVE_SETPOINT] == 3
    cap.setpoint(0)  # a duplicate: out of order, dropped; nothing answered twice
    assert len(cap.commands) == 1 and cap.node.dropped[SLAVE_SETPOINT] == 4
    cap.state(DT_NS)
    cap.setpoint(DT_NS)
    assert len(cap.commands) == 2
    cap.close()


def test_lockstep_empty_marker_repeats_the_last_setpoint_then_the_watchdog_holds(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    ref = twin(nominal)
    cap.state(0, moving(0))
    cap.setpoint(0)
    assert_array_equal(effort(cap.commands[0]), ref.command(0, moving(0), ZERO, Q_D, QD_D))
    # ticks 1..15: nothing delivered (30 ms: not more than the timeout): the last setpoint
    for k in range(1, 16):
        cap.empty(k * DT_NS)
        cap.state(k * DT_NS, moving(k))
        want = ref.command(k * DT_NS, moving(k), ZERO, Q_D, QD_D)
        assert_array_equal(effort(cap.commands[k]), want, err_msg=str(k))
    assert cap.status("controller: setpoints")[0] == 0
    # published when it changed (tick 1), not at every step
    level, message, values = cap.status("controller: master link")
    assert (level, message) == (1, "communication fault: 1 setpoint(s) missing (longest gap 2 ms)")
    assert stamp(cap.diagnostics[-1]) == DT_NS
    # tick 16: 32 ms without a setpoint: hold at the position measured now, zero velocity
    hold_point = moving(16)
    for k in range(16, 20):
        cap.state(k * DT_NS, moving(k))
        cap.empty(k * DT_NS)
        want = ref.command(k * DT_NS, moving(k), ZERO, hold_point, ZERO, desired_acceleration=ZERO)
        assert_array_equal(effort(cap.commands[k]), want, err_msg=str(k))
        tracking = twin(nominal).command(k * DT_NS, moving(k), ZERO, Q_D, QD_D)
        assert not np.array_equal(want, tracking)  # the assertion can tell them apart
    level, message, values = cap.status("controller: setpoints")
    assert level == 3 and message == "no setpoints for 32 ms (limit 30 ms): holding"
    assert values["reference"] == "holding" and values["holding_for"] == "setpoints stale"
    # delivered again at tick 20: from the hold point to the live setpoint over 0.3 s
    hold = HoldReference(0.3)
    hold.hold(hold_point, 0)
    hold.release(20 * DT_NS)
    recover_steps = 150
    for k in range(20, 20 + recover_steps + 3):
        live = Q_D + QD_D * ((k - 20) * DT_NS * 1e-9)
        cap.setpoint(k * DT_NS, live)
        cap.state(k * DT_NS, moving(k))
        q_d, qd_d = hold.reference(k * DT_NS, live, QD_D)
        if k == 20:
            assert_array_equal(q_d, hold_point)
        want = ref.command(k * DT_NS, moving(k), ZERO, q_d, qd_d)
        assert_array_equal(effort(cap.commands[k]), want, err_msg=str(k))
    assert q_d is live  # on the live setpoint again
    assert cap.status("controller: setpoints")[0] == 0
    assert cap.node.dropped[SLAVE_SETPOINT] == 0  # the markers are no bad input
    assert cap.status("controller: input")[0] == 0
    cap.close()


def test_lockstep_no_setpoint_yet_holds_at_the_measurement(rclpy_context: Any, nominal) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    ref = twin(nominal)
    cap.empty(0)
    cap.state(0, moving(3))
    want = ref.command(0, moving(3), ZERO, moving(3), ZERO, desired_acceleration=ZERO)
    assert_array_equal(effort(cap.commands[0]), want)
    level, message, _ = cap.status("controller: setpoints")
    assert (level, message) == (3, "no setpoint delivered yet: holding")
    cap.close()


def test_lockstep_waits_for_the_first_setpoint_message_as_long_as_it_takes(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    cap.state(0)
    cap.wall += 30.0  # the ring starting slowly is no fault
    cap.node.check_deadline()
    assert cap.commands == []
    cap.setpoint(0)
    assert_array_equal(effort(cap.commands[0]), twin(nominal).command(0, HOME, ZERO, Q_D, QD_D))
    cap.close()


def test_lockstep_missing_setpoint_message_waits_once_then_answers_at_once(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    ref = twin(nominal)
    cap.state(0)
    cap.setpoint(0)
    ref.command(0, HOME, ZERO, Q_D, QD_D)
    cap.state(DT_NS)
    cap.wall += 0.99
    cap.node.check_deadline()
    assert len(cap.commands) == 1
    cap.wall += 0.02
    cap.node.check_deadline()  # 1.01 s: taken as nothing delivered, the last setpoint
    assert len(cap.commands) == 2
    assert_array_equal(effort(cap.commands[1]), ref.command(DT_NS, HOME, ZERO, Q_D, QD_D))
    assert cap.status("controller: setpoints")[2]["lockstep_fallback_steps"] == "1"
    # the link's end sent nothing since: answered at once (one wait, not one per step)
    cap.state(2 * DT_NS)
    assert len(cap.commands) == 3
    assert_array_equal(effort(cap.commands[2]), ref.command(2 * DT_NS, HOME, ZERO, Q_D, QD_D))
    # it is back (its message of stamp 2 comes late): stamp 3 waits for its own again
    cap.setpoint(2 * DT_NS, Q_D + 0.002)
    cap.state(3 * DT_NS)
    assert len(cap.commands) == 3
    cap.setpoint(3 * DT_NS, Q_D + 0.001)
    assert len(cap.commands) == 4
    want = ref.command(3 * DT_NS, HOME, ZERO, Q_D + 0.001, QD_D)
    assert_array_equal(effort(cap.commands[3]), want)
    assert cap.node.supervisor.setpoint_fallbacks == 2
    cap.close()


def test_intruder_is_reported_with_its_name_and_the_controller_holds(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context)
    ref = twin(nominal)
    cap.node.poll_intruders()
    cap.state(0, moving(0))
    cap.setpoint(0)
    ref.command(0, moving(0), ZERO, Q_D, QD_D)
    assert cap.status("controller: intruders")[0] == 0
    cap.publishers[SLAVE_SETPOINT] = ["/bridge", "/rogue"]
    cap.wall += 0.2
    cap.node.poll_intruders()
    level, message, values = cap.status("controller: intruders")
    assert level == 2
    assert "/rogue" in message and "/slave/setpoint_js" in message and "bridge" in message
    assert values["intruders"] == "/rogue"
    assert float(values["detected_wall_time"]) == pytest.approx(EPOCH + 100.2)
    # held: the state is answered at once (no setpoint needed), reference at moving(1)
    for k in (1, 2):
        cap.state(k * DT_NS, moving(k))
        cap.setpoint(k * DT_NS, Q_D + 0.01)  # the intruder's or not: not used
        want = ref.command(k * DT_NS, moving(k), ZERO, moving(1), ZERO, desired_acceleration=ZERO)
        assert_array_equal(effort(cap.commands[k]), want, err_msg=str(k))
    assert cap.status("controller: setpoints")[2]["holding_for"].startswith("intruders")
    # gone: setpoints are used again, from the hold point
    cap.publishers[SLAVE_SETPOINT] = ["/bridge"]
    cap.node.poll_intruders()
    assert cap.status("controller: intruders")[0] == 0
    assert cap.status("controller: intruders")[2]["ever_seen"] == "/rogue"
    cap.state(3 * DT_NS, moving(3))
    assert len(cap.commands) == 3  # waits for its setpoint again
    cap.setpoint(3 * DT_NS)
    want = ref.command(3 * DT_NS, moving(3), ZERO, moving(1), ZERO)
    assert_array_equal(effort(cap.commands[3]), want)
    cap.close()


def test_an_intruders_setpoints_are_refused_from_the_first_one(rclpy_context: Any, nominal) -> None:  # type: ignore[no-untyped-def]
    """Told apart by publication sequence numbers, before the graph could name it: its
    setpoint never becomes a reference, and the controller holds while it publishes."""
    cap = Captured(rclpy_context)
    ref = twin(nominal)
    cap.state(0, moving(0))
    cap.node.on_setpoint(joint_state(0, Q_D, QD_D), 900)  # the bridge's stream
    ref.command(0, moving(0), ZERO, Q_D, QD_D)
    cap.state(DT_NS, moving(1))
    cap.node.on_setpoint(joint_state(DT_NS, Q_D + 0.3, QD_D), 1)  # a second publisher's
    level, message, values = cap.status("controller: intruders")
    assert level == 2, message
    assert "/slave/setpoint_js: a second publisher, not yet named by discovery" in message
    assert values["refused_messages"] == "1" and values["named_wall_time"] == ""
    # Held (answered at once, no setpoint needed), at the position of the hold.
    want = ref.command(DT_NS, moving(1), ZERO, moving(1), ZERO, desired_acceleration=ZERO)
    assert_array_equal(effort(cap.commands[1]), want)
    assert cap.node.supervisor.latest_setpoint is not None
    (
        assert_array_equal(cap.node.supervisor.latest_setpoint[1], Q_D),
        "the intruder's setpoint was used",
    )
    # Quiet for intruder_clear_after_s: cleared by the next poll; the bridge's go on.
    cap.wall += 0.6
    cap.node.poll_intruders()
    assert cap.status("controller: intruders")[0] == 0
    cap.close()


def test_a_second_master_is_seen_on_the_master_stream(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)
    cap.node.on_watched(MASTER_SETPOINT, 40)
    assert not cap.node.intruders_present()
    cap.node.on_watched(MASTER_SETPOINT, 41)
    cap.node.on_watched(MASTER_SETPOINT, 3)  # numbered from 1: another writer
    assert cap.node.intruders_present()
    assert "intruders" in cap.node.hold_causes()
    level, message, _ = cap.status("controller: intruders")
    assert level == 2 and f"{MASTER_SETPOINT}: a second publisher" in message
    cap.close()


def test_intruder_on_the_master_topic_also_holds(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)
    cap.publishers[MASTER_SETPOINT] = ["/master", "/ns/teleop_hijack"]
    cap.node.poll_intruders()
    assert cap.diagnostics, "an intruder is published at once"
    level, message, _ = cap.status("controller: intruders")
    assert level == 2 and "/ns/teleop_hijack" in message and MASTER_SETPOINT in message
    assert cap.node.hold_causes() == ["intruders", "no setpoint delivered yet"]
    cap.close()


def test_lockstep_state_stale_is_reported_by_the_wall_timer_without_commands(
    rclpy_context: Any,
) -> None:
    cap = Captured(rclpy_context, lockstep_state_wait_s=1.0)
    cap.state(0)
    cap.setpoint(0)
    published = len(cap.diagnostics)
    cap.wall += 0.9
    cap.node.check_deadline()
    assert len(cap.diagnostics) == published
    cap.wall += 0.2
    cap.node.check_deadline()
    assert len(cap.diagnostics) == published + 1 and len(cap.commands) == 1
    level, message, _ = cap.status("controller: state")
    assert level == 3 and message.startswith("no state for more than 1 s of wall time")
    cap.node.check_deadline()
    assert len(cap.diagnostics) == published + 1  # once, not every tick
    cap.state(DT_NS)
    cap.setpoint(DT_NS)
    assert cap.status("controller: state")[0] == 0
    cap.close()


def test_lockstep_end_of_the_run_is_not_a_stale_state(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context, duration_s=0.002)
    for k in (0, 1):
        cap.state(k * DT_NS)
        cap.setpoint(k * DT_NS)
    published = len(cap.diagnostics)
    cap.wall += 5.0
    cap.node.check_deadline()
    assert len(cap.diagnostics) == published
    assert cap.status("controller: state")[0] == 0
    cap.close()


def test_real_time_state_watchdog_publishes_hold_commands_then_recovers(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, use_sim_time=False)
    ref = twin(nominal)
    t0 = 5_000 * MS
    cap.now = t0
    cap.setpoint(t0 - 1 * MS)
    cap.state(t0, moving(0), QD_D)
    # the setpoint 1 ms older than the state: tracked where it is at the state's time
    at_state = Q_D + QD_D * 1e-3
    assert_array_equal(effort(cap.commands[0]), ref.command(t0, moving(0), QD_D, at_state, QD_D))
    cap.now = t0 + 6 * MS  # 3 periods: not more than the timeout
    cap.node.on_control_timer()
    assert len(cap.commands) == 1
    for n, dt in enumerate((7, 9, 11)):
        cap.now = t0 + dt * MS
        cap.node.on_control_timer()
        assert len(cap.commands) == 2 + n
        assert stamp(cap.commands[-1]) == cap.now
        want = ref.command(cap.now, moving(0), ZERO, moving(0), ZERO, desired_acceleration=ZERO)
        assert_array_equal(effort(cap.commands[-1]), want)
    level, message, values = cap.status("controller: state")
    assert level == 3 and message.startswith("no states for 7 ms (limit 6 ms)")
    assert values["hold_commands"] == "1"  # published when it changed
    assert cap.status("controller: setpoints")[0] == 0  # 11 ms: the setpoints are fine
    # the state is back: the hold is released; from the hold point back to the setpoint
    cap.now = t0 + 12 * MS
    cap.setpoint(t0 + 11 * MS)
    cap.state(t0 + 12 * MS, moving(1))
    want = ref.command(t0 + 12 * MS, moving(1), ZERO, moving(0), ZERO)
    assert_array_equal(effort(cap.commands[-1]), want)
    assert cap.status("controller: state")[0] == 0
    assert cap.node.supervisor.hold_commands == 3
    cap.close()


def test_real_time_setpoint_watchdog_holds_on_the_node_clock(rclpy_context: Any, nominal) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, use_sim_time=False)
    ref = twin(nominal)
    t0 = 5_000 * MS
    cap.now = t0
    cap.setpoint(t0)
    cap.state(t0, moving(0))
    ref.command(t0, moving(0), ZERO, Q_D, QD_D)
    # states go on every 2 ms, the setpoints stopped: 30 ms is still fine
    for k in range(1, 16):
        cap.now = t0 + k * DT_NS
        cap.state(cap.now, moving(k))
        # the last setpoint, carried forward with its velocity to the state's time
        want = ref.command(cap.now, moving(k), ZERO, Q_D + QD_D * (k * DT_NS * 1e-9), QD_D)
        assert_array_equal(effort(cap.commands[-1]), want, err_msg=str(k))
    assert cap.status("controller: setpoints")[0] == 0
    # the timer, between two states, sees 31 ms: STALE (no command: the state is fresh)
    cap.now = t0 + 31 * MS
    cap.node.on_control_timer()
    level, message, _ = cap.status("controller: setpoints")
    assert (level, message) == (3, "no setpoints for 31 ms (limit 30 ms): holding")
    assert stamp(cap.diagnostics[-1]) == t0 + 31 * MS
    assert len(cap.commands) == 16
    # the next states are held at the position measured when the hold began
    for k in range(16, 19):
        cap.now = t0 + k * DT_NS
        cap.state(cap.now, moving(k))
        want = ref.command(cap.now, moving(k), ZERO, moving(16), ZERO, desired_acceleration=ZERO)
        assert_array_equal(effort(cap.commands[-1]), want, err_msg=str(k))
    cap.close()


def test_real_time_reordered_setpoint_is_a_link_fault_not_bad_input(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, use_sim_time=False)
    ref = twin(nominal)
    t0 = 5_000 * MS
    cap.now = t0 + 1 * MS
    cap.setpoint(t0, Q_D)
    cap.now = t0 + 2 * MS
    cap.setpoint(t0 + 2 * MS, Q_D + 0.001)
    cap.setpoint(t0 + 1 * MS, Q_D + 0.5)  # overtaken by the newer one: not used
    cap.state(t0 + 2 * MS)
    want = ref.command(t0 + 2 * MS, HOME, ZERO, Q_D + 0.001, QD_D)
    assert_array_equal(effort(cap.commands[-1]), want)
    level, message, values = cap.status("controller: master link")
    assert (level, message) == (1, "communication fault: 1 reordered")
    assert cap.status("controller: input")[0] == 0
    assert cap.node.dropped[SLAVE_SETPOINT] == 1
    # clean for 0.5 s: OK again (the timer publishes it)
    cap.now = t0 + 503 * MS
    cap.node.on_control_timer()
    assert cap.status("controller: master link")[:2] == (0, "master link clean again")
    # late (older than 20 ms on arrival) is a link fault too, and the stamp gap since
    # the last setpoint counts the ones missing in it (a new episode: its own counts)
    cap.now = t0 + 600 * MS
    cap.setpoint(t0 + 560 * MS)
    cap.node.on_control_timer()
    level, message, values = cap.status("controller: master link")
    assert (level, message) == (
        1,
        "communication fault: 278 setpoint(s) missing (longest gap 558 ms), "
        "1 late (up to 40 ms old, limit 20 ms)",
    )
    assert (values["late"], values["reordered"], values["missing"]) == ("1", "1", "278")
    cap.close()


def test_node_with_nothing_wrong_computes_what_the_batch_engine_does(rclpy_context: Any) -> None:
    """The gates, watchdogs and hold leave a healthy lock-step run's commands bit for bit
    what the batch engine computes (which test_batch_matches_ros holds to the graph)."""
    batch = pytest.importorskip("sinus_bringup.engine.batch")  # the engine, where it is installed
    scenario = SCENARIOS / "actuator_sensor.yaml"
    dither_nm = [float(d) for d in yaml.safe_load(scenario.read_text()).get("dither_nm", [0.0] * 4)]
    result = batch.run(str(scenario), controller="adaptive", seed=7, duration_s=0.3)
    a = result.arrays
    cap = Captured(rclpy_context, controller="adaptive", seed=7, dither_nm=dither_nm)
    node = cap.node
    for k, t in enumerate(a["stamps"].tolist()):
        arrivals = [
            (
                node.on_state_estimate,
                joint_state(t, a["estimate_position"][k], None, a["actuator_estimate"][k]),
            ),
            (
                node.on_sensor_fault_estimate,
                joint_state(t, a["encoder_estimate"][k], None, ZERO),
            ),
            (
                node.on_state,
                joint_state(
                    t, a["measured_position"][k], a["measured_velocity"][k], a["measured_effort"][k]
                ),
            ),
            (
                node.on_setpoint,
                joint_state(t, a["setpoint_position"][k], a["setpoint_velocity"][k]),
            ),
        ]
        for i in np.roll(np.arange(4), k % 4):  # every arrival order
            callback, msg = arrivals[i]
            callback(msg)
        assert len(cap.commands) == k + 1, k
    got = np.array([effort(m) for m in cap.commands])
    assert_array_equal(got, a["command"])
    assert_array_equal(np.array([g.position for g in cap.gains]), a["gain_scale"])
    assert cap.node.supervisor.fallbacks == 0 and cap.node.supervisor.hold.holds == 0
    for name in ("setpoints", "state", "intruders", "master link", "input"):
        assert cap.status(f"controller: {name}")[0] == 0, name
    cap.close()


def test_real_time_without_any_setpoint_no_command_and_stale(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context, use_sim_time=False)
    t0 = 5_000 * MS
    for k in range(16):
        cap.now = t0 + k * DT_NS
        cap.state(cap.now)
    cap.node.on_control_timer()
    assert cap.commands == [] and cap.diagnostics == []  # 30 ms: nothing to say yet
    cap.now = t0 + 31 * MS
    cap.node.on_control_timer()
    assert cap.commands == []
    level, message, _ = cap.status("controller: setpoints")
    assert (level, message) == (3, "no setpoint delivered yet: no commands (the plant brakes)")
    cap.close()


def test_a_failing_graph_query_changes_nothing(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)

    def broken(topic: str) -> list[str]:
        raise RuntimeError("context shut down")

    cap.node.publisher_query = broken
    cap.node.poll_intruders()  # logged, not raised
    assert not cap.node.intruders_present() and cap.diagnostics == []
    cap.close()


def test_the_way_back_is_stretched_so_the_reference_stays_under_the_velocity_limit() -> None:
    from sinus_ftc_controller.controller_core import HoldReference

    limit = np.array([0.05, 4.0, 5.0, 3.0])
    hold = HoldReference(0.3, limit)
    hold.hold(np.zeros(4), 0)
    hold.release(1_000_000_000)
    live = np.array([0.02, 0.0, 3.0, 0.0])  # 3 rad of deflection away: 0.9 s at 5 rad/s
    dt = 2_000_000
    q_prev = None
    peak = np.zeros(4)
    for k in range(0, 1000):
        t = 1_000_000_000 + k * dt
        q_d, qd_d = hold.reference(t, live, np.zeros(4))
        peak = np.maximum(peak, np.abs(qd_d))
        if q_prev is not None:
            assert np.all(np.abs(q_d - q_prev) <= 1.001 * limit * dt * 1e-9)
        q_prev = q_d
    assert hold.recover_ns == round(1.5 * 3.0 / 5.0 * 1e9)
    assert np.all(peak <= 1.001 * limit)
    assert_array_equal(q_prev, live)  # back on the live setpoint at the end


def test_real_time_diagnostics_keep_a_gap_but_no_change_is_lost(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    """A lagging loop flips levels every few periods: real time publishes /diagnostics
    at most every realtime_diagnostics_gap_s, and a change held back goes out with the
    first publication after the gap."""
    cap = Captured(rclpy_context, use_sim_time=False, realtime_diagnostics_gap_s=0.05)
    t0 = 5_000 * MS
    cap.now = t0
    cap.setpoint(t0 - 1 * MS)
    cap.state(t0, moving(0), QD_D)
    first = len(cap.diagnostics)
    assert first == 1  # the first command's statuses
    for dt in range(7, 40, 2):  # states stop: the state watchdog trips at 7 ms
        cap.now = t0 + dt * MS
        cap.node.on_control_timer()
    assert len(cap.diagnostics) == first  # within the gap: held back
    cap.now = t0 + 51 * MS
    cap.node.on_control_timer()
    assert len(cap.diagnostics) == first + 1
    assert cap.status("controller: state")[0] == 3  # the held-back change, now out
    cap.close()
