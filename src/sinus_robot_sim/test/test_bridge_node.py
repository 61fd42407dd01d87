"""The fault-injecting bridge node: relaying, injection, /fault/truth, start-up errors.

Most tests call the node's callbacks directly with its publishers replaced by lists (no
DDS traffic, exact); one spins the node with rclpy in-process over a domain of its own,
and one starts the installed executable to check a bad scenario file's exit.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from ament_index_python.packages import get_package_prefix
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from numpy.testing import assert_allclose, assert_array_equal
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.domains import ros_environment
from sinus_common.joints import JOINT_NAMES
from sinus_common.params import fields
from sinus_common.reading import stamp_ns
from sinus_common.testing import build_node
from sinus_robot_sim.bridge_node import BridgeNode
from sinus_robot_sim.params import BridgeConfig

CATALOGUE = Path(__file__).resolve().parents[1] / "config" / "scenarios"
DT_NS = 2_000_000  # 500 Hz lock-step stamps

U = np.array([0.001, -0.0005, 0.0002, 0.0001])
Q = np.array([0.010, 0.3, 1.2, 0.5])
V = np.array([0.004, -0.1, 0.2, 0.05])
TAU = np.array([0.0011, -0.0004, 0.0003, 0.00005])


@pytest.fixture
def bridge_of(captured_bridge: Callable[..., Any]) -> Callable[..., Any]:
    """conftest's captured bridge, its input gates blind to the node's clock: hand-made
    stamps, far from it, are not what these tests are about."""

    def build(**params: Any) -> Any:
        params.setdefault("input_clock_tolerance_s", 1e9)
        return captured_bridge(**params)

    return build


def scenario(tmp_path: Path, body: str) -> str:
    path = tmp_path / "scenario.yaml"
    path.write_text(f"trajectory: sinus_access\nduration_s: 3.0\nfaults:\n{body}")
    return str(path)


def truth_table(array: DiagnosticArray) -> dict[str, tuple[int, str, dict[str, str]]]:
    return {
        s.hardware_id: (s.level[0], s.message, {kv.key: kv.value for kv in s.values})
        for s in array.status
    }


def test_every_bridge_config_field_is_a_parameter_with_its_default(rclpy_context: Any) -> None:
    bridge = build_node(BridgeNode, rclpy_context)
    for name, default, info in fields(BridgeConfig):
        assert bridge.get_parameter(name).value == default, name
        descriptor = bridge.describe_parameter(name)
        assert descriptor.description == info.description and descriptor.read_only, name
    bridge.destroy_node()


def test_without_a_scenario_everything_passes_unchanged(bridge_of: Callable[..., Any]) -> None:
    bridge = bridge_of()
    measured, command = bridge.step(0)
    assert list(measured.name) == list(JOINT_NAMES)
    assert_array_equal(measured.position, Q)
    assert_array_equal(measured.velocity, V)
    assert_array_equal(measured.effort, TAU)
    assert_array_equal(command.effort, U)
    assert len(bridge.truth) == 1  # published on the first message, all OK
    table = truth_table(bridge.truth[0])
    assert list(table) == list(JOINT_NAMES)
    assert all(
        row == (0, "no fault", {"active": "", "classes": "", "ids": ""}) for row in table.values()
    )
    assert [s.name for s in bridge.truth[0].status] == [f"fault truth: {j}" for j in JOINT_NAMES]
    bridge.node.destroy_node()


def test_actuator_sensor_scenario_is_injected_from_its_onset(bridge_of: Callable[..., Any]) -> None:
    bridge = bridge_of(scenario_file=str(CATALOGUE / "actuator_sensor.yaml"), seed=0)
    measured, command = bridge.step(499)  # 0.998 s
    assert_array_equal(command.effort, U)
    assert_array_equal(measured.position, Q)
    measured, command = bridge.step(500)  # 1.000 s: onset
    assert_allclose(command.effort, U + np.array([0, 0, 0.0012, 0]))
    assert_allclose(measured.position, Q + np.array([0, 0, 0.04, 0]))
    assert_array_equal(measured.velocity, V)
    assert_array_equal(measured.effort, TAU)
    assert stamp_ns(command.header.stamp) == 500 * DT_NS
    assert stamp_ns(measured.header.stamp) == 500 * DT_NS
    bridge.node.destroy_node()


def test_real_time_counts_scenario_time_from_the_first_message(
    bridge_of: Callable[..., Any], tmp_path: Path
) -> None:
    path = scenario(
        tmp_path, "  - {kind: actuator_bias, joint: translation, onset_s: 1, magnitude: 0.01}\n"
    )
    bridge = bridge_of(scenario_file=path, use_sim_time=False)
    wall0 = 1_765_000_000 * 10**9  # a wall-clock stamp
    for dt_s, expected in [(0.0, 0.0), (0.998, 0.0), (1.0, 0.01), (2.5, 0.01)]:
        bridge.node.on_command(joint_state(wall0 + round(dt_s * 1e9), effort=U))
        assert bridge.commands[-1].effort[0] - U[0] == pytest.approx(expected), dt_s
    # /fault/truth carries the messages' own stamps (first, period, change, period).
    offsets = [stamp_ns(a.header.stamp) - wall0 for a in bridge.truth]
    assert offsets == [0, 998_000_000, 1_000_000_000, 2_500_000_000]
    assert [truth_table(a)["translation"][0] for a in bridge.truth] == [0, 0, 2, 2]
    bridge.node.destroy_node()


def test_joint_order_of_the_message_is_kept(bridge_of: Callable[..., Any], tmp_path: Path) -> None:
    path = scenario(
        tmp_path, "  - {kind: actuator_bias, joint: rotation, onset_s: 0, magnitude: 1}\n"
    )
    bridge = bridge_of(scenario_file=path)
    msg = joint_state(0, effort=U[::-1], names=list(JOINT_NAMES)[::-1])
    bridge.node.on_command(msg)
    out = bridge.commands[-1]
    assert list(out.name) == list(JOINT_NAMES)[::-1]
    assert_allclose(out.effort, U[::-1] + np.array([0, 0, 1, 0]))
    bridge.node.destroy_node()


def test_truth_is_published_on_changes_and_at_its_period(
    bridge_of: Callable[..., Any], tmp_path: Path
) -> None:
    path = scenario(
        tmp_path,
        "  - {kind: encoder_bias, joint: translation, onset_s: 0.05, magnitude: 0.001,"
        " duration_s: 0.1}\n"
        "  - {kind: actuator_loss, joint: translation, onset_s: 0.1, magnitude: 0.5}\n",
    )
    bridge = bridge_of(scenario_file=path, truth_period_s=0.1)
    for k in range(0, 151):  # 0 .. 0.3 s
        bridge.step(k)
    stamps = [stamp_ns(a.header.stamp) / 1e9 for a in bridge.truth]
    # first message, encoder on (0.05), loss on (0.1), encoder off (0.15), then the period.
    assert stamps == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.25])
    rows = [truth_table(a)["translation"] for a in bridge.truth]
    assert [r[0] for r in rows] == [0, 2, 2, 2, 2]
    assert [r[2]["active"] for r in rows] == [
        "",
        "encoder_bias",
        "encoder_bias,actuator_loss",
        "actuator_loss",
        "actuator_loss",
    ]
    assert rows[2][2]["classes"] == "actuator,sensor"
    assert rows[2][2]["ids"] == "0,1"
    assert rows[3][2] == {"active": "actuator_loss", "classes": "actuator", "ids": "1"}
    assert all(truth_table(a)["rotation"][0] == 0 for a in bridge.truth)
    bridge.node.destroy_node()


def test_truth_never_goes_back_in_time(bridge_of: Callable[..., Any], tmp_path: Path) -> None:
    path = scenario(
        tmp_path, "  - {kind: torque_bias, joint: gripper, onset_s: 0.01, magnitude: 1}\n"
    )
    bridge = bridge_of(scenario_file=path)
    bridge.node.on_measured(joint_state(20_000_000, Q, V, TAU))
    bridge.node.on_command(joint_state(0, effort=U))  # late command from before the onset
    stamps = [stamp_ns(a.header.stamp) for a in bridge.truth]
    assert stamps == [20_000_000]
    assert bridge.measured[-1].effort[3] == pytest.approx(TAU[3] + 1)
    bridge.node.destroy_node()


def test_noise_is_the_same_for_the_same_seed(bridge_of: Callable[..., Any], tmp_path: Path) -> None:
    path = scenario(
        tmp_path, "  - {kind: encoder_noise, joint: deflection, onset_s: 0, magnitude: 0.01}\n"
    )

    def positions(seed: int) -> list[float]:
        bridge = bridge_of(scenario_file=path, seed=seed)
        out = [bridge.step(k)[0].position[2] for k in range(20)]
        bridge.node.destroy_node()
        return out

    assert positions(7) == positions(7)
    assert positions(7) != positions(8)


def test_malformed_messages_are_dropped_and_counted(bridge_of: Callable[..., Any]) -> None:
    bridge = bridge_of()
    short = joint_state(0, effort=U[:3], names=JOINT_NAMES[:3])
    bridge.node.on_command(short)
    no_velocity = joint_state(0, Q, None, TAU)
    bridge.node.on_measured(no_velocity)
    nan = joint_state(0, Q, V, TAU * np.nan)
    bridge.node.on_measured(nan)
    assert bridge.commands == [] and bridge.measured == [] and bridge.truth == []
    assert bridge.node.dropped[contract.SERVO_JF.name] == 1
    assert bridge.node.dropped[contract.PLANT_MEASURED_JS.name] == 2
    bridge.node.destroy_node()


def test_a_bad_scenario_file_stops_the_node_with_one_line(ros_domain: int, tmp_path: Path) -> None:
    path = scenario(
        tmp_path,
        "  - {kind: encoder_bias, joint: rotation, onset_s: 1, magnitude: 0.1}\n"
        "  - {kind: encoder_bias, joint: rotation, onset_s: -1, magnitude: 0.1}\n",
    )
    exe = Path(get_package_prefix("sinus_robot_sim")) / "lib" / "sinus_robot_sim" / "bridge_node"
    env = ros_environment(ros_domain)
    result = subprocess.run(
        [str(exe), "--ros-args", "-p", f"scenario_file:={path}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert result.returncode == 2
    output = result.stdout + result.stderr
    assert f"error: {path}: faults[1].onset_s: must be >= 0" in result.stdout
    assert "Traceback" not in output


def test_spun_bridge_relays_over_dds_with_faults_and_truth(
    rclpy_context: Any, tmp_path: Path
) -> None:
    path = scenario(
        tmp_path, "  - {kind: actuator_stuck, joint: gripper, onset_s: 0.002, magnitude: 0.003}\n"
    )
    bridge = build_node(BridgeNode, rclpy_context, scenario_file=path, use_sim_time=True)
    peer = rclpy.create_node("bridge_test_peer", context=rclpy_context)
    got: dict[str, list[Any]] = {"cmd": [], "js": [], "truth": []}
    peer.create_subscription(
        JointState, contract.PLANT_SERVO_JF.name, got["cmd"].append, contract.PLANT_SERVO_JF.qos
    )
    peer.create_subscription(
        JointState, contract.MEASURED_JS.name, got["js"].append, contract.MEASURED_JS.qos
    )
    peer.create_subscription(
        DiagnosticArray, contract.FAULT_TRUTH.name, got["truth"].append, contract.FAULT_TRUTH.qos
    )
    pub_cmd = peer.create_publisher(JointState, contract.SERVO_JF.name, contract.SERVO_JF.qos)
    pub_js = peer.create_publisher(
        JointState, contract.PLANT_MEASURED_JS.name, contract.PLANT_MEASURED_JS.qos
    )
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(bridge)
    executor.add_node(peer)
    for k in range(3):
        pub_js.publish(joint_state(k * DT_NS, Q, V, TAU))
        pub_cmd.publish(joint_state(k * DT_NS, effort=U))
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and (
        len(got["cmd"]) < 3 or len(got["js"]) < 3 or len(got["truth"]) < 2
    ):
        executor.spin_once(timeout_sec=0.05)
    assert [stamp_ns(m.header.stamp) for m in got["cmd"]] == [0, DT_NS, 2 * DT_NS]
    assert [m.effort[3] for m in got["cmd"]] == pytest.approx([U[3], 0.003, 0.003])
    assert_array_equal(got["js"][-1].position, Q)
    levels = [truth_table(a)["gripper"][0] for a in got["truth"]]
    assert levels == [DiagnosticStatus.OK[0], DiagnosticStatus.ERROR[0]]
    assert bridge.published[contract.FAULT_TRUTH.name] == 2
    assert bridge.published[contract.PLANT_SERVO_JF.name] == 3
    executor.shutdown()
    peer.destroy_node()
    bridge.destroy_node()
