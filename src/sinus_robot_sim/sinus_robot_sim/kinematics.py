"""Forward kinematics of the 17-joint continuum module (paper Table 1, Table 2, eqs. 1-2).

Frames (REP 103, metres, radians)
---------------------------------
Frame 0 is the base frame at the insertion port: x forward along the insertion axis, y
left, z up (gravity along -z). With ``d = 0`` the front of the translation carriage, where
the continuum module starts, sits at the origin of frame 0.

Frames 1..17 sit on the 17 joints of the module. Their x axis points along the backbone
link that leaves the joint (distal direction), their z axis is the bending axis, normal to
the bending plane. The module bends in the x-y plane of the carriage frame, which is the
base frame rotated by the rotation joint ``phi`` about the insertion axis: with ``phi = 0``
a positive bending turns the tip toward +y (left, in the horizontal plane).

D-H chain (modified D-H, eq. 1, product eq. 2)
----------------------------------------------
Each link transform is eq. 1 as printed, ``RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i)
TransZ(d_i)``. Table 2 is loose (its stage II rows fix the link angles at +-90 deg, which
would not bend a single-cable module), so its structure is kept and its values adapted:

* link 1 carries the slave's translation and rotation, as Table 2's first two rows do:
  ``alpha_0 = phi`` (rotation about the insertion axis), ``a_0 = d + l`` (the carriage
  translation plus the first link pitch ``l``), ``theta_1`` = bending of joint 1, ``d_1 = 0``.
  With ``theta = 0`` in eq. 1, ``RotX(alpha) TransX(a)`` is exactly a cylindrical joint
  on the insertion axis, so no extra frame is needed.
* links 2..17: ``alpha = 0``, ``a = l``, ``theta_i`` = bending of joint i, ``d = 0`` (a
  planar chain; the module has one deflection cable and so one bending plane).

``l = 30 mm / 17``: the 17 links of equal pitch span the 30 mm straight module (Table 1)
from the carriage front to the distal joint 17. The gripper (Table 1: 10 mm long) extends
along the x axis of frame 17; its jaw opening does not move the tip point.

Distribution of the bending over the 17 joints (Table 2's two stages)
--------------------------------------------------------------------
The deflection joint is the total bending angle ``theta``, clamped to [0, 270 deg] (Table 1
maximum; a request beyond is clamped, not rejected, so that setpoints and measurements
slightly outside the range still give a pose). Joint i takes ``beta_i``, with
``sum(beta_i) = theta``:

* stage I, ``theta <= 90 deg``: constant curvature, ``beta_i = theta / 17``.
* stage II, ``theta > 90 deg``: the distal segment (joints 8..17, areas I and IV of
  Fig. 4) takes more than its share and the proximal segment (joints 1..7, areas II and
  III) less: ``beta_i = theta / 17 * (1 + c_i * s)``, with ``s = ((theta - 90 deg) /
  180 deg)^2`` (0 at the stage boundary, with zero slope, so the shape is C1 in theta),
  ``c_i = +c_distal`` on joints 8..17 and ``-c_proximal`` on joints 1..7, and
  ``10 * c_distal = 7 * c_proximal`` so the total stays ``theta``. ``c_distal`` is chosen
  so that at 270 deg the distal joints reach a local radius of curvature of 5.85 mm, just
  above Table 1's 5.8 mm minimum.

This gives a radius of curvature of 9.4 mm at 180 deg (Table 1: 10 mm) and a minimum of
5.85 mm at 270 deg (Table 1: 5.8 mm); a pure constant-curvature module would give 9.55 mm
and 6.37 mm.

Radius of curvature
-------------------
``backbone_radius_of_curvature`` is computed from the frames: the circumradius of every
three consecutive joint positions (carriage front, joint 1, ..., joint 17), whose smallest
value is returned. For equal links of pitch ``l`` turning by ``beta`` at the middle joint
this is ``l / (2 sin(beta / 2))``, the radius of the circle through the joints.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS, checked_joint_vector

FloatArray = npt.NDArray[np.float64]

N_MODULE_JOINTS = 17
MODULE_LENGTH = 0.030  # m, Table 1: length of the continuum module (straight)
LINK_PITCH = MODULE_LENGTH / N_MODULE_JOINTS  # m, equal pitch of the 17 links
GRIPPER_LENGTH = 0.010  # m, Table 1: gripper length past the distal joint
MAX_BENDING = 1.5 * math.pi  # rad, Table 1: maximum bending angle 270 deg
STAGE_BOUNDARY = 0.5 * math.pi  # rad, Table 2: stage I theta <= 90 deg, stage II above
N_PROXIMAL = 7  # joints 1..7, proximal segment (areas II, III of Fig. 4)
N_DISTAL = N_MODULE_JOINTS - N_PROXIMAL  # joints 8..17, distal segment (areas I, IV)
DESIGN_MIN_RADIUS = 5.85e-3  # m, local radius of the distal joints at 270 deg (>= 5.8 mm)

# Share factors of stage II, from the design radius at full bending:
# beta_distal(270 deg) = 2 asin(l / (2 R_min)) = MAX_BENDING / 17 * (1 + c_distal).
_BETA_DISTAL_MAX = 2.0 * math.asin(LINK_PITCH / (2.0 * DESIGN_MIN_RADIUS))
C_DISTAL = _BETA_DISTAL_MAX * N_MODULE_JOINTS / MAX_BENDING - 1.0
C_PROXIMAL = C_DISTAL * N_DISTAL / N_PROXIMAL
_SHARE = np.concatenate([np.full(N_PROXIMAL, -C_PROXIMAL), np.full(N_DISTAL, C_DISTAL)])


def clamp_bending(theta: float) -> float:
    """The total bending angle clamped to the module's range [0, 270 deg] (Table 1)."""
    if not math.isfinite(theta):
        raise ValueError(f"bending angle must be finite, got {theta}")
    return min(max(theta, 0.0), MAX_BENDING)


def link_bending_angles(theta: float) -> FloatArray:
    """Bending angle of each of the 17 joints, shape (17,), summing to the clamped ``theta``.

    Stage I (theta <= 90 deg) is constant curvature; stage II shifts bending to the distal
    segment (module docstring).
    """
    theta = clamp_bending(float(theta))
    beta = np.full(N_MODULE_JOINTS, theta / N_MODULE_JOINTS)
    if theta > STAGE_BOUNDARY:
        s = ((theta - STAGE_BOUNDARY) / (MAX_BENDING - STAGE_BOUNDARY)) ** 2
        beta *= 1.0 + _SHARE * s
    return beta


def dh_transform(alpha_prev: float, a_prev: float, theta: float, d: float) -> FloatArray:
    """Link transform of eq. 1 (modified D-H): ``RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i)
    TransZ(d_i)``, shape (4, 4)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha_prev), math.sin(alpha_prev)
    return np.array(
        [
            [ct, -st, 0.0, a_prev],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_table(q: npt.ArrayLike) -> FloatArray:
    """The 17 rows ``(alpha_{i-1}, a_{i-1}, theta_i, d_i)`` of the chain for joint vector q.

    Shape (17, 4). Row 1 carries the rotation (alpha_0 = phi) and translation
    (a_0 = d + l) of the slave, as Table 2's first rows do (module docstring).
    """
    qv = checked_joint_vector(q, "joint vector q")
    table = np.zeros((N_MODULE_JOINTS, 4))
    table[:, 1] = LINK_PITCH
    table[:, 2] = link_bending_angles(float(qv[2]))
    table[0, 0] = qv[1]
    table[0, 1] = qv[0] + LINK_PITCH
    return table


def joint_frames(q: npt.ArrayLike) -> FloatArray:
    """Base frame then the frames of the 17 joints in the base frame, shape (18, 4, 4), metres.

    Index 0 is the base frame at the insertion port (identity); index i is ``0T_i``, the
    eq. 2 product of the eq. 1 link transforms up to link i.
    """
    table = dh_table(q)
    frames = np.empty((N_MODULE_JOINTS + 1, 4, 4))
    frames[0] = np.eye(4)
    for i, (alpha_prev, a_prev, theta, d) in enumerate(table, start=1):
        frames[i] = frames[i - 1] @ dh_transform(alpha_prev, a_prev, theta, d)
    return frames


def tip_pose(q: npt.ArrayLike) -> FloatArray:
    """Pose of the gripper tip in the base frame, shape (4, 4), metres.

    The tip lies GRIPPER_LENGTH (Table 1: 10 mm) past joint 17 along its x axis; its
    orientation is that of frame 17 (x along the gripper).
    """
    pose: FloatArray = joint_frames(q)[-1].copy()
    pose[:3, 3] += GRIPPER_LENGTH * pose[:3, 0]
    return pose


def tip_poses(q: npt.ArrayLike) -> FloatArray:
    """`tip_pose` of every row of ``q`` (T, 4), shape (T, 4, 4): the same numbers.

    For a whole run at once (the batch engine): each row's link transforms are eq. 1 from
    its own D-H table, the distinct ones computed once (the 16 planar links share one or,
    in stage II, two bending angles), and the eq. 2 product runs link by link over all
    rows in one stacked matrix product, which multiplies each row's 4x4 matrices as the
    single-row product does.
    """
    rows = np.asarray(q, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != N_JOINTS:
        raise ValueError(f"q must have shape (T, {N_JOINTS}), got {rows.shape}")
    if not np.all(np.isfinite(rows)):
        raise ValueError("joint vectors q must be finite")
    links = np.empty((rows.shape[0], N_MODULE_JOINTS, 4, 4))
    for k, row in enumerate(rows):
        # dh_table's rows: link 1 (alpha_0 = phi, a_0 = d + l), then planar links.
        beta = link_bending_angles(float(row[2]))
        links[k, 0] = dh_transform(row[1], row[0] + LINK_PITCH, beta[0], 0.0)
        angles = beta.tolist()
        start = 1
        while start < N_MODULE_JOINTS:  # a run of equal angles: one transform
            end = start + 1
            while end < N_MODULE_JOINTS and angles[end] == angles[start]:
                end += 1
            links[k, start:end] = dh_transform(0.0, LINK_PITCH, beta[start], 0.0)
            start = end
    frames = np.broadcast_to(np.eye(4), (rows.shape[0], 4, 4))
    for i in range(N_MODULE_JOINTS):
        frames = frames @ links[:, i]
    poses: FloatArray = frames.copy()
    poses[:, :3, 3] += GRIPPER_LENGTH * poses[:, :3, 0]
    return poses


def tip_position(q: npt.ArrayLike) -> FloatArray:
    """Position of the gripper tip in the base frame, shape (3,), metres."""
    return tip_pose(q)[:3, 3].copy()


def _circumradius(p0: FloatArray, p1: FloatArray, p2: FloatArray) -> FloatArray:
    """Circumradius of each triangle (p0[k], p1[k], p2[k]); inf for collinear points."""
    a = np.linalg.norm(p1 - p0, axis=1)
    b = np.linalg.norm(p2 - p1, axis=1)
    c = np.linalg.norm(p2 - p0, axis=1)
    twice_area = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    with np.errstate(divide="ignore"):
        radius: FloatArray = np.where(
            twice_area > 1e-15 * a * b, a * b * c / (2.0 * np.maximum(twice_area, 1e-300)), np.inf
        )
    return radius


def backbone_radii_of_curvature(theta: float) -> FloatArray:
    """Local radius of curvature at joints 1..16, shape (16,), metres (inf where straight).

    The circumradius of the joint positions (carriage front, joint i-1, joint i, joint
    i+1) around joint i, computed from the frames of ``joint_frames``.
    """
    points = joint_frames(np.array([0.0, 0.0, float(theta), 0.0]))[:, :3, 3]
    return _circumradius(points[:-2], points[1:-1], points[2:])


def backbone_radius_of_curvature(theta: float) -> float:
    """Smallest local radius of curvature of the backbone at bending ``theta``, metres.

    ``inf`` for the straight module. Bending beyond 270 deg is clamped (Table 1).
    """
    return float(np.min(backbone_radii_of_curvature(theta)))
