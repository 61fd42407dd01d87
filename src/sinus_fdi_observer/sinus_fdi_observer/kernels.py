"""Compiled per-step kernels of the diagnosis core (numba, pure core).

One diagnosis step works on arrays of four joints; as numpy it is ~150 calls, each
costing far more in its own overhead than in arithmetic. These kernels do the same
arithmetic in one compiled call each:

* `mamdani_evaluate`: `fuzzy.MamdaniSystem.evaluate` (Tables 3 and 4);
* `observer_step`: one step of a `observers.ModelObserver` (FLO, RFLO, T-S fuzzy RFLO),
  its T-S rule weights included (`rule_weights`);
* `torque_inputs`, `channels`, `after_decision`: the residual bank's arithmetic before
  the observers (the filtered torque channel, this step's thresholds, the T-S torque
  inputs), after them (fault changes, O_tau's widened thresholds, magnitudes, flags,
  torque-side events, reading jumps) and after the decision (eq. 30's adaptation, the
  fault baselines, the T-S fuzzy estimate) of `diagnosis.DiagnosisCore.step`.

Every kernel computes what the numpy code it replaced computed, operation by operation
in the same order (elementwise arithmetic, `exp` and `sqrt` give the same bits); only
sums of products (matrix-vector products, centroid integrals) are now plain loops in
index order instead of BLAS and numpy's pairwise reductions, so they may differ in the
last bits (tests: `test_kernels.py`). Compiled once per machine into numba's cache
(``NUMBA_CACHE_DIR``, which env.sh sets to build/numba_cache).

Arrays are float64 (bool flags, int64 stamps) and C-contiguous; outputs are written
into arrays the caller passes (``out_*``), so the Python side owns every array.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
Fn = TypeVar("Fn", bound=Callable[..., Any])

#: Observer kinds as the kernels take them (observers.OBSERVERS order, model-based only).
KIND_FLO, KIND_RFLO, KIND_TS_RFLO = 0, 1, 2


def kernel(fn: Fn) -> Fn:
    """`numba.njit` with the on-disk cache, keeping `fn`'s signature for mypy."""
    return cast(Fn, numba.njit(cache=True)(fn))


# --- fuzzy inference -------------------------------------------------------------------


@kernel
def mamdani_evaluate(
    e: FloatArray,
    de: FloatArray,
    e_range: FloatArray,
    e_centers: FloatArray,
    e_neg_inv_two_var: FloatArray,
    de_range: FloatArray,
    de_centers: FloatArray,
    de_neg_inv_two_var: FloatArray,
    rule_outputs: npt.NDArray[np.intp],
    output_mf: FloatArray,
    w_area: FloatArray,
    w_moment: FloatArray,
    midpoint: float,
    out: FloatArray,
) -> None:
    """`MamdaniSystem.evaluate` on flat inputs e, de (m,) into out (m,): clip to the
    universes (`*_range` = [low, high]), Gaussian memberships exp((d d)(-1 / 2 sigma^2)),
    min AND, max over each output set's rules, min implication and max aggregation on
    the sampled output universe (`output_mf` (n_out, resolution)), centroid by the
    trapezoid weights; the midpoint where nothing fires, NaN for a NaN input."""
    n_e = e_centers.shape[0]
    n_de = de_centers.shape[0]
    n_out = output_mf.shape[0]
    resolution = output_mf.shape[1]
    mu_e = np.empty(n_e)
    mu_de = np.empty(n_de)
    cut = np.empty(n_out)
    agg = np.empty(resolution)
    for i in range(e.shape[0]):
        x = e[i]
        z = de[i]
        if math.isnan(x) or math.isnan(z):
            out[i] = math.nan
            continue
        x = min(max(x, e_range[0]), e_range[1])
        z = min(max(z, de_range[0]), de_range[1])
        for a in range(n_e):
            d = x - e_centers[a]
            mu_e[a] = math.exp((d * d) * e_neg_inv_two_var[a])
        for b in range(n_de):
            d = z - de_centers[b]
            mu_de[b] = math.exp((d * d) * de_neg_inv_two_var[b])
        cut[:] = 0.0
        for a in range(n_e):
            for b in range(n_de):
                k = rule_outputs[a, b]
                cut[k] = max(cut[k], min(mu_e[a], mu_de[b]))
        # the aggregated output membership, output set by output set (vectorisable)
        agg[:] = 0.0
        for k in range(n_out):
            c = cut[k]
            for s in range(resolution):
                agg[s] = max(agg[s], min(c, output_mf[k, s]))
        # the centroid's integrals in four interleaved partial sums (vectorisable)
        a0 = a1 = a2 = a3 = 0.0
        m0 = m1 = m2 = m3 = 0.0
        body = resolution - resolution % 4
        for s in range(0, body, 4):
            a0 += agg[s] * w_area[s]
            a1 += agg[s + 1] * w_area[s + 1]
            a2 += agg[s + 2] * w_area[s + 2]
            a3 += agg[s + 3] * w_area[s + 3]
            m0 += agg[s] * w_moment[s]
            m1 += agg[s + 1] * w_moment[s + 1]
            m2 += agg[s + 2] * w_moment[s + 2]
            m3 += agg[s + 3] * w_moment[s + 3]
        area = (a0 + a1) + (a2 + a3)
        moment = (m0 + m1) + (m2 + m3)
        for s in range(body, resolution):
            area += agg[s] * w_area[s]
            moment += agg[s] * w_moment[s]
        out[i] = midpoint if area == 0.0 else moment / area


# --- the observers ---------------------------------------------------------------------


@kernel
def rule_weights(
    position_z: FloatArray,
    torque_raw_z: FloatArray,
    torque_z: FloatArray,
    sharpness: float,
    out: FloatArray,
) -> None:
    """The T-S rules' weights (4 rules, m) [normal, actuator, encoder, torque sensor]
    into `out` from P, T, U (m,) in thresholds: "high" is the logistic 1 / (1 +
    exp(-sharpness (z - 1))), "low" 1 - high, and the rules are low P low U, high P
    high T, high P low T, low P high U."""
    slope = -sharpness
    for j in range(position_z.shape[0]):
        high_p = 1.0 / (1.0 + math.exp(slope * (position_z[j] - 1.0)))
        high_t = 1.0 / (1.0 + math.exp(slope * (torque_raw_z[j] - 1.0)))
        high_u = 1.0 / (1.0 + math.exp(slope * (torque_z[j] - 1.0)))
        low_p = 1 - high_p
        out[0, j] = low_p * (1 - high_u)
        out[1, j] = high_p * high_t
        out[2, j] = high_p * (1 - high_t)
        out[3, j] = low_p * high_u


@kernel
def observer_step(
    kind: int,
    f: FloatArray,
    b_u: FloatArray,
    b_own: FloatArray,
    const: FloatArray,
    c: FloatArray,
    c0: FloatArray,
    k_x: FloatArray,
    k_d: FloatArray,
    rule_k_x: FloatArray,
    rule_k_d: FloatArray,
    kappa: float,
    sharpness: float,
    vs_layer: float,
    offset_gain: float,
    dt: float,
    x: FloatArray,
    fault: FloatArray,
    correction: FloatArray,
    position_prev: FloatArray,
    hold: BoolArray,
    offset: FloatArray,
    scale: FloatArray,
    y: FloatArray,
    u: FloatArray,
    torque_z: FloatArray,
    torque_raw_z: FloatArray,
    out_x: FloatArray,
    out_rows: FloatArray,
) -> None:
    """One step of a FLO / RFLO / T-S fuzzy RFLO (`observers.ModelObserver.step`).

    Model (4 joints, n states): x(k+1) = F x + B_u u + b_own fault + const, yhat = C x
    + c0 (+ the corrector's `correction`); gains K_x (4, n), K_d (4,), or for the T-S
    kind the rules' (4, 4, n), (4, 4) blended by `rule_weights`. `hold`/`offset`: the
    encoder faults identified and their offsets. Writes the next state into `out_x`
    (4, n) and rows [residual e, next fault, position, velocity, next offset] into
    `out_rows` (5, 4).
    """
    n_joints, n = x.shape
    n_inputs = u.shape[0]
    e = out_rows[0]
    fault_next = out_rows[1]
    position = out_rows[2]
    velocity = out_rows[3]
    offset_next = out_rows[4]
    e_used = np.empty(n_joints)
    for j in range(n_joints):
        # the model with y replaced by the estimate, driven by u and the fault
        yhat = 0.0
        for i in range(n):
            acc = 0.0
            for m in range(n_inputs):
                acc += b_u[j, i, m] * u[m]
            drive = acc + b_own[j, i] * fault[j]
            acc = 0.0
            for m in range(n):
                acc += f[j, i, m] * x[j, m]
            prior = acc + drive + const[j, i]
            out_x[j, i] = prior
            yhat += c[j, i] * prior
        e[j] = y[j] - (yhat + c0[j] + correction[j])
        if hold[j]:
            e_used[j] = e[j] - offset[j]
            offset_next[j] = offset[j] + offset_gain * e_used[j]
        else:
            e_used[j] = e[j]
            offset_next[j] = 0.0
    weights = np.empty((rule_k_d.shape[0], n_joints))
    if kind == KIND_TS_RFLO:
        position_z = np.empty(n_joints)
        for j in range(n_joints):
            position_z[j] = abs(e[j]) / scale[j]
        rule_weights(position_z, torque_raw_z, torque_z, sharpness, weights)
    for j in range(n_joints):
        if kind == KIND_TS_RFLO:
            # the gains blended over the rules, summed rule by rule
            gain_d = weights[0, j] * rule_k_d[0, j]
            for r in range(1, rule_k_d.shape[0]):
                gain_d = gain_d + weights[r, j] * rule_k_d[r, j]
            for i in range(n):
                gain_x = weights[0, j] * rule_k_x[0, j, i]
                for r in range(1, rule_k_d.shape[0]):
                    gain_x = gain_x + weights[r, j] * rule_k_x[r, j, i]
                out_x[j, i] = out_x[j, i] + gain_x * e_used[j]
        else:
            gain_d = k_d[j]
            for i in range(n):
                out_x[j, i] = out_x[j, i] + k_x[j, i] * e_used[j]
        increment = gain_d * e_used[j]
        if kind != KIND_FLO:
            # |z|^0.5 sgn(z), linear inside the boundary layer |z| < vs_layer
            zs = e_used[j] / scale[j]
            vs = zs / math.sqrt(max(abs(zs), vs_layer))
            increment = increment + kappa * gain_d * scale[j] * vs
        fault_next[j] = fault[j] + increment
        acc = 0.0
        for i in range(n):
            acc += c[j, i] * out_x[j, i]
        position[j] = acc + c0[j]
        velocity[j] = (position[j] - position_prev[j]) / dt


# --- thresholds and the residual bank --------------------------------------------------


@kernel
def _sign(x: float) -> float:
    """np.sign for one float (NaN stays NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x


@kernel
def adapt_thresholds(
    minimum: FloatArray,
    env: FloatArray,
    integral: FloatArray,
    err_prev: FloatArray,
    magnitude: FloatArray,
    frozen: BoolArray,
    dt: float,
    slew: float,
    lam: float,
    lam_half_squared: float,
    cap: float,
) -> None:
    """One step of eq. 30's adaptation (`diagnosis.ThresholdShape`) of channels (k, 4),
    in place: e = |r| / minimum - env (`magnitude` = |r|), the integral of e (held on
    `frozen` joints), s = lam e + (lam / 2)^2 integral + (e - e_prev) / dt, env moved by
    dt slew sign(s) within [0, cap] (held on frozen joints), e_prev = e."""
    rows, n_joints = minimum.shape
    for r in range(rows):
        for j in range(n_joints):
            err = magnitude[r, j] / minimum[r, j] - env[r, j]
            if not frozen[j]:
                integral[r, j] = integral[r, j] + err * dt
            s = lam * err + lam_half_squared * integral[r, j] + (err - err_prev[r, j]) / dt
            moved = env[r, j] + dt * slew * _sign(s)
            err_prev[r, j] = err
            if not frozen[j]:
                env[r, j] = min(max(moved, 0.0), cap)


@kernel
def torque_inputs(
    window: FloatArray,
    window_state: IntArray,
    tau_sensor: FloatArray,
    u_prev: FloatArray,
    minimum: FloatArray,
    env: FloatArray,
    gain: float,
    fault_u: FloatArray,
    fault_tau: FloatArray,
    baseline: FloatArray,
    encoder_out: BoolArray,
    y: FloatArray,
    sensor_offset: FloatArray,
    out_thresholds: FloatArray,
    out_rows: FloatArray,
) -> None:
    """The residual bank's step before its observers (`diagnosis.DiagnosisCore.step`).

    Appends tau_sensor - u_prev to the moving-average `window` (steps, 4) whose
    `window_state` is [entries held, next row]; writes this step's thresholds
    minimum (1 + gain env) (4 channels, 4) into `out_thresholds` and the rows
    [r_torque (the window's mean, oldest entry first), torque_z = |unexplained| / TH_tau
    with unexplained = r_torque - (fault_u - baseline_u) + (fault_tau - baseline_tau),
    torque_raw_z = |r_torque| / TH_tau, O_u's reading y_u (y less the offset where an
    encoder fault is identified)] into `out_rows` (4, 4).
    """
    steps, n_joints = window.shape
    count = window_state[0]
    slot = window_state[1]
    for j in range(n_joints):
        window[slot, j] = tau_sensor[j] - u_prev[j]
    count = min(count + 1, steps)
    window_state[0] = count
    window_state[1] = (slot + 1) % steps
    oldest = (slot + 1 - count) % steps
    for r in range(minimum.shape[0]):
        for j in range(n_joints):
            out_thresholds[r, j] = minimum[r, j] * (1.0 + gain * env[r, j])
    for j in range(n_joints):
        total = window[oldest, j]
        for i in range(1, count):
            total = total + window[(oldest + i) % steps, j]
        r_torque = total / count
        out_rows[0, j] = r_torque
        unexplained = r_torque - (fault_u[j] - baseline[0, j]) + (fault_tau[j] - baseline[1, j])
        out_rows[1, j] = abs(unexplained) / out_thresholds[0, j]
        out_rows[2, j] = abs(r_torque) / out_thresholds[0, j]
        out_rows[3, j] = y[j] - sensor_offset[j] if encoder_out[j] else y[j]


@kernel
def channels(
    t_ns: int,
    tau_sensor: FloatArray,
    u_prev: FloatArray,
    r_torque: FloatArray,
    residual_u: FloatArray,
    residual_tau: FloatArray,
    estimate_u: FloatArray,
    estimate_tau: FloatArray,
    baseline: FloatArray,
    thresholds: FloatArray,
    has_previous: bool,
    tau_prev: FloatArray,
    raw_prev: FloatArray,
    torque_jump: FloatArray,
    jump_decay: float,
    input_gain: FloatArray,
    input_uncertainty: float,
    jump_factor: float,
    torque_flag_prev: BoolArray,
    torque_event_ns: IntArray,
    flags_prev: IntArray,
    out_rows: FloatArray,
    out_magnitude: FloatArray,
    out_flags: IntArray,
    out_torque_flag: BoolArray,
    out_reading_jump: BoolArray,
) -> None:
    """The residual bank's step after its observers, before the decision.

    Fault estimates as changes from their baselines; O_tau's thresholds widened by the
    torque sensor's recent jumps (`torque_jump`, decaying by `jump_decay` a step, in
    place; `tau_prev`, `raw_prev` hold the last step's torque sensor reading and raw
    torque channel, updated in place, and `has_previous` says whether they are set);
    the magnitudes [|r_torque|, |O_u's residual|, |O_tau's residual|, max |fault
    change|] (what the thresholds adapt on) into `out_magnitude` (4, 4); the flags;
    torque-side events (the torque flag rising or falling, the raw channel jumping by a
    threshold) stamped into `torque_event_ns` and `torque_flag_prev` in place; a reading
    jump where both observers' errors leap to `jump_factor` thresholds from no flags.
    `out_rows` (4, 4): [fault_u, fault_tau (changes), th_sensor, th_fault_tau]. Flags as
    `diagnosis` FLAG_TORQUE 1, FLAG_COMMAND 2, FLAG_SENSOR 4.
    """
    for j in range(tau_sensor.shape[0]):
        fault_u = estimate_u[j] - baseline[0, j]
        fault_tau = estimate_tau[j] - baseline[1, j]
        if has_previous:
            torque_jump[j] = max(torque_jump[j] * jump_decay, abs(tau_sensor[j] - tau_prev[j]))
        tau_prev[j] = tau_sensor[j]
        th_torque = thresholds[0, j]
        th_position = thresholds[1, j]
        th_sensor = thresholds[2, j] + input_uncertainty * input_gain[j] * torque_jump[j]
        th_fault = thresholds[3, j]
        th_fault_tau = th_fault + input_uncertainty * torque_jump[j]
        out_rows[0, j] = fault_u
        out_rows[1, j] = fault_tau
        out_rows[2, j] = th_sensor
        out_rows[3, j] = th_fault_tau
        abs_torque = abs(r_torque[j])
        abs_position = abs(residual_u[j])
        abs_sensor = abs(residual_tau[j])
        abs_fault_u = abs(fault_u)
        abs_fault_tau = abs(fault_tau)
        out_magnitude[0, j] = abs_torque
        out_magnitude[1, j] = abs_position
        out_magnitude[2, j] = abs_sensor
        out_magnitude[3, j] = max(abs_fault_u, abs_fault_tau)
        torque_flag = abs_torque >= th_torque
        command_flag = abs_position >= th_position or abs_fault_u >= th_fault
        sensor_flag = abs_sensor >= th_sensor or abs_fault_tau >= th_fault_tau
        flags = (1 if torque_flag else 0) + (2 if command_flag else 0) + (4 if sensor_flag else 0)
        out_flags[j] = flags
        out_torque_flag[j] = torque_flag
        raw = tau_sensor[j] - u_prev[j]
        jump = has_previous and abs(raw - raw_prev[j]) >= th_torque
        raw_prev[j] = raw
        if torque_flag != torque_flag_prev[j] or jump:
            torque_event_ns[j] = t_ns
        torque_flag_prev[j] = torque_flag
        leap = abs_position >= jump_factor * th_position and abs_sensor >= jump_factor * th_sensor
        out_reading_jump[j] = leap and flags_prev[j] == 0
        flags_prev[j] = flags


@kernel
def after_decision(
    frozen: BoolArray,
    minimum: FloatArray,
    env: FloatArray,
    integral: FloatArray,
    err_prev: FloatArray,
    magnitude: FloatArray,
    dt: float,
    slew: float,
    lam: float,
    lam_half_squared: float,
    cap: float,
    baseline: FloatArray,
    baseline_gain: float,
    faults: FloatArray,
    ts_estimate: bool,
    residual_tau: FloatArray,
    r_torque: FloatArray,
    th_sensor: FloatArray,
    th_fault_tau: FloatArray,
    sharpness: float,
    encoder_out: BoolArray,
    out_actuator_fault: FloatArray,
) -> None:
    """The residual bank's step after the decision: eq. 30's adaptation of the four
    channels' thresholds on `magnitude` (`adapt_thresholds`, in place), the fault
    baselines (2, 4) following the fault changes `faults` (2, 4) by `baseline_gain`
    (in place), both held on `frozen` joints; and the actuator-fault estimate into
    `out_actuator_fault`: O_u's (faults[0]), or with `ts_estimate` the T-S fuzzy RFLO's
    blend towards the torque channel by the trust that O_tau is consistent (its residual
    and fault change near zero: 1 / (1 + exp(sharpness (z - 1))) each), full trust on
    joints whose encoder fault is identified."""
    adapt_thresholds(
        minimum, env, integral, err_prev, magnitude, frozen, dt, slew, lam, lam_half_squared, cap
    )
    for r in range(baseline.shape[0]):
        for j in range(baseline.shape[1]):
            if not frozen[j]:
                baseline[r, j] = baseline[r, j] + baseline_gain * faults[r, j]
    for j in range(r_torque.shape[0]):
        fault_u = faults[0, j]
        if not ts_estimate:
            out_actuator_fault[j] = fault_u
            continue
        if encoder_out[j]:
            trust = 1.0
        else:
            z_r = abs(residual_tau[j]) / th_sensor[j]
            z_f = abs(faults[1, j]) / th_fault_tau[j]
            consistent_r = 1.0 / (1.0 + math.exp(sharpness * (z_r - 1.0)))
            consistent_f = 1.0 / (1.0 + math.exp(sharpness * (z_f - 1.0)))
            trust = consistent_r * consistent_f
        out_actuator_fault[j] = fault_u + trust * (r_torque[j] - fault_u)


@kernel
def bank_front(
    # torque_inputs
    window: FloatArray,
    window_state: IntArray,
    tau_sensor: FloatArray,
    u_prev: FloatArray,
    minimum: FloatArray,
    env: FloatArray,
    gain: float,
    baseline: FloatArray,
    encoder_out: BoolArray,
    y: FloatArray,
    # the observers' model and gains (one for both)
    kind: int,
    f: FloatArray,
    b_u: FloatArray,
    b_own: FloatArray,
    const: FloatArray,
    c: FloatArray,
    c0: FloatArray,
    k_x: FloatArray,
    k_d: FloatArray,
    rule_k_x: FloatArray,
    rule_k_d: FloatArray,
    kappa: float,
    sharpness: float,
    vs_layer: float,
    offset_gain: float,
    dt: float,
    # O_u's and O_tau's states
    x_u: FloatArray,
    fault_u: FloatArray,
    correction_u: FloatArray,
    position_u: FloatArray,
    hold_u: BoolArray,
    offset_u: FloatArray,
    scale_u: FloatArray,
    x_tau: FloatArray,
    fault_tau: FloatArray,
    correction_tau: FloatArray,
    position_tau: FloatArray,
    hold_tau: BoolArray,
    offset_tau: FloatArray,
    scale_tau: FloatArray,
    # channels
    t_ns: int,
    has_previous: bool,
    tau_prev: FloatArray,
    raw_prev: FloatArray,
    torque_jump: FloatArray,
    jump_decay: float,
    input_gain: FloatArray,
    input_uncertainty: float,
    jump_factor: float,
    torque_flag_prev: BoolArray,
    torque_event_ns: IntArray,
    flags_prev: IntArray,
    # outputs
    out_thresholds: FloatArray,
    out_inputs: FloatArray,
    out_x_u: FloatArray,
    out_rows_u: FloatArray,
    out_x_tau: FloatArray,
    out_rows_tau: FloatArray,
    out_rows: FloatArray,
    out_magnitude: FloatArray,
    out_flags: IntArray,
    out_torque_flag: BoolArray,
    out_reading_jump: BoolArray,
) -> None:
    """`torque_inputs`, the steps of O_u (on y_u, driven by u_prev) and O_tau (on y,
    driven by tau_sensor) by `observer_step`, and `channels`, in one call: the residual
    bank's step up to the decision when both observers are model observers of one
    model (arguments: those of the three kernels)."""
    torque_inputs(
        window,
        window_state,
        tau_sensor,
        u_prev,
        minimum,
        env,
        gain,
        fault_u,
        fault_tau,
        baseline,
        encoder_out,
        y,
        offset_tau,
        out_thresholds,
        out_inputs,
    )
    torque_z = out_inputs[1]
    torque_raw_z = out_inputs[2]
    observer_step(
        kind, f, b_u, b_own, const, c, c0, k_x, k_d, rule_k_x, rule_k_d, kappa, sharpness,
        vs_layer, offset_gain, dt, x_u, fault_u, correction_u, position_u, hold_u, offset_u,
        scale_u, out_inputs[3], u_prev, torque_z, torque_raw_z, out_x_u, out_rows_u,
    )  # fmt: skip
    observer_step(
        kind, f, b_u, b_own, const, c, c0, k_x, k_d, rule_k_x, rule_k_d, kappa, sharpness,
        vs_layer, offset_gain, dt, x_tau, fault_tau, correction_tau, position_tau, hold_tau,
        offset_tau, scale_tau, y, tau_sensor, torque_z, torque_raw_z, out_x_tau, out_rows_tau,
    )  # fmt: skip
    channels(
        t_ns,
        tau_sensor,
        u_prev,
        out_inputs[0],
        out_rows_u[0],
        out_rows_tau[0],
        out_rows_u[1],
        out_rows_tau[1],
        baseline,
        out_thresholds,
        has_previous,
        tau_prev,
        raw_prev,
        torque_jump,
        jump_decay,
        input_gain,
        input_uncertainty,
        jump_factor,
        torque_flag_prev,
        torque_event_ns,
        flags_prev,
        out_rows,
        out_magnitude,
        out_flags,
        out_torque_flag,
        out_reading_jump,
    )
