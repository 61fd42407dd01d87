"""Conversions between the cores' numpy arrays and the graph's standard messages.

The one place where messages are built (reading them is `sinus_common.reading`, which
needs no message package), so every node speaks the same units and
joint order (SI, REP 103; JOINT_NAMES order).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import NS_PER_S


def time_msg(t_ns: int) -> Time:
    """A builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def joint_state(
    t_ns: int,
    position: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    effort: np.ndarray | None = None,
    *,
    names: Sequence[str] = JOINT_NAMES,
) -> JointState:
    """A JointState with the joint names and the given channels (empty when None)."""
    msg = JointState()
    msg.header.stamp = time_msg(t_ns)
    msg.name = list(names)
    if position is not None:
        msg.position = [float(v) for v in position]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if effort is not None:
        msg.effort = [float(v) for v in effort]
    return msg


def pose_stamped(t_ns: int, pose: np.ndarray, frame_id: str) -> PoseStamped:
    """A PoseStamped from a 4x4 homogeneous transform in metres."""
    msg = PoseStamped()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = frame_id
    p = msg.pose.position
    p.x, p.y, p.z = (float(v) for v in pose[:3, 3])
    qx, qy, qz, qw = rotation_to_quaternion(pose[:3, :3])
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return msg


def rotation_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    trace = float(r[0, 0] + r[1, 1] + r[2, 2])
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        w = 0.25 * s
        x = (r[2, 1] - r[1, 2]) / s
        y = (r[0, 2] - r[2, 0]) / s
        z = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w = (r[2, 1] - r[1, 2]) / s
        x = 0.25 * s
        y = (r[0, 1] + r[1, 0]) / s
        z = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w = (r[0, 2] - r[2, 0]) / s
        x = (r[0, 1] + r[1, 0]) / s
        y = 0.25 * s
        z = (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w = (r[1, 0] - r[0, 1]) / s
        x = (r[0, 2] + r[2, 0]) / s
        y = (r[1, 2] + r[2, 1]) / s
        z = 0.25 * s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    return float(x), float(y), float(z), float(w)


def backbone_markers(t_ns: int, frames: np.ndarray, frame_id: str) -> MarkerArray:
    """The module's joint frames as a LINE_STRIP of the backbone and a SPHERE_LIST of joints."""
    points = frames[:, :3, 3]
    strip = Marker()
    strip.header.stamp = time_msg(t_ns)
    strip.header.frame_id = frame_id
    strip.ns = "backbone"
    strip.id = 0
    strip.type = Marker.LINE_STRIP
    strip.action = Marker.ADD
    strip.pose.orientation.w = 1.0
    strip.scale.x = 0.004  # Table 1: 4 mm module diameter
    strip.color.r, strip.color.g, strip.color.b, strip.color.a = 0.75, 0.75, 0.8, 1.0
    joints = Marker()
    joints.header = strip.header
    joints.ns = "joints"
    joints.id = 1
    joints.type = Marker.SPHERE_LIST
    joints.action = Marker.ADD
    joints.pose.orientation.w = 1.0
    joints.scale.x = joints.scale.y = joints.scale.z = 0.0045
    joints.color.r, joints.color.g, joints.color.b, joints.color.a = 0.2, 0.5, 0.9, 1.0
    for x, y, z in points:
        strip.points.append(_point(x, y, z))
        joints.points.append(_point(x, y, z))
    return MarkerArray(markers=[strip, joints])


def _point(x: float, y: float, z: float) -> Point:
    return Point(x=float(x), y=float(y), z=float(z))


LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def diagnostic_status(
    name: str, hardware_id: str, level: int, message: str, values: dict[str, object]
) -> DiagnosticStatus:
    """A diagnostic_updater-style status: level OK/WARN/ERROR/STALE, words, key/values."""
    status = DiagnosticStatus()
    status.level = bytes([level])
    status.name = name
    status.hardware_id = hardware_id
    status.message = message
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return status
