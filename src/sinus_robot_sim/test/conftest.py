"""What the bridge node tests share: a bridge whose publishers append to lists."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from sinus_common.conversions import joint_state
from sinus_common.reading import stamp_ns
from sinus_common.testing import build_node, capture
from sinus_robot_sim.bridge_node import BridgeNode

DT_NS = 2_000_000  # 500 Hz lock-step stamps
Q = np.array([0.010, 0.3, 1.2, 0.5])
V = np.array([0.004, -0.1, 0.2, 0.05])
TAU = np.array([0.0011, -0.0004, 0.0003, 0.00005])
U = np.array([0.001, -0.0005, 0.0002, 0.0001])
#: The bridge's publish functions, in the order of CapturedBridge's lists.
PUBLISHERS = ("pub_setpoint", "pub_command", "pub_measured", "pub_truth", "pub_diagnostics")


class CapturedBridge:
    """A bridge (lock-step unless use_sim_time is given) whose publishers append to
    lists instead of sending; its callbacks are called by hand."""

    def __init__(self, context: Any, **params: Any) -> None:
        params.setdefault("use_sim_time", True)
        self.node: BridgeNode = build_node(BridgeNode, context, **params)
        self.setpoints: list[JointState] = []
        self.commands: list[JointState] = []
        self.measured: list[JointState] = []
        self.truth: list[DiagnosticArray] = []
        self.diagnostics: list[DiagnosticArray] = []
        sinks = (self.setpoints, self.commands, self.measured, self.truth, self.diagnostics)
        capture(self.node, **dict(zip(PUBLISHERS, sinks, strict=True)))

    def setpoint(self, t_ns: int, q: np.ndarray = Q) -> JointState:
        msg = joint_state(t_ns, q, V)
        msg.header.frame_id = "master_frame"
        return msg

    def step(self, k: int, q: np.ndarray = Q, u: np.ndarray = U) -> tuple[JointState, JointState]:
        """One lock-step cycle at stamp k*dt: the measurement, then the command."""
        t = k * DT_NS
        self.node.on_measured(joint_state(t, q, V, TAU))
        self.node.on_command(joint_state(t, effort=u))
        return self.measured[-1], self.commands[-1]

    def cycle(self, k: int) -> None:
        """One lock-step cycle at stamp k*dt: state, setpoint, then the command."""
        t = k * DT_NS
        self.node.on_measured(joint_state(t, Q, V, TAU))
        self.node.on_setpoint(self.setpoint(t, Q + k * 1e-6))
        self.node.on_command(joint_state(t, effort=U))

    def input_statuses(self) -> list[tuple[int, int, dict[str, str]]]:
        """(stamp, level, values) of every `bridge: input` status published."""
        out = []
        for array in self.diagnostics:
            for s in array.status:
                assert s.name == "bridge: input" and s.hardware_id == "bridge"
                values = {kv.key: kv.value for kv in s.values}
                out.append((stamp_ns(array.header.stamp), s.level[0], values))
        return out


@pytest.fixture
def captured_bridge(rclpy_context: Any) -> Callable[..., CapturedBridge]:
    """Build a CapturedBridge on the test's private context, with parameter overrides."""

    def build(**params: Any) -> CapturedBridge:
        return CapturedBridge(rclpy_context, **params)

    return build
