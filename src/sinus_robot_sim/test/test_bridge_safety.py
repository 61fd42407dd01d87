"""The bridge's master link relay and input gates, driven with hand-made messages.

The node is built in-process with its publishers replaced by lists (exact, no DDS); the
last test spins it over a domain of its own to check the new topics end to end.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from numpy.testing import assert_array_equal
from rclpy.executors import SingleThreadedExecutor
from rclpy.time import Time
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import stamp_ns
from sinus_common.testing import build_node
from sinus_robot_sim.bridge_node import BridgeNode

DT = 2_000_000  # 500 Hz lock-step stamps [ns]
S = 1_000_000_000
Q = np.array([0.010, 0.3, 1.2, 0.5])
V = np.array([0.004, -0.1, 0.2, 0.05])
TAU = np.array([0.0011, -0.0004, 0.0003, 0.00005])
U = np.array([0.001, -0.0005, 0.0002, 0.0001])
TORQUE_LIMIT = np.array([0.02, 0.01, 0.005, 0.005])  # config/plant.yaml
OK, WARN, ERROR = 0, 1, 2


class FakeClock:
    """Stands in for the node's clock (real-time tests set the time by hand)."""

    def __init__(self, ns: int) -> None:
        self.ns = ns

    def now(self) -> Time:
        return Time(nanoseconds=self.ns)


def scenario(tmp_path: Path, link: str, faults: str = "[]") -> str:
    path = tmp_path / "scenario.yaml"
    path.write_text(f"trajectory: sinus_access\nduration_s: 3.0\nfaults: {faults}\nlink:\n{link}")
    return str(path)


# --- the relay -----------------------------------------------------------------------------


def test_without_link_faults_the_setpoint_passes_bit_identical(
    captured_bridge: Callable[..., Any],
) -> None:
    bridge = captured_bridge()
    sent = []
    for k in range(5):
        msg = bridge.setpoint(k * DT, Q + k * 1e-3)
        msg.effort = [0.5, 0.25, 0.125, 0.0625]  # whatever the master sends goes through
        sent.append(msg)
        bridge.node.on_setpoint(msg)
    assert bridge.setpoints == sent  # header (stamp, frame_id), names, all channels
    assert [s.position for s in bridge.setpoints] == [m.position for m in sent]
    bridge.node.destroy_node()


def test_lockstep_gives_an_empty_marker_on_a_dropped_tick(
    captured_bridge: Callable[..., Any], tmp_path: Path
) -> None:
    path = scenario(tmp_path, "  - {kind: burst, onset_s: 0.004, end_s: 0.008}\n")
    bridge = captured_bridge(scenario_file=path)
    for k in range(6):
        bridge.cycle(k)
    out = bridge.setpoints
    assert [stamp_ns(m.header.stamp) for m in out] == [k * DT for k in range(6)]  # one a tick
    assert [len(m.position) for m in out] == [4, 4, 0, 0, 4, 4]
    assert [len(m.velocity) for m in out] == [4, 4, 0, 0, 4, 4]
    for m in out[2:4]:
        assert list(m.name) == list(JOINT_NAMES) and list(m.effort) == []
    assert out[4].position[0] == pytest.approx(Q[0] + 4e-6)  # the tick's own setpoint again
    # The robot's streams are untouched by a link fault.
    assert len(bridge.measured) == len(bridge.commands) == 6
    bridge.node.destroy_node()


def test_lockstep_delay_relays_the_older_setpoint_under_the_tick_stamp(
    captured_bridge: Callable[..., Any], tmp_path: Path
) -> None:
    path = scenario(tmp_path, "  - {kind: delay, onset_s: 0.002, end_s: 0.020, delay_s: 0.004}\n")
    bridge = captured_bridge(scenario_file=path)
    for k in range(8):
        bridge.cycle(k)
    out = bridge.setpoints
    assert [stamp_ns(m.header.stamp) for m in out] == [k * DT for k in range(8)]
    assert all(m.header.frame_id == "master_frame" for m in out)
    # Ticks 1, 2 get nothing new; from tick 3 on the setpoint sent two ticks earlier.
    assert [len(m.position) for m in out] == [4, 0, 0, 4, 4, 4, 4, 4]
    for k in range(3, 8):
        assert out[k].position[0] == pytest.approx(Q[0] + (k - 2) * 1e-6)
        assert list(out[k].velocity) == list(V)
    bridge.node.destroy_node()


def test_link_truth_is_an_extra_status_the_scoring_ignores(
    captured_bridge: Callable[..., Any], tmp_path: Path
) -> None:
    path = scenario(
        tmp_path,
        "  - {kind: drop, onset_s: 0.01, end_s: 0.02, probability: 0.5}\n",
        faults="[{kind: actuator_bias, joint: rotation, onset_s: 0.014, magnitude: 0.001}]",
    )
    bridge = captured_bridge(scenario_file=path)
    for k in range(15):
        bridge.cycle(k)
    rows = [
        {s.hardware_id: (s.level[0], {kv.key: kv.value for kv in s.values}) for s in a.status}
        for a in bridge.truth
    ]
    assert [stamp_ns(a.header.stamp) for a in bridge.truth] == [0, 5 * DT, 7 * DT, 10 * DT]
    assert all(list(r) == [*JOINT_NAMES, "master_link"] for r in rows)
    assert [r["master_link"][0] for r in rows] == [OK, ERROR, ERROR, OK]
    assert rows[1]["master_link"][1] == {
        "kind": "drop",
        "parameters": "probability=0.5",
        "ids": "0",
    }
    assert [s.name for s in bridge.truth[1].status][-1] == "fault truth: master link"
    # The joints' statuses carry the joint fault alone; the link's is named after no
    # joint, so the scoring passes it over (sinus_bringup's test_fdi_score_truth).
    stamps = [stamp_ns(a.header.stamp) for a in bridge.truth]
    rotation = [(t, r["rotation"]) for t, r in zip(stamps, rows, strict=True)]
    assert [(t, level, v["active"], v["ids"]) for t, (level, v) in rotation] == [
        (0, OK, "", ""),
        (5 * DT, OK, "", ""),
        (7 * DT, ERROR, "actuator_bias", "0"),
        (10 * DT, ERROR, "actuator_bias", "0"),
    ]
    assert all(r[j][0] == OK for r in rows for j in ("translation", "deflection", "gripper"))
    bridge.node.destroy_node()


def test_real_time_delays_each_setpoint_until_its_stamp_plus_transit(
    captured_bridge: Callable[..., Any], tmp_path: Path
) -> None:
    path = scenario(tmp_path, "  - {kind: delay, onset_s: 1.0, end_s: 2.0, delay_s: 0.05}\n")
    bridge = captured_bridge(scenario_file=path, use_sim_time=False)
    t0 = 1_765_000_000 * S
    clock = FakeClock(t0)
    bridge.node.node_clock_ns = lambda: clock.ns  # type: ignore[method-assign]
    timer = bridge.node.link_timer
    assert timer is not None and timer.is_canceled()
    first = bridge.setpoint(t0)  # scenario time 0 (real time counts from the first message)
    bridge.node.on_setpoint(first)
    assert bridge.setpoints == [first]
    late = [bridge.setpoint(t0 + S + k * DT) for k in range(3)]
    clock.ns = t0 + S
    for msg in late:
        bridge.node.on_setpoint(msg)
    assert bridge.setpoints == [first]  # in flight
    assert not timer.is_canceled()
    clock.ns = t0 + S + 50_000_000 + DT  # the first two are due
    bridge.node.on_link_timer()
    assert bridge.setpoints == [first, *late[:2]]  # with their own headers
    clock.ns += DT
    bridge.node.on_link_timer()
    assert bridge.setpoints == [first, *late]
    assert timer.is_canceled()  # nothing left in flight
    after = bridge.setpoint(t0 + 2 * S)
    clock.ns = after.header.stamp.sec * S + after.header.stamp.nanosec
    bridge.node.on_setpoint(after)
    assert bridge.setpoints[-1] is after  # the link is healthy again: at once
    bridge.node.destroy_node()


# --- the input gates -------------------------------------------------------------------------


def test_a_nan_command_is_dropped_counted_and_the_good_one_still_passes(
    captured_bridge: Callable[..., Any],
) -> None:
    bridge = captured_bridge()
    bridge.cycle(0)
    t = DT
    bridge.node.on_measured(joint_state(t, Q, V, TAU))
    bridge.node.on_setpoint(bridge.setpoint(t))
    bad = joint_state(t, effort=np.array([np.nan, 0.0, 0.0, 0.0]))
    bridge.node.on_command(bad)
    assert len(bridge.commands) == 1  # not relayed
    assert bridge.node.dropped[contract.SERVO_JF.name] == 1
    # The good command of the same stamp is not out of order: lock-step goes on.
    bridge.node.on_command(joint_state(t, effort=U))
    assert len(bridge.commands) == 2
    assert stamp_ns(bridge.commands[-1].header.stamp) == t
    statuses = bridge.input_statuses()
    assert [level for _, level, _ in statuses] == [OK, WARN]
    assert statuses[0][2]["accepted"] == "3"  # state, setpoint, command of stamp 0
    assert statuses[1][2]["dropped_malformed"] == "1"
    assert "non-finite" in statuses[1][2]["last_error"]
    bridge.node.destroy_node()


def test_a_second_publishers_commands_and_setpoints_are_not_relayed(
    captured_bridge: Callable[..., Any],
) -> None:
    """Told apart by publication sequence numbers: a second controller's or master's
    messages never reach the plant or the controller, and while one publishes the
    expected node's are held back too; they are not bad input either."""
    bridge = captured_bridge()
    wall = [10**12]
    bridge.node.steady_ns = lambda: wall[0]
    bridge.node.publisher_query = lambda topic: []
    bridge.node.on_measured(joint_state(0, Q, V, TAU))
    bridge.node.on_setpoint(bridge.setpoint(0), 7000)
    bridge.node.on_command(joint_state(0, effort=U), 6000)
    bridge.node.on_setpoint(bridge.setpoint(DT, Q + 0.5), 1)  # a second master
    bridge.node.on_command(joint_state(DT, effort=-U), 1)  # a second controller
    assert len(bridge.setpoints) == 1 and len(bridge.commands) == 1
    assert not any(bridge.node.dropped.values())
    bridge.node.on_measured(joint_state(DT, Q, V, TAU))
    bridge.node.on_setpoint(bridge.setpoint(DT), 7001)  # held back: an intruder is on
    bridge.node.on_command(joint_state(DT, effort=U), 6001)
    assert len(bridge.setpoints) == 1 and len(bridge.commands) == 1
    assert bridge.node.withheld == {contract.SERVO_JF.name: 1, contract.MASTER_SETPOINT_JS.name: 1}
    wall[0] += 600_000_000  # the intruders fell silent 0.6 s ago
    bridge.node.on_setpoint(bridge.setpoint(2 * DT), 7002)
    bridge.node.on_command(joint_state(2 * DT, effort=U), 6002)
    assert len(bridge.setpoints) == 2 and len(bridge.commands) == 2
    assert_array_equal(bridge.commands[-1].effort, U)
    bridge.node.destroy_node()


@pytest.mark.parametrize(
    ("topic", "make", "reason"),
    [
        (
            contract.SERVO_JF.name,
            lambda t: joint_state(t, effort=3.0 * TORQUE_LIMIT),
            "out_of_range",
        ),
        (
            contract.PLANT_MEASURED_JS.name,
            lambda t: joint_state(t, Q, V, TAU, names=[*JOINT_NAMES[:3], "wrist"]),
            "malformed",
        ),
        (
            contract.PLANT_MEASURED_JS.name,
            lambda t: joint_state(t, Q, V * 1e5, TAU),  # beyond what the drives can reach
            "out_of_range",
        ),
        (
            contract.MASTER_SETPOINT_JS.name,
            lambda t: joint_state(t, Q + np.array([0.0, 0.0, 20.0, 0.0]), V),
            "out_of_range",
        ),
        (contract.MASTER_SETPOINT_JS.name, lambda t: joint_state(t, Q, None), "malformed"),
        (
            contract.MASTER_SETPOINT_JS.name,
            lambda t: joint_state(t + 5 * S, Q, V),
            "stale_or_future",
        ),
    ],
)
def test_bad_inputs_are_dropped_by_reason_and_not_relayed(
    captured_bridge: Callable[..., Any], topic: str, make: Any, reason: str
) -> None:
    bridge = captured_bridge()
    bridge.cycle(0)
    before = (len(bridge.setpoints), len(bridge.commands), len(bridge.measured))
    callback = {
        contract.SERVO_JF.name: bridge.node.on_command,
        contract.PLANT_MEASURED_JS.name: bridge.node.on_measured,
        contract.MASTER_SETPOINT_JS.name: bridge.node.on_setpoint,
    }[topic]
    callback(make(DT))
    assert (len(bridge.setpoints), len(bridge.commands), len(bridge.measured)) == before
    assert dict(bridge.node.dropped) == {topic: 1}
    level, values = bridge.input_statuses()[-1][1:]
    assert level == WARN and values[f"dropped_{reason}"] == "1" and values["dropped"] == "1"
    bridge.node.destroy_node()


def test_a_bad_setpoint_does_not_stall_the_lockstep_relay(
    captured_bridge: Callable[..., Any],
) -> None:
    bridge = captured_bridge()
    bridge.cycle(0)
    bridge.node.on_setpoint(joint_state(DT, Q * np.inf, V))
    assert len(bridge.setpoints) == 1
    good = bridge.setpoint(DT)
    bridge.node.on_setpoint(good)
    assert bridge.setpoints[-1] is good
    assert bridge.node.dropped[contract.MASTER_SETPOINT_JS.name] == 1
    bridge.node.destroy_node()


def test_input_status_repeats_every_second_of_message_time_from_the_command(
    captured_bridge: Callable[..., Any],
) -> None:
    bridge = captured_bridge(diagnostics_period_s=0.01)
    for k in range(12):
        bridge.cycle(k)
    statuses = bridge.input_statuses()
    assert [t for t, _, _ in statuses] == [0, 5 * DT, 10 * DT]
    # Counted when everything of the stamp was seen: the same numbers run after run.
    assert [v["accepted"] for _, _, v in statuses] == ["3", "18", "33"]
    assert all(level == OK for _, level, _ in statuses)
    bridge.node.destroy_node()


def test_a_bad_plant_file_stops_the_bridge(rclpy_context: Any, tmp_path: Path) -> None:
    from sinus_common.node import StartupError

    bad = tmp_path / "plant.yaml"
    bad.write_text("masses: [1, 2\n")
    with pytest.raises(StartupError, match=str(bad)):
        build_node(BridgeNode, rclpy_context, params_file=str(bad))


def test_spun_bridge_relays_the_master_link_over_dds(rclpy_context: Any) -> None:
    bridge = build_node(BridgeNode, rclpy_context, use_sim_time=True)
    peer = rclpy.create_node("bridge_safety_peer", context=rclpy_context)
    got: dict[str, list[Any]] = {"sp": [], "diag": []}
    peer.create_subscription(
        JointState,
        contract.SLAVE_SETPOINT_JS.name,
        got["sp"].append,
        contract.SLAVE_SETPOINT_JS.qos,
    )
    peer.create_subscription(
        DiagnosticArray, contract.DIAGNOSTICS.name, got["diag"].append, contract.DIAGNOSTICS.qos
    )
    pub_sp = peer.create_publisher(
        JointState, contract.MASTER_SETPOINT_JS.name, contract.MASTER_SETPOINT_JS.qos
    )
    pub_cmd = peer.create_publisher(JointState, contract.SERVO_JF.name, contract.SERVO_JF.qos)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(bridge)
    executor.add_node(peer)
    for k in range(3):
        pub_sp.publish(joint_state(k * DT, Q, V))
    pub_cmd.publish(joint_state(2 * DT, effort=U * np.nan))
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and (len(got["sp"]) < 3 or not got["diag"]):
        executor.spin_once(timeout_sec=0.05)
    assert [stamp_ns(m.header.stamp) for m in got["sp"]] == [0, DT, 2 * DT]
    assert list(got["sp"][-1].position) == list(Q)
    assert got["diag"][0].status[0].name == "bridge: input"
    assert got["diag"][0].status[0].level[0] == WARN
    assert bridge.published[contract.SLAVE_SETPOINT_JS.name] == 3
    assert bridge.dropped[contract.SERVO_JF.name] == 1
    executor.shutdown()
    peer.destroy_node()
    bridge.destroy_node()
