"""Unit tests of the continuum kinematics (paper Table 1, Table 2, eqs. 1-2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from sinus_robot_sim import kinematics as kin

L = 0.030  # Table 1: module length
PITCH = L / 17
GRIPPER = 0.010  # Table 1: gripper length


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def test_eq1_is_modified_dh_product() -> None:
    alpha, a, theta, d = 0.4, 0.002, -0.7, 0.003
    expected = rot_x(alpha) @ trans(a, 0, 0) @ rot_z(theta) @ trans(0, 0, d)
    assert_allclose(kin.dh_transform(alpha, a, theta, d), expected, atol=1e-15)


def test_straight_module_is_30_mm_with_10_mm_gripper() -> None:
    d, phi = 0.012, 0.9
    frames = kin.joint_frames([d, phi, 0.0, 0.3])
    assert frames.shape == (18, 4, 4)
    assert_allclose(frames[0], np.eye(4))
    expected_x = d + PITCH * np.arange(18)
    expected_x[0] = 0.0  # base frame at the port, joint i at d + i * l
    assert_allclose(frames[:, 0, 3], expected_x, atol=1e-15)
    assert_allclose(frames[:, 1:3, 3], 0.0, atol=1e-15)
    assert_allclose(frames[17, 0, 3] - d, L, rtol=1e-12)  # carriage front to distal joint
    pose = kin.tip_pose([d, phi, 0.0, 0.3])
    assert_allclose(pose[:3, 3], [d + L + GRIPPER, 0.0, 0.0], atol=1e-15)
    assert_allclose(pose[:3, :3], rot_x(phi)[:3, :3], atol=1e-15)


@pytest.mark.parametrize("theta_deg", [30.0, 60.0, 90.0])
def test_stage_one_is_a_regular_polygon(theta_deg: float) -> None:
    # Constant curvature: joint k turns by beta = theta / 17, so (in the bending plane)
    # p_17 = l * sum_{k=0}^{16} (cos k beta, sin k beta)
    #      = l sin(17 beta / 2) / sin(beta / 2) (cos 8 beta, sin 8 beta).
    theta = math.radians(theta_deg)
    d, phi = 0.005, -0.6
    beta = theta / 17
    chord = PITCH * math.sin(17 * beta / 2) / math.sin(beta / 2)
    in_plane = np.array([chord * math.cos(8 * beta), chord * math.sin(8 * beta)])
    in_plane += GRIPPER * np.array([math.cos(theta), math.sin(theta)])
    expected = [d + in_plane[0], in_plane[1] * math.cos(phi), in_plane[1] * math.sin(phi)]
    assert_allclose(kin.tip_position([d, phi, theta, 0.0]), expected, atol=1e-14)
    assert_allclose(kin.link_bending_angles(theta), np.full(17, beta), rtol=1e-14)


@pytest.mark.parametrize("theta_deg", [10.0, 90.0, 135.0, 180.0, 225.0, 270.0])
def test_tip_direction_turns_by_the_total_bending(theta_deg: float) -> None:
    theta, phi = math.radians(theta_deg), 0.4
    x_axis = kin.tip_pose([0.0, phi, theta, 0.0])[:3, 0]
    expected = [math.cos(theta), math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi)]
    assert_allclose(x_axis, expected, atol=1e-14)
    assert_allclose(kin.link_bending_angles(theta).sum(), theta, rtol=1e-14)


def test_frames_are_rigid_and_links_keep_the_pitch() -> None:
    frames = kin.joint_frames([0.02, 1.1, 4.0, 0.1])
    rotations = frames[:, :3, :3]
    assert_allclose(
        rotations @ rotations.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (18, 3, 3)), atol=1e-13
    )
    assert_allclose(np.linalg.det(rotations), 1.0, rtol=1e-13)
    points = np.vstack([[0.02, 0.0, 0.0], frames[1:, :3, 3]])  # carriage front, joints 1..17
    assert_allclose(np.linalg.norm(np.diff(points, axis=0), axis=1), PITCH, rtol=1e-12)


def test_stage_two_moves_bending_to_the_distal_segment() -> None:
    beta = kin.link_bending_angles(math.radians(240.0))
    assert np.all(beta[7:] > beta[:7].max())  # joints 8..17 (distal) take more
    assert_allclose(beta[:7], beta[0])
    assert_allclose(beta[7:], beta[7])
    # continuous and smooth at the stage boundary
    eps = 1e-7
    below = kin.link_bending_angles(math.pi / 2 - eps)
    above = kin.link_bending_angles(math.pi / 2 + eps)
    assert_allclose(above - below, np.full(17, 2 * eps / 17), atol=1e-12)


def test_radius_of_curvature_holds_table_1() -> None:
    assert kin.backbone_radius_of_curvature(0.0) == math.inf
    # uniform stage I: circle through the joints of radius l / (2 sin(beta / 2))
    theta = math.radians(60.0)
    assert_allclose(
        kin.backbone_radius_of_curvature(theta), PITCH / (2 * math.sin(theta / 34)), rtol=1e-9
    )
    # Table 1: 10 mm at 180 deg (within 10 %), minimum 5.8 mm
    assert_allclose(kin.backbone_radius_of_curvature(math.pi), 10e-3, rtol=0.10)
    grid = np.linspace(0.01, 1.5 * math.pi, 400)
    radii = np.array([kin.backbone_radius_of_curvature(t) for t in grid])
    assert radii.min() >= 5.8e-3
    assert np.all(np.diff(radii) < 0.0)  # tighter as it bends
    assert_allclose(radii[-1], kin.DESIGN_MIN_RADIUS, rtol=1e-9)


def test_bending_beyond_270_deg_is_clamped() -> None:
    at_max = kin.tip_pose([0.01, 0.2, 1.5 * math.pi, 0.0])
    assert_allclose(kin.tip_pose([0.01, 0.2, math.radians(300.0), 0.0]), at_max, atol=1e-15)
    assert_allclose(kin.tip_pose([0.01, 0.2, -0.5, 0.0]), kin.tip_pose([0.01, 0.2, 0.0, 0.0]))
    assert kin.link_bending_angles(10.0).sum() == pytest.approx(1.5 * math.pi)


def test_gripper_opening_does_not_move_the_tip() -> None:
    assert_allclose(kin.tip_pose([0.01, 0.2, 2.0, 0.0]), kin.tip_pose([0.01, 0.2, 2.0, 1.0]))


def test_bad_joint_vectors_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"q must have shape \(4,\)"):
        kin.joint_frames([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="q must be finite"):
        kin.tip_pose([0.0, math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="bending angle must be finite"):
        kin.link_bending_angles(math.inf)


def test_tip_poses_of_a_run_are_tip_pose_row_by_row_to_the_bit() -> None:
    rng = np.random.default_rng(3)
    q = np.column_stack(
        [
            rng.uniform(0.0, 0.04, 300),
            rng.uniform(-math.pi, math.pi, 300),
            rng.uniform(-0.1, 5.0, 300),  # both stages, and clamped beyond the range
            rng.uniform(0.0, 1.0, 300),
        ]
    )
    q[:20, 2] = 0.0
    q[20:40, 2] = kin.STAGE_BOUNDARY
    poses = kin.tip_poses(q)
    assert poses.shape == (300, 4, 4)
    for row, pose in zip(q, poses, strict=True):
        np.testing.assert_array_equal(pose, kin.tip_pose(row))
    with pytest.raises(ValueError, match="shape"):
        kin.tip_poses(np.zeros(4))
