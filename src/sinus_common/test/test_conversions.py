from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from sinus_common.conversions import joint_state, pose_stamped, rotation_to_quaternion, time_msg
from sinus_common.reading import MessageError, joint_vector, stamp_ns


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_time_round_trip() -> None:
    t = 12 * 1_000_000_000 + 345
    msg = time_msg(t)
    assert (msg.sec, msg.nanosec) == (12, 345)
    assert stamp_ns(msg) == t


@pytest.mark.parametrize(
    ("rotation", "expected"),
    [
        (np.eye(3), (0.0, 0.0, 0.0, 1.0)),
        (rot_z(np.pi / 2), (0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5))),
        (rot_x(np.pi), (1.0, 0.0, 0.0, 0.0)),
        (rot_z(np.pi), (0.0, 0.0, 1.0, 0.0)),
        (rot_x(-np.pi / 3), (-0.5, 0.0, 0.0, np.cos(np.pi / 6))),
    ],
)
def test_quaternion_of_known_rotations(rotation: np.ndarray, expected: tuple[float, ...]) -> None:
    assert_allclose(rotation_to_quaternion(rotation), expected, atol=1e-12)


def test_pose_stamped_carries_position_and_frame() -> None:
    pose = np.eye(4)
    pose[:3, 3] = [0.01, -0.02, 0.03]
    msg = pose_stamped(5, pose, "slave_base")
    assert msg.header.frame_id == "slave_base"
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (0.01, -0.02, 0.03)
    assert msg.pose.orientation.w == 1.0


def test_joint_vector_reorders_by_name() -> None:
    msg = joint_state(0, np.array([1.0, 2.0, 3.0, 4.0]))
    msg.name = ["gripper", "deflection", "rotation", "translation"]
    assert_allclose(joint_vector(msg, "position", "/t"), [4.0, 3.0, 2.0, 1.0])


def test_joint_vector_rejects_wrong_length() -> None:
    msg = joint_state(0, np.array([1.0, 2.0, 3.0]))
    with pytest.raises(MessageError, match=r"/t: position has 3 values, expected 4"):
        joint_vector(msg, "position", "/t")


def test_joint_vector_rejects_unknown_names() -> None:
    msg = joint_state(0, np.zeros(4), names=["a", "b", "c", "d"])
    with pytest.raises(MessageError, match=r"/t: joint names \['a', 'b', 'c', 'd'\]"):
        joint_vector(msg, "position", "/t")


def test_joint_vector_rejects_nan() -> None:
    msg = joint_state(0, effort=np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(MessageError, match=r"/t: effort holds a non-finite value"):
        joint_vector(msg, "effort", "/t")
