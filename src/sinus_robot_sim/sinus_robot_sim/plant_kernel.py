"""The slave plant's period step, compiled: eq. 3 integrated as ``SlavePlant.step`` does.

``dynamics.SlavePlant.step`` checks its arguments and calls `plant_step`, which does the
whole period in compiled code: torque clipping (or the brake), every RK4 (or braked
semi-implicit Euler) substep and the joint stops after each. The numpy functions of
``dynamics`` (``_eq3_terms``, ``_force_coefficients``) stay the reference: the kernel
evaluates the same formulas in the same order on plain floats, so it differs from them
only where numpy's arithmetic does (the 4x4 solve, here Gaussian elimination without
pivoting, and numpy's matrix-vector products and tanh), by a few units in the last place;
``test/test_plant_kernel.py`` holds it to the numpy RK4.

A numpy step spends ~25 us of call overhead on each of its ~40 model evaluations a
period; compiled, the period costs ~12 us. The plant node and the batch engine both step
through here, so they stay bit-identical to each other.

The parameters travel as one float64 vector (`pack_plant`, built once per plant; the
``_P_*`` offsets name its entries). numba caches the compiled code on disk
(``NUMBA_CACHE_DIR``, set by ``env.sh`` to ``build/numba_cache``), so only the first
process after a change of this file pays the compilation (a few seconds).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar, cast

import numpy as np
import numpy.typing as npt
from numba import njit, types

if TYPE_CHECKING:
    from sinus_robot_sim.dynamics import PlantParams

FloatArray = npt.NDArray[np.float64]
_F = TypeVar("_F", bound=Callable[..., Any])
#: njit with the on-disk cache, typed for mypy (numba itself is untyped).
_compiled = cast(Callable[[_F], _F], njit(cache=True))

_IN = types.Array(types.float64, 1, "A", readonly=True)  # takes any float64 vector
_STATE = types.Array(types.float64, 1, "C")
#: plant_step's one signature: compiled (or loaded from the cache) at import, and any
#: float64 vector, read-only or strided, converts to it without a second compilation.
_PLANT_STEP = types.boolean(_IN, _STATE, _IN, _IN, types.float64, types.int64, types.boolean)
_MATRIX = types.Array(types.float64, 2, "C")
#: model_terms' one signature (compiled or loaded at import, as plant_step's).
_MODEL_TERMS = types.none(_IN, _IN, _IN, _MATRIX, _STATE, _STATE, _MATRIX)

#: Layout of the plant's state vector: q (4), qd (4), the applied motor torque (4).
STATE_SIZE = 12

# Offsets into the packed parameter vector (4x4 blocks row-major, 4-vectors in
# JOINT_NAMES order).
_P_CONSTANT_INERTIA = 0  # (4, 4) PlantParams.constant_inertia
_P_FORCE_TRANSMISSION = 16  # (4, 4) K^T, F_c = K^T diag(eta)
_P_EFFICIENCY = 32
_P_VISCOUS = 36
_P_COULOMB = 40
_P_COULOMB_SCALE = 44
_P_BRAKE_DAMPING = 48
_P_TORQUE_LIMIT = 52
_P_LOWER = 56
_P_UPPER = 60
_P_MODULE_MASS = 64
_P_GRIPPER_MASS = 65
_P_GRIPPER_ROD = 66  # m_g l_g^2 / 12, the gripper body as a slender rod
_P_MODULE_LENGTH = 67
_P_GRIPPER_LENGTH = 68
_P_GRAVITY = 69
_P_BENDING_STIFFNESS = 70
_P_GRIPPER_SPRING = 71
_P_CABLE_FRICTION = 72
PACKED_SIZE = 73

# As dynamics._SERIES_BELOW: below it the arc functions use their Taylor series.
_SERIES_BELOW = 0.05


def pack_plant(p: PlantParams) -> FloatArray:
    """The parameters `plant_step` reads, as one read-only float64 vector (PACKED_SIZE,).

    Derived values are computed as ``dynamics`` computes them, so both see the same bits.
    """
    packed = np.empty(PACKED_SIZE)
    packed[_P_CONSTANT_INERTIA : _P_CONSTANT_INERTIA + 16] = p.constant_inertia.ravel()
    packed[_P_FORCE_TRANSMISSION : _P_FORCE_TRANSMISSION + 16] = p.transmission.T.ravel()
    for offset, vector in (
        (_P_EFFICIENCY, p.efficiency),
        (_P_VISCOUS, p.viscous_friction),
        (_P_COULOMB, p.coulomb_friction),
        (_P_COULOMB_SCALE, p.coulomb_velocity_scale),
        (_P_BRAKE_DAMPING, p.brake_damping),
        (_P_TORQUE_LIMIT, p.torque_limit),
        (_P_LOWER, p.limits.lower),
        (_P_UPPER, p.limits.upper),
    ):
        packed[offset : offset + 4] = vector
    packed[_P_MODULE_MASS] = p.module_mass
    packed[_P_GRIPPER_MASS] = p.gripper_mass
    packed[_P_GRIPPER_ROD] = p.gripper_mass * p.gripper_length**2 / 12.0
    packed[_P_MODULE_LENGTH] = p.module_length
    packed[_P_GRIPPER_LENGTH] = p.gripper_length
    packed[_P_GRAVITY] = p.gravity
    packed[_P_BENDING_STIFFNESS] = p.backbone_bending_stiffness
    packed[_P_GRIPPER_SPRING] = p.gripper_spring_stiffness
    packed[_P_CABLE_FRICTION] = p.cable_friction_coefficient
    packed.flags.writeable = False
    return packed


@_compiled
def _arc_functions(u: float) -> tuple[float, float, float, float, float]:
    # dynamics._arc_functions without B(u) itself (unused by the model): A, A', A'', B', B''.
    if abs(u) < _SERIES_BELOW:
        u2 = u * u
        a = u * (0.5 - u2 * (1.0 / 24.0 - u2 / 720.0))
        da = 0.5 - u2 * (0.125 - u2 / 144.0)
        dda = u * (-0.25 + u2 * (1.0 / 36.0 - u2 / 960.0))
        db = u * (-1.0 / 3.0 + u2 * (1.0 / 30.0 - u2 / 840.0))
        ddb = -1.0 / 3.0 + u2 * (0.1 - u2 / 168.0)
        return a, da, dda, db, ddb
    s, c = math.sin(u), math.cos(u)
    inv = 1.0 / u
    a = (1.0 - c) * inv
    da = (s - a) * inv
    dda = (c - 2.0 * da) * inv
    b = s * inv
    db = (c - b) * inv
    ddb = (-s - 2.0 * db) * inv
    return a, da, dda, db, ddb


@_compiled
def _eq3_terms(
    prm: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    inertia: FloatArray,
    velocity: FloatArray,
    gravity: FloatArray,
) -> None:
    """I (4, 4), N (4,) and G (4,) of eq. 3 into the given arrays (dynamics._eq3_terms)."""
    phi, theta = q[1], q[2]
    # The lumped masses' in-plane coordinates (dynamics._lumped_geometry).
    length = prm[_P_MODULE_LENGTH]
    a, da, dda, db, ddb = _arc_functions(0.5 * theta)
    half = 0.5 * length
    y_m = half * a
    dx_m, dy_m = 0.5 * half * db, 0.5 * half * da
    ddx_m, ddy_m = 0.25 * half * ddb, 0.25 * half * dda
    a, da, dda, db, ddb = _arc_functions(theta)
    h = 0.5 * prm[_P_GRIPPER_LENGTH]
    st, ct = math.sin(theta), math.cos(theta)
    y_g = length * a + h * st
    dx_g, dy_g = length * db - h * st, length * da + h * ct
    ddx_g, ddy_g = length * ddb - h * ct, length * dda - h * st
    # I(theta) and the non-zero entries of dI/dtheta (dynamics._inertia_terms).
    mm, mg, rod = prm[_P_MODULE_MASS], prm[_P_GRIPPER_MASS], prm[_P_GRIPPER_ROD]
    for i in range(4):
        for j in range(4):
            inertia[i, j] = prm[_P_CONSTANT_INERTIA + 4 * i + j]
    inertia[0, 0] += mm + mg
    coupling = mm * dx_m + mg * dx_g
    inertia[0, 2] += coupling
    inertia[2, 0] += coupling
    inertia[1, 1] += mm * y_m * y_m + mg * y_g * y_g + rod * st * st
    inertia[2, 2] += mm * (dx_m * dx_m + dy_m * dy_m) + mg * (dx_g * dx_g + dy_g * dy_g) + rod
    d02 = mm * ddx_m + mg * ddx_g
    d11 = 2.0 * (mm * y_m * dy_m + mg * y_g * dy_g) + rod * math.sin(2.0 * theta)
    d22 = 2.0 * (mm * (dx_m * ddx_m + dy_m * ddy_m) + mg * (dx_g * ddx_g + dy_g * ddy_g))
    # Lagrange's equations for I = I(theta), then viscous and smoothed Coulomb friction.
    v0, v1, v2 = qd[0], qd[1], qd[2]
    c0, c1, c2 = d02 * v2, d11 * v1, d02 * v0 + d22 * v2
    velocity[0] = c0 * v2
    velocity[1] = c1 * v2
    velocity[2] = c2 * v2 - 0.5 * (v0 * c0 + v1 * c1 + v2 * c2)
    velocity[3] = 0.0
    for i in range(4):
        velocity[i] += prm[_P_VISCOUS + i] * qd[i]
    for i in range(4):
        velocity[i] += prm[_P_COULOMB + i] * math.tanh(qd[i] / prm[_P_COULOMB_SCALE + i])
    weight = prm[_P_GRAVITY]
    gravity[0] = 0.0  # the insertion axis is horizontal
    gravity[1] = weight * math.cos(phi) * (mm * y_m + mg * y_g)
    gravity[2] = (
        weight * math.sin(phi) * (mm * dy_m + mg * dy_g) + prm[_P_BENDING_STIFFNESS] * theta
    )
    gravity[3] = prm[_P_GRIPPER_SPRING] * q[3]


@_compiled
def _solve_in_place(a: FloatArray, b: FloatArray) -> None:
    """b <- a^-1 b for a (4, 4) symmetric positive definite ``a`` (overwritten).

    Gaussian elimination without pivoting, stable for a positive definite matrix.
    """
    for k in range(4):
        pivot = a[k, k]
        for i in range(k + 1, 4):
            factor = a[i, k] / pivot
            for j in range(k + 1, 4):
                a[i, j] -= factor * a[k, j]
            b[i] -= factor * b[k]
    for i in range(3, -1, -1):
        total = b[i]
        for j in range(i + 1, 4):
            total -= a[i, j] * b[j]
        b[i] = total / a[i, i]


@_compiled
def _acceleration(
    prm: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    tau: FloatArray,
    delta: FloatArray,
    qdd: FloatArray,
    inertia: FloatArray,
    velocity: FloatArray,
    gravity: FloatArray,
) -> None:
    """qdd <- I^-1 (F_c tau - delta - N - G), as SlavePlant's numpy step computed it."""
    _eq3_terms(prm, q, qd, inertia, velocity, gravity)
    capstan = math.exp(-prm[_P_CABLE_FRICTION] * abs(q[2]))
    for i in range(4):
        force = 0.0
        for j in range(4):
            eta = prm[_P_EFFICIENCY + j] * (1.0 if j < 2 else capstan)
            force += prm[_P_FORCE_TRANSMISSION + 4 * i + j] * eta * tau[j]
        qdd[i] = force - delta[i] - velocity[i] - gravity[i]
    _solve_in_place(inertia, qdd)


@cast(Callable[[_F], _F], njit(_MODEL_TERMS, cache=True))
def model_terms(
    prm: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    inertia: FloatArray,
    velocity: FloatArray,
    gravity: FloatArray,
    coefficients: FloatArray,
) -> None:
    """``(I, N, G, F_c)`` of eq. 3 at (q, qd) into the given arrays ((4, 4), (4,), (4,),
    (4, 4), C-contiguous): ``dynamics.dynamics_terms`` compiled, for the parameters packed
    by `pack_plant`. The same formulas as the plant's own step, which evaluates them in
    every RK4 stage; q and qd are not checked here (``dynamics.ModelTerms`` does)."""
    _eq3_terms(prm, q, qd, inertia, velocity, gravity)
    # F_c = K^T diag(eta), eta = efficiency * (1, 1, capstan, capstan) (dynamics)
    capstan = math.exp(-prm[_P_CABLE_FRICTION] * abs(q[2]))
    for i in range(4):
        for j in range(4):
            eta = prm[_P_EFFICIENCY + j] * (1.0 if j < 2 else capstan)
            coefficients[i, j] = prm[_P_FORCE_TRANSMISSION + 4 * i + j] * eta


@cast(Callable[[_F], _F], njit(_PLANT_STEP, cache=True))
def plant_step(
    prm: FloatArray,
    state: FloatArray,
    tau: FloatArray,
    delta: FloatArray,
    dt: float,
    substeps: int,
    brake: bool,
) -> bool:
    """One plant period of ``dt`` [s]: ``state`` = (q, qd, applied torque) updated in place.

    ``prm`` from `pack_plant`; ``state`` (STATE_SIZE,); ``tau`` (4,) motor torques [N*m],
    clipped to the torque limit (ignored with ``brake``); ``delta`` (4,) generalized
    forces, zeros for none (as x - 0.0 is x, a zero delta is no delta, bit for bit).
    ``substeps`` RK4 substeps, or with ``brake`` semi-implicit Euler substeps with the
    brake damping implicit; after each, the inelastic joint stops. False, and ``state``
    untouched, if ``tau`` or ``delta`` holds a NaN or an infinity; shapes, ``dt`` and
    ``substeps`` are not checked here (SlavePlant does).
    """
    for i in range(4):
        if not (math.isfinite(tau[i]) and math.isfinite(delta[i])):
            return False
    q, qd, applied = state[0:4], state[4:8], state[8:12]
    for i in range(4):
        limit = prm[_P_TORQUE_LIMIT + i]
        applied[i] = 0.0 if brake else min(max(tau[i], -limit), limit)
    h = dt / substeps
    half, sixth = 0.5 * h, h / 6.0
    inertia = np.empty((4, 4))
    work = np.empty((10, 4))
    velocity, gravity, stage_q = work[0], work[1], work[2]
    v2, v3, v4 = work[3], work[4], work[5]
    a1, a2, a3, a4 = work[6], work[7], work[8], work[9]
    for _ in range(substeps):
        if brake:
            # The brake's damping B is far stiffer than RK4 could take at this substep, so
            # a braked substep is semi-implicit Euler with B implicit:
            # (I + h B) qd+ = I qd - h (N + G + delta), then q+ = q + h qd+. The braked
            # module then creeps at (N + G) / B, as a real damped drive does, whatever B.
            _eq3_terms(prm, q, qd, inertia, velocity, gravity)
            for i in range(4):
                momentum = 0.0
                for j in range(4):
                    momentum += inertia[i, j] * qd[j]
                a1[i] = momentum - h * (velocity[i] + gravity[i] + delta[i])
            for i in range(4):
                inertia[i, i] += h * prm[_P_BRAKE_DAMPING + i]
            _solve_in_place(inertia, a1)
            for i in range(4):
                q[i] += h * a1[i]
                qd[i] = a1[i]
        else:
            _acceleration(prm, q, qd, applied, delta, a1, inertia, velocity, gravity)
            for i in range(4):
                stage_q[i] = q[i] + half * qd[i]
                v2[i] = qd[i] + half * a1[i]
            _acceleration(prm, stage_q, v2, applied, delta, a2, inertia, velocity, gravity)
            for i in range(4):
                stage_q[i] = q[i] + half * v2[i]
                v3[i] = qd[i] + half * a2[i]
            _acceleration(prm, stage_q, v3, applied, delta, a3, inertia, velocity, gravity)
            for i in range(4):
                stage_q[i] = q[i] + h * v3[i]
                v4[i] = qd[i] + h * a3[i]
            _acceleration(prm, stage_q, v4, applied, delta, a4, inertia, velocity, gravity)
            for i in range(4):
                q[i] += sixth * (qd[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i])
                qd[i] += sixth * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
        # Inelastic stops: back onto the limit, no velocity into it.
        for i in range(4):
            if q[i] < prm[_P_LOWER + i]:
                q[i] = prm[_P_LOWER + i]
                qd[i] = max(qd[i], 0.0)
            elif q[i] > prm[_P_UPPER + i]:
                q[i] = prm[_P_UPPER + i]
                qd[i] = min(qd[i], 0.0)
    return True
