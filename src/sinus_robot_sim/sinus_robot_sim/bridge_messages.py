"""The messages the bridge publishes, built from what its core decided (no rclpy).

Each relayed JointState keeps the received message's header and joint names (and their
order); /fault/truth carries one status per joint and, with link faults, the link's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState

from sinus_common.conversions import diagnostic_status, time_msg
from sinus_common.joints import JOINT_NAMES
from sinus_robot_sim.faults import JointTruth
from sinus_robot_sim.link import LinkTruth

LINK_TRUTH_NAME = "fault truth: master link"
LINK_HARDWARE_ID = "master_link"
INPUT_STATUS_NAME = "bridge: input"


def truth_array(
    t_ns: int, truth: Sequence[JointTruth], link: LinkTruth | None = None
) -> DiagnosticArray:
    """The /fault/truth message: one status per joint, ERROR while a fault is active, and
    the master link's status when the scenario has link faults."""
    array = DiagnosticArray()
    array.header.stamp = time_msg(t_ns)
    for joint in truth:
        level = DiagnosticStatus.ERROR[0] if joint.faulty else DiagnosticStatus.OK[0]
        values: dict[str, object] = dict(joint.values())
        array.status.append(
            diagnostic_status(
                f"fault truth: {joint.joint}", joint.joint, level, joint.message, values
            )
        )
    if link is not None:
        level = DiagnosticStatus.ERROR[0] if link.faulty else DiagnosticStatus.OK[0]
        array.status.append(
            diagnostic_status(
                LINK_TRUTH_NAME, LINK_HARDWARE_ID, level, link.message, dict(link.values())
            )
        )
    return array


def input_status_array(
    t_ns: int, level: int, message: str, values: dict[str, object]
) -> DiagnosticArray:
    """The `bridge: input` status on /diagnostics, stamped t_ns."""
    array = DiagnosticArray()
    array.header.stamp = time_msg(t_ns)
    array.status.append(diagnostic_status(INPUT_STATUS_NAME, "bridge", level, message, values))
    return array


def _order(msg: JointState) -> list[int]:
    """Index into JOINT_NAMES of each of the message's joints (the gate checked them)."""
    return [JOINT_NAMES.index(n) for n in msg.name]


def _in_message_order(values: np.ndarray, order: list[int]) -> list[float]:
    return [float(values[i]) for i in order]


def with_effort(msg: JointState, effort: np.ndarray) -> JointState:
    """`msg` (header, names, position, velocity) with `effort` (JOINT_NAMES order)."""
    out = JointState(header=msg.header, name=list(msg.name))
    out.position = list(msg.position)
    out.velocity = list(msg.velocity)
    out.effort = _in_message_order(effort, _order(msg))
    return out


def with_readings(
    msg: JointState, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray
) -> JointState:
    """`msg` (header, names) with the three channels given in JOINT_NAMES order."""
    order = _order(msg)
    out = JointState(header=msg.header, name=list(msg.name))
    out.position = _in_message_order(position, order)
    out.velocity = _in_message_order(velocity, order)
    out.effort = _in_message_order(effort, order)
    return out


def restamped(tick: JointState, setpoint: JointState) -> JointState:
    """Lock-step: an older setpoint delivered at this tick, under the tick's header."""
    out = JointState(header=tick.header, name=list(setpoint.name))
    out.position = list(setpoint.position)
    out.velocity = list(setpoint.velocity)
    out.effort = list(setpoint.effort)
    return out


def empty_marker(tick: JointState) -> JointState:
    """Lock-step: nothing new delivered at this tick (joint names, no values)."""
    return JointState(header=tick.header, name=list(tick.name))
