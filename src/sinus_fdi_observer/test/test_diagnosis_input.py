"""The diagnosis node's input gates: what it receives is checked before the observer sees it.

The node's callbacks are called directly with hand-made messages and its publishers
replaced by lists (no DDS traffic, exact); `core.step` is wrapped to record what reaches
the observer. A run attacked with bad messages is compared with the same run without them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.time import Time
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import stamp_ns
from sinus_common.testing import build_node, capture
from sinus_fdi_observer.diagnosis_node import DiagnosisNode
from sinus_fdi_observer.status import INPUT_STATUS
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.ranges import drive_speed_limit, input_range
from sinus_robot_sim.slave import default_plant_file

DT_NS = 2_000_000  # 500 Hz lock-step stamps
T0_NS = 1_000_000_000  # the first step's stamp: /clock 0 would switch the clock check off
MEASURED = contract.MEASURED_JS.name
COMMAND = contract.SERVO_JF.name
PLANT = load_plant_params(default_plant_file())
STEPS = 30

Q = np.array([0.020, 0.3, 1.2, 0.5])
V = np.array([0.004, -0.1, 0.2, 0.05])
TAU = np.array([0.0011, -0.0004, 0.0003, 0.00005])
U = np.array([0.001, -0.0005, 0.0002, 0.0001])


def stamp(k: int) -> int:
    return T0_NS + k * DT_NS


def measurement(k: int) -> JointState:
    """The healthy measurement of step k (stamp T0 + k DT), a little different each step."""
    wave = math.sin(0.3 * k)
    return joint_state(stamp(k), Q + 1e-3 * wave, V * (1.0 + wave), TAU * (1.0 - 0.5 * wave))


def command(k: int) -> JointState:
    return joint_state(stamp(k), effort=U * math.cos(0.2 * k))


class Captured:
    """A diagnosis node whose publishers append to lists (`sinus_common.testing.capture`);
    `stepped` lists the stamps `core.step` was called with (what reached the observer)."""

    def __init__(self, context: Any, **params: Any) -> None:
        params.setdefault("use_sim_time", True)  # lock-step unless a test says otherwise
        params.setdefault("observer", "gmo")  # no identified model to load: fast
        self.node = build_node(DiagnosisNode, context, **params)
        self.estimates: list[JointState] = []
        self.residuals: list[JointState] = []
        self.diagnostics: list[DiagnosticArray] = []
        capture(
            self.node,
            pub_estimate=self.estimates,
            pub_sensor=[],
            pub_residuals=self.residuals,
            pub_thresholds=[],
            pub_diag=self.diagnostics,
        )
        self.stepped: list[int] = []
        step = self.node.core.step

        def counted(t_ns: int, *args: Any) -> Any:
            self.stepped.append(t_ns)
            return step(t_ns, *args)

        self.node.core.step = counted

    def clock(self, t_ns: int) -> None:
        """/clock at t_ns (lock-step)."""
        self.node.get_clock().set_ros_time_override(Time(nanoseconds=t_ns))

    def step(self, k: int) -> None:
        """One lock-step cycle: /clock, the measurement, then the command answering it."""
        self.clock(stamp(k))
        self.node.on_measured(measurement(k))
        self.node.on_command(command(k))

    def joint_arrays(self) -> list[list[Any]]:
        """The per-joint statuses of every array published with a step."""
        return [
            [s for s in a.status if s.name != INPUT_STATUS]
            for a in self.diagnostics
            if any(s.name == f"diagnosis: {JOINT_NAMES[0]}" for s in a.status)
        ]

    def close(self) -> None:
        self.node.destroy_node()


def input_statuses(arrays: list[DiagnosticArray]) -> list[tuple[int, str, dict[str, str]]]:
    return [
        (s.level[0], s.message, {kv.key: kv.value for kv in s.values})
        for a in arrays
        for s in a.status
        if s.name == INPUT_STATUS
    ]


@pytest.fixture
def reference(rclpy_context: Any) -> Iterator[Captured]:
    """STEPS healthy lock-step cycles, nothing bad in them."""
    ref = Captured(rclpy_context)
    for k in range(STEPS):
        ref.step(k)
    yield ref
    ref.close()


def test_the_slave_range_holds_what_the_plant_can_do() -> None:
    physical = input_range(PLANT)
    speed = drive_speed_limit(PLANT)
    # faster than the stuck rotation drive spins the hub into its stop (~140 rad/s)
    assert speed[1] > 500.0 and speed[0] > 1.0
    np.testing.assert_array_equal(physical.velocity_max, speed)
    np.testing.assert_array_equal(physical.effort_max, 2.0 * PLANT.torque_limit)
    assert np.all(physical.position_low < PLANT.limits.lower)
    assert np.all(physical.position_high > PLANT.limits.upper)


def test_a_healthy_run_passes_everything_and_says_so(reference: Captured) -> None:
    assert reference.stepped == [stamp(k) for k in range(STEPS)]
    assert reference.node.dropped == {}
    statuses = input_statuses(reference.diagnostics)
    assert statuses and all(level == 0 for level, _, _ in statuses)
    # every array published with a step carries the input status, after the joints
    assert all(a.status[-1].name == INPUT_STATUS for a in reference.diagnostics)
    assert [s.name for s in reference.diagnostics[0].status[:-1]] == [
        f"diagnosis: {j}" for j in JOINT_NAMES
    ]
    # The first step's array: nothing stamped before step 0 was counted yet.
    _level, message, values = statuses[0]
    assert (message, values["accepted"], values["dropped"]) == ("all 0 messages accepted", "0", "0")


def bad_measurements() -> dict[str, tuple[str, JointState]]:
    """Defects of the measurement of step 5 (the stamp of the real one), by reason."""

    def m5() -> JointState:
        return measurement(5)

    nan, inf, names, missing, short, far, fast, strong = (m5() for _ in range(8))
    nan.position = [Q[0], math.nan, Q[2], Q[3]]
    inf.velocity = [0.0, 0.0, math.inf, 0.0]
    names.name = ["translation", "rotation", "bend", "gripper"]
    missing.name = list(JOINT_NAMES[:3])
    short.effort = list(TAU[:3])
    far.position = [Q[0], Q[1], 9.0, Q[3]]  # deflection far past 270 deg
    fast.velocity = [0.0, 1e5, 0.0, 0.0]
    strong.effort = [0.0, 0.0, 0.0, 3.0 * PLANT.torque_limit[3]]
    return {
        "nan": ("malformed", nan),
        "inf": ("malformed", inf),
        "wrong names": ("malformed", names),
        "missing name": ("malformed", missing),
        "short": ("malformed", short),
        "position": ("out_of_range", far),
        "velocity": ("out_of_range", fast),
        "effort": ("out_of_range", strong),
    }


@pytest.mark.parametrize("defect", sorted(bad_measurements()))
def test_a_bad_measurement_is_dropped_and_never_reaches_the_observer(
    rclpy_context: Any, reference: Captured, defect: str
) -> None:
    reason, bad = bad_measurements()[defect]
    run = Captured(rclpy_context)
    for k in range(5):
        run.step(k)
    stepped, published = list(run.stepped), len(run.estimates)
    run.clock(stamp(5))
    run.node.on_measured(bad)
    assert run.stepped == stepped and len(run.estimates) == published  # not fed
    assert run.node.dropped == {MEASURED: 1}
    assert dict(run.node.gates[MEASURED].rejected) == {reason: 1}
    # The real measurement of the same stamp still passes, and the run goes on as if the
    # bad one had never come: the observer's outputs are the reference's, bit for bit.
    run.node.on_measured(measurement(5))
    run.node.on_command(command(5))
    for k in range(6, STEPS):
        run.step(k)
    assert run.stepped == reference.stepped
    assert run.estimates == reference.estimates
    assert run.residuals == reference.residuals
    assert run.joint_arrays() == reference.joint_arrays()
    run.close()


def test_a_bad_command_is_dropped_and_the_real_one_of_its_stamp_is_paired(
    rclpy_context: Any, reference: Captured
) -> None:
    run = Captured(rclpy_context)
    for k in range(7):
        run.step(k)
    run.clock(stamp(7))
    run.node.on_measured(measurement(7))
    nan = command(7)
    nan.effort = [0.0, math.nan, 0.0, 0.0]
    strong = command(7)
    strong.effort = [0.0, 0.0, 10.0 * PLANT.torque_limit[2], 0.0]
    renamed = command(7)
    renamed.name = ["translation", "rotation", "deflection", "jaw"]
    for bad in (nan, strong, renamed):
        run.node.on_command(bad)
    assert run.node.dropped == {COMMAND: 3}
    assert dict(run.node.gates[COMMAND].rejected) == {"malformed": 2, "out_of_range": 1}
    run.node.on_command(command(7))  # the real one
    for k in range(8, STEPS):
        run.step(k)
    assert run.stepped == reference.stepped
    assert run.estimates == reference.estimates
    run.close()


def test_stamps_out_of_order_are_dropped(rclpy_context: Any, reference: Captured) -> None:
    run = Captured(rclpy_context)
    for k in range(10):
        run.step(k)
    run.node.on_measured(measurement(9))  # again
    run.node.on_measured(measurement(4))  # older
    run.node.on_command(command(3))
    assert dict(run.node.gates[MEASURED].rejected) == {"out_of_order": 2}
    assert dict(run.node.gates[COMMAND].rejected) == {"out_of_order": 1}
    assert run.node.dropped == {MEASURED: 2, COMMAND: 1}
    for k in range(10, STEPS):
        run.step(k)
    assert run.stepped == reference.stepped
    assert run.estimates == reference.estimates
    run.close()


def test_lockstep_drops_a_stamp_ahead_of_the_clock_but_not_one_behind(rclpy_context: Any) -> None:
    run = Captured(rclpy_context, input_clock_tolerance_s=0.5)
    run.step(0)
    run.clock(stamp(1))
    ahead = measurement(1)
    ahead.header.stamp.sec += 10  # 10 s ahead of /clock: another time base
    run.node.on_measured(ahead)
    assert dict(run.node.gates[MEASURED].rejected) == {"stale_or_future": 1}
    assert run.stepped == [stamp(0)]
    # The future stamp did not advance the gate: the real measurement of step 1 passes.
    run.node.on_measured(measurement(1))
    assert run.stepped == [stamp(0), stamp(1)]
    # A node running behind /clock (its inputs queued, a bag played at 3x) keeps them all.
    run.clock(stamp(0) + 60 * 1_000_000_000)
    run.node.on_command(command(1))
    run.node.on_measured(measurement(2))
    assert run.stepped == [stamp(0), stamp(1), stamp(2)]
    assert run.node.gates[MEASURED].dropped == 1
    run.close()


def test_lockstep_checks_no_clock_before_the_first_clock_message(rclpy_context: Any) -> None:
    run = Captured(rclpy_context)  # /clock never set: the node's clock reads 0
    late = measurement(0)
    late.header.stamp.sec = 1_765_000_000  # a wall-clock stamp: nothing to compare with yet
    run.node.on_measured(late)
    assert run.stepped == [1_765_000_000 * 1_000_000_000]
    run.close()


def test_real_time_drops_stale_and_future_stamps(rclpy_context: Any) -> None:
    run = Captured(rclpy_context, use_sim_time=False, input_clock_tolerance_s=0.5)
    now = run.node.get_clock().now().nanoseconds
    stale = joint_state(now - 2_000_000_000, Q, V, TAU)
    future = joint_state(now + 2_000_000_000, Q, V, TAU)
    run.node.on_measured(stale)
    run.node.on_measured(future)
    assert dict(run.node.gates[MEASURED].rejected) == {"stale_or_future": 2}
    assert run.stepped == []
    fresh = joint_state(run.node.get_clock().now().nanoseconds, Q, V, TAU)
    run.node.on_measured(fresh)  # real time: paired at once (the sensor's torque)
    assert run.stepped == [stamp_ns(fresh.header.stamp)]
    assert run.node.dropped == {MEASURED: 2}
    run.close()


def test_the_first_drop_is_on_diagnostics_at_once_and_stays(rclpy_context: Any) -> None:
    run = Captured(rclpy_context)
    for k in range(3):
        run.step(k)
    before = len(run.diagnostics)
    run.clock(stamp(3))
    run.node.on_measured(bad_measurements()["nan"][1])
    assert len(run.diagnostics) == before + 1
    alone = run.diagnostics[-1]
    assert [s.name for s in alone.status] == [INPUT_STATUS]
    level, message, values = input_statuses([alone])[0]
    assert level == 1  # WARN
    assert message.startswith("dropped 1 bad message(s); last: /slave/measured_js: position")
    assert values["dropped_malformed"] == "1" and values["dropped"] == "1"
    # A second drop at the same level within a second adds no array of its own ...
    run.node.on_measured(bad_measurements()["nan"][1])
    assert len(run.diagnostics) == before + 1
    # ... and the arrays of the following steps carry the WARN with both counted.
    for k in range(3, 60):
        run.step(k)
    later = input_statuses(run.diagnostics[before + 1 :])
    assert later and all(level == 1 for level, _, _ in later)
    assert later[-1][2]["dropped"] == "2"
    run.close()


# --- whatever bad messages come in between, the observer computes the same -------------

CONTENT_DEFECTS = ("nan", "inf", "names", "short", "range")
STAMP_DEFECTS = ("duplicate", "older", "future")


def spoiled(msg: JointState, defect: str, channel: str, joint: int, last_ns: int | None) -> None:
    """Make msg bad in one way (a stamp defect needs `last_ns`, the last stamp accepted)."""
    values = list(getattr(msg, channel))
    if defect == "nan":
        values[joint] = math.nan
    elif defect == "inf":
        values[joint] = -math.inf
    elif defect == "names":
        msg.name = [n if i != joint else n.upper() for i, n in enumerate(msg.name)]
    elif defect == "short":
        values = values[:joint]
    elif defect == "range":
        values[joint] = 1e6
    elif defect == "duplicate" and last_ns is not None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(last_ns, 1_000_000_000)
    elif defect == "older" and last_ns is not None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(last_ns // 2, 1_000_000_000)
    else:  # "future", or a stamp defect before anything was accepted
        msg.header.stamp.sec += 10
    setattr(msg, channel, values)


@st.composite
def attacks(draw: st.DrawFn) -> list[tuple[int, str, str, str, int]]:
    """Bad messages to slip in: (before real message #i of the interleaving, topic,
    defect, channel, joint)."""
    n = draw(st.integers(1, 12))
    out = []
    for _ in range(n):
        topic = draw(st.sampled_from([MEASURED, COMMAND]))
        channels = ["position", "velocity", "effort"] if topic == MEASURED else ["effort"]
        out.append(
            (
                draw(st.integers(0, 2 * STEPS - 1)),
                topic,
                draw(st.sampled_from(CONTENT_DEFECTS + STAMP_DEFECTS)),
                draw(st.sampled_from(channels)),
                draw(st.integers(0, 3)),
            )
        )
    return out


@st.composite
def interleavings(draw: st.DrawFn) -> list[tuple[str, int]]:
    """The two streams in order each, merged in any order (a node receives them so)."""
    order = draw(st.permutations([MEASURED] * STEPS + [COMMAND] * STEPS))
    counters = {MEASURED: 0, COMMAND: 0}
    out = []
    for topic in order:
        out.append((topic, counters[topic]))
        counters[topic] += 1
    return out


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(order=interleavings(), bad=attacks())
def test_bad_messages_anywhere_change_nothing_but_the_input_status(
    rclpy_context: Any, reference: Captured, order: list[tuple[str, int]], bad: list[Any]
) -> None:
    run = Captured(rclpy_context)
    last: dict[str, int | None] = {MEASURED: None, COMMAND: None}
    for i, (topic, k) in enumerate(order):
        run.clock(stamp(k))
        make = measurement if topic == MEASURED else command
        callback = run.node.on_measured if topic == MEASURED else run.node.on_command
        for at, bad_topic, defect, channel, joint in bad:
            if at == i:
                # the stamp of the real message it precedes on its topic, then spoiled
                upcoming = [kk for tt, kk in order[i:] if tt == bad_topic]
                msg = (measurement if bad_topic == MEASURED else command)(
                    upcoming[0] if upcoming else STEPS
                )
                spoiled(msg, defect, channel, joint, last[bad_topic])
                target = run.node.on_measured if bad_topic == MEASURED else run.node.on_command
                target(msg)
        callback(make(k))
        last[topic] = stamp(k)
    sent = sum(1 for at, *_ in bad if at < len(order))
    assert sum(run.node.dropped.values()) == sent
    assert run.stepped == reference.stepped
    assert run.estimates == reference.estimates
    assert run.residuals == reference.residuals
    assert run.joint_arrays() == reference.joint_arrays()
    assert all(level == 1 for level, _, _ in input_statuses(run.diagnostics[-1:]))
    run.close()


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(order=interleavings())
def test_diagnostics_do_not_depend_on_the_order_the_streams_arrive_in(
    rclpy_context: Any, reference: Captured, order: list[tuple[str, int]]
) -> None:
    """A lagging node has the next measurement and command queued when it publishes a
    step: the input status counts what is stamped before the step, so a lock-step run's
    /diagnostics are the same on any machine (test_teleop_loop compares them)."""
    run = Captured(rclpy_context)
    for topic, k in order:
        run.clock(stamp(k))
        (run.node.on_measured if topic == MEASURED else run.node.on_command)(
            (measurement if topic == MEASURED else command)(k)
        )
    assert run.diagnostics == reference.diagnostics
    assert run.estimates == reference.estimates
    run.close()


# --- silence ----------------------------------------------------------------------------


def stale_arrays(run: Captured) -> list[DiagnosticArray]:
    return [a for a in run.diagnostics if any(s.level[0] == 3 for s in a.status)]


def test_lockstep_reports_stale_when_measurements_stop_before_the_run_ends(
    rclpy_context: Any,
) -> None:
    run = Captured(rclpy_context, duration_s=2.0, lockstep_stale_after_s=0.2)
    run.node.check_stale_lockstep()
    assert stale_arrays(run) == []  # nothing owed before the first measurement
    for k in range(5):
        run.step(k)
    run.node.check_stale_lockstep()
    assert stale_arrays(run) == []  # measurements are coming
    run.node.watch.last_data_steady_ns -= 300_000_000  # 0.3 s of wall time without one
    run.node.check_stale_lockstep()
    (array,) = stale_arrays(run)
    assert [s.name for s in array.status] == [
        *(f"diagnosis: {j}" for j in JOINT_NAMES),
        INPUT_STATUS,
    ]
    assert all(s.level[0] == 3 for s in array.status[:-1]) and array.status[-1].level[0] == 0
    assert "0.2 s of wall time" in array.status[0].message
    assert stamp_ns(array.header.stamp) == stamp(4)  # /clock stands at the last step
    run.node.check_stale_lockstep()
    assert len(stale_arrays(run)) == 1  # again only a second later
    run.node.watch.stale_sent_ns -= 1_000_000_000
    run.node.check_stale_lockstep()
    assert len(stale_arrays(run)) == 2
    run.close()


def test_lockstep_reports_no_stale_after_the_run_s_last_step(rclpy_context: Any) -> None:
    run = Captured(rclpy_context, duration_s=(stamp(3) / 1e9), lockstep_stale_after_s=0.2)
    for k in range(4):
        run.step(k)
    run.node.watch.last_data_steady_ns -= 10_000_000_000
    run.node.check_stale_lockstep()
    assert stale_arrays(run) == []
    run.close()


def test_real_time_reports_stale_on_the_node_s_clock(rclpy_context: Any) -> None:
    run = Captured(rclpy_context, use_sim_time=False, stale_after_s=0.5)
    run.node.check_stale()
    assert stale_arrays(run) == []
    run.node.watch.last_data_ns -= 600_000_000
    run.node.check_stale()
    (array,) = stale_arrays(run)
    assert array.status[0].message == "no measurement for 0.5 s"
    assert array.status[-1].name == INPUT_STATUS
    run.close()
