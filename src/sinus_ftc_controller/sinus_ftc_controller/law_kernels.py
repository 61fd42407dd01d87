"""Compiled per-step kernels of the control laws (numba, pure core).

* `flc_law`: eq. 33's PID, computed torque on the nominal model's terms, saturation and
  conditional-integration anti-windup, and eq. 34's compensation of an actuator-fault
  estimate (zero for the FLC itself: the same kernel, so the OFLC with zero estimates
  is the FLC bit for bit);
* `adaptive_inputs`, `adaptive_filter`: eqs. 35-36's gain factor before and after
  Table 4 (`fuzzy.MamdaniSystem`'s compiled evaluation, called between them): the
  normalised error and its rate; the first-order filter, the clip to Table 4's output
  universe and the gain scale alpha / reference.

Kernels call kernels of their own module only: numba's cache is checked against each
function's own source file, not against the files of what it calls, so a call into
another module's kernel could run a stale compilation of it.

The arithmetic is that of the numpy code they replaced (`flc`, `oflc`), in the same
order; the model's terms (I, N, G, F_c) come from `sinus_robot_sim.dynamics`, the
plant's own functions, evaluated by the caller. The products I v and the solve with
F_c are plain loops (numpy used BLAS and LAPACK), so they may differ in the last bits
(tests: `test_law_kernels.py`). Outputs go into arrays the caller passes (``out_*``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from sinus_fdi_observer.kernels import kernel

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@kernel
def all_finite(a: FloatArray) -> bool:
    """No NaN and no infinity in `a`."""
    for x in a.flat:  # noqa: SIM110 (a loop numba compiles; not a generator)
        if not math.isfinite(x):
            return False
    return True


@kernel
def _sign(x: float) -> float:
    """np.sign for one float (NaN stays NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0.0, -0.0 or NaN


@kernel
def solve4(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """x with a x = b for a (n, n), b (n,) into out: Gaussian elimination with partial
    pivoting (LAPACK's dgesv's algorithm; for an upper triangular `a`, as F_c is, it is
    back substitution)."""
    n = b.shape[0]
    m = a.copy()
    x = b.copy()
    for col in range(n):
        pivot = col
        for row in range(col + 1, n):
            if abs(m[row, col]) > abs(m[pivot, col]):
                pivot = row
        if pivot != col:
            for k in range(n):
                m[col, k], m[pivot, k] = m[pivot, k], m[col, k]
            x[col], x[pivot] = x[pivot], x[col]
        for row in range(col + 1, n):
            factor = m[row, col] / m[col, col]
            if factor != 0.0:
                for k in range(col, n):
                    m[row, k] -= factor * m[col, k]
                x[row] -= factor * x[col]
    for row in range(n - 1, -1, -1):
        acc = x[row]
        for k in range(row + 1, n):
            acc -= m[row, k] * out[k]
        out[row] = acc / m[row, row]


@kernel
def flc_law(
    q: FloatArray,
    qd: FloatArray,
    q_d: FloatArray,
    qd_d: FloatArray,
    qdd_d: FloatArray,
    dt: float,
    kp: FloatArray,
    kd: FloatArray,
    ki: FloatArray,
    gain_scale: FloatArray,
    integral: FloatArray,
    inertia: FloatArray,
    velocity: FloatArray,
    gravity: FloatArray,
    coefficients: FloatArray,
    torque_limit: FloatArray,
    integral_limit: FloatArray,
    actuator_fault: FloatArray,
    out_wanted: FloatArray,
    out_command: FloatArray,
    out_saturated_wanted: BoolArray,
    out_saturated: BoolArray,
    out_integral: FloatArray,
) -> None:
    """One step of eq. 33 (and eq. 34's compensation) for the four joints.

    v = qdd_d + (s kp) e + (s kd) de + (s ki) sum(e) dt with e = q_d - q, de = qd_d - qd
    and s the gain scale (ones but for the adaptive law); the wanted torque solves
    F_c tau = I v + N + G and is clipped at +-torque_limit (`out_wanted`,
    `out_saturated_wanted` where the clip acted); the command is the wanted torque less
    the actuator-fault estimate, clipped again (`out_command`; `out_saturated`: either
    clip acted). The error integral grows unless the wanted torque saturated with the
    error pushing the integral further, then is bounded by +-integral_limit.
    """
    n = q.shape[0]
    e = np.empty(n)
    v = np.empty(n)
    for j in range(n):
        e[j] = q_d[j] - q[j]
        de = qd_d[j] - qd[j]
        v[j] = (
            qdd_d[j]
            + (kp[j] * gain_scale[j]) * e[j]
            + (kd[j] * gain_scale[j]) * de
            + (ki[j] * gain_scale[j]) * integral[j]
        )
    generalized = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += inertia[i, k] * v[k]
        generalized[i] = acc + velocity[i] + gravity[i]
    tau = np.empty(n)
    solve4(coefficients, generalized, tau)
    for j in range(n):
        limit = torque_limit[j]
        wanted = min(max(tau[j], -limit), limit)
        saturated = wanted != tau[j]
        out_wanted[j] = wanted
        out_saturated_wanted[j] = saturated
        raw = wanted - actuator_fault[j]
        command = min(max(raw, -limit), limit)
        out_command[j] = command
        out_saturated[j] = saturated or command != raw
        grow = (not saturated) or (_sign(e[j]) != _sign(integral[j]))
        grown = integral[j] + e[j] * dt if grow else integral[j]
        bound = integral_limit[j]
        out_integral[j] = min(max(grown, -bound), bound)


@kernel
def adaptive_inputs(
    q: FloatArray,
    qd: FloatArray,
    q_d: FloatArray,
    qd_d: FloatArray,
    encoder_fault: FloatArray,
    e_scale: FloatArray,
    de_scale: FloatArray,
    symmetric: bool,
    error_sign: float,
    out_e: FloatArray,
    out_de: FloatArray,
) -> None:
    """Table 4's inputs (`AdaptiveFuzzyOflc.fuzzy_inputs`) for the FLC's error
    e = q_d - (q - encoder_fault) and rate de = qd_d - qd: symmetric (-|e| e_scale,
    -sign(e) de de_scale), else (error_sign e e_scale, error_sign de de_scale)."""
    for j in range(q.shape[0]):
        e = q_d[j] - (q[j] - encoder_fault[j])
        de = qd_d[j] - qd[j]
        if symmetric:
            out_e[j] = -abs(e) * e_scale[j]
            out_de[j] = -_sign(e) * de * de_scale[j]
        else:
            out_e[j] = error_sign * e * e_scale[j]
            out_de[j] = error_sign * de * de_scale[j]


@kernel
def adaptive_filter(
    raw: FloatArray,
    filtered: FloatArray,
    restart: bool,
    smoothing_gain: float,
    alpha_low: float,
    alpha_high: float,
    reference: float,
    out_filtered: FloatArray,
    out_alpha: FloatArray,
    out_gain_scale: FloatArray,
) -> None:
    """Eq. 36's factor from Table 4's raw output: the first-order filter (`restart`:
    it starts at the raw value, else filtered + gain (raw - filtered)) into
    `out_filtered`, clipped to [alpha_low, alpha_high] into `out_alpha`, alpha /
    reference into `out_gain_scale`."""
    for j in range(raw.shape[0]):
        smoothed = raw[j] if restart else filtered[j] + smoothing_gain * (raw[j] - filtered[j])
        out_filtered[j] = smoothed
        alpha = min(max(smoothed, alpha_low), alpha_high)
        out_alpha[j] = alpha
        out_gain_scale[j] = alpha / reference
