"""The compiled kernels against the numpy formulas they replaced (seeded random inputs).

Elementwise arithmetic gives the same bits in numba and numpy, so where a kernel is
only that (eq. 30's adaptation, the T-S fuzzy estimate) it is compared exactly. Where it
sums products (the observers' matrix-vector updates, the centroid of a Mamdani system)
the kernel adds in index order and numpy used BLAS or pairwise sums: those agree within
a few ulp of the terms, checked with tolerances stated at each test. The logistic
memberships go through exp, whose numpy and libm versions agree to the bit here but
not on every CPU, so those are checked within 1e-14 relative.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sinus_fdi_observer.diagnosis import ThresholdShape
from sinus_fdi_observer.fuzzy import table3_system, table4_system
from sinus_fdi_observer.kernels import (
    adapt_thresholds,
    after_decision,
    mamdani_evaluate,
    rule_weights,
)
from sinus_fdi_observer.model import load_model
from sinus_fdi_observer.observers import OFFSET_GAIN, VS_LAYER, ModelObserver, ObserverGains


@pytest.mark.parametrize("build", [table3_system, table4_system])
def test_mamdani_kernel_is_the_numpy_inference(build) -> None:  # type: ignore[no-untyped-def]
    system = build()
    rng = np.random.default_rng(3)
    e_low, e_high = system.error_sets.low, system.error_sets.high
    de_low, de_high = system.change_sets.low, system.change_sets.high
    # inputs over 1.5 times the universes (the clip runs too)
    e = rng.uniform(1.5 * e_low, 1.5 * e_high, 5000)
    de = rng.uniform(1.5 * de_low, 1.5 * de_high, 5000)
    ours = system.evaluate(e, de)
    reference = system.evaluate_reference(e, de)
    # centroid sums in another order: within 1e-12 of the output range
    span = system.output_sets.high - system.output_sets.low
    assert_allclose(ours, reference, rtol=0.0, atol=1e-12 * span)
    # shapes: scalars give 0-d, broadcasting as numpy
    assert system.evaluate(0.0, 0.0).shape == ()
    assert system.evaluate(e[:4], 0.0).shape == (4,)
    assert system.evaluate(e[:12].reshape(3, 4), de[:4]).shape == (3, 4)
    # NaN in, NaN out; the kernel itself on flat arrays
    assert np.isnan(system.evaluate(np.nan, 0.0))
    out = np.empty(3)
    mamdani_evaluate(e[:3], de[:3], *system._kernel_args, out)
    assert_allclose(out, reference[:3], rtol=0.0, atol=1e-12 * span)


def _numpy_rule_weights(z: np.ndarray, sharpness: float) -> np.ndarray:
    """The T-S weights as observers.py computed them before the kernel (4 rules, ...)."""
    memberships = np.empty((6, *z.shape[1:]))
    memberships[:3] = 1.0 / (1.0 + np.exp(-sharpness * (z - 1.0)))
    memberships[3:] = 1 - memberships[:3]
    return memberships[[3, 0, 0, 3]] * memberships[[5, 1, 4, 2]]


def test_rule_weights_kernel_is_the_logistic_rule_products() -> None:
    rng = np.random.default_rng(4)
    z = rng.uniform(0.0, 4.0, (3, 200))
    out = np.empty((4, 200))
    rule_weights(z[0], z[1], z[2], 6.0, out)
    assert_allclose(out, _numpy_rule_weights(z, 6.0), rtol=1e-14, atol=0.0)
    assert_allclose(out.sum(axis=0), 1.0, rtol=1e-14)


def _numpy_observer_step(
    o: ModelObserver, y: np.ndarray, u: np.ndarray, torque_z: np.ndarray, raw_z: np.ndarray
) -> tuple[np.ndarray, ...]:
    """One step of `o` as observers.step_together computed it in numpy, for one observer:
    (residual, next state, next fault, position, velocity, next offset)."""
    model = o.model
    drive = model.B_u @ u + o._b_own * o.fault[:, None]
    x_prior = (o.F @ o.x[:, :, None])[:, :, 0] + drive + o.const
    e = y - (np.sum(model.C * x_prior, axis=-1) + model.c0 + o.correction)
    e_used = np.where(o.sensor_hold, e - o.sensor_offset, e)
    offset = np.where(o.sensor_hold, o.sensor_offset + OFFSET_GAIN * e_used, 0.0)
    k_x, k_d = o.K_x, o.K_d
    if o.kind == "ts_rflo":
        z = np.stack([np.abs(e) / o.residual_scale, raw_z, torque_z])
        w = _numpy_rule_weights(z, o.gains.ts_sharpness)
        k_x = np.sum(w[..., None] * o.rule_K_x, axis=0)
        k_d = np.sum(w * o.rule_K_d, axis=0)
    x_next = x_prior + k_x * e_used[:, None]
    increment = k_d * e_used
    if o.kind != "flo":
        zs = e_used / o.residual_scale
        vs = zs / np.sqrt(np.maximum(np.abs(zs), VS_LAYER))
        increment = increment + o.gains.kappa * k_d * o.residual_scale * vs
    fault = o.fault + increment
    position = np.sum(model.C * x_next, axis=-1) + model.c0
    velocity = (position - o.position) / o.dt
    return e, x_next, fault, position, velocity, offset


@pytest.mark.parametrize("kind", ["flo", "rflo", "ts_rflo"])
def test_observer_kernel_is_the_numpy_step(kind: str) -> None:
    model = load_model().arx_laguerre
    gains = ObserverGains(
        encoder_std=np.array([2e-6, 2e-4, 2e-4, 2e-4]),
        model_std=np.array([2e-6, 2e-4, 2e-4, 2e-4]),
        fault_rate=np.array([0.08, 0.04, 0.02, 0.02]),
        ts_alpha=(3.0, -1.0, 0.0),
    )
    obs = ModelObserver(
        kind, model, gains, 0.002, residual_scale=np.array([2e-5, 3e-3, 3e-3, 3e-3])
    )
    rng = np.random.default_rng(8)
    y0 = np.array([0.002, 0.0, 0.05, 0.9])
    u0 = np.array([1e-3, 2e-5, 3e-5, -1e-5])
    obs.reset(y0, u0)
    obs.sensor_hold[2] = True  # one joint with an identified encoder fault
    obs.sensor_offset[2] = 0.01
    for k in range(200):
        y = y0 + rng.normal(0.0, [2e-6, 2e-3, 2e-3, 2e-3])
        u = u0 + rng.normal(0.0, 1e-4, 4)
        torque_z, raw_z = rng.uniform(0.0, 3.0, (2, 4))
        want = _numpy_observer_step(obs, y, u, torque_z, raw_z)
        out = obs.step(y, y, u, torque_z, raw_z)
        got = (out.residual, obs.x, out.fault, out.position, out.velocity, obs.sensor_offset)
        for name, a, b in zip(
            ("e", "x", "fault", "position", "velocity", "offset"), got, want, strict=True
        ):
            # sums of 16-20 products in another order: within 1e-12 of the largest term
            # (the state reaches ~1e2 of its output's units, the estimate follows it)
            scale = max(float(np.max(np.abs(b))), 1e-30)
            assert_allclose(a, b, rtol=1e-9, atol=1e-12 * scale, err_msg=f"{name} at {k}")
        # carry on from the numpy state, so each step is compared on its own
        obs.x, obs.fault, obs.position = want[1], want[2], want[3]
        obs.e_prev, obs.sensor_offset = want[0], want[5]


def _numpy_adapted(sh, dt, minimum, env, integral, err_prev, magnitude, frozen):  # type: ignore[no-untyped-def]
    """Eq. 30's adaptation as diagnosis._adapted computed it in numpy."""
    err = magnitude / minimum - env
    integral = np.where(frozen, integral, integral + err * dt)
    s = sh.lam * err + (sh.lam / 2.0) ** 2 * integral + (err - err_prev) / dt
    moved = env + dt * sh.slew * np.sign(s)
    return integral, err, np.where(frozen, env, np.minimum(np.maximum(moved, 0.0), sh.cap))


def test_threshold_kernel_is_the_numpy_adaptation_to_the_bit() -> None:
    rng = np.random.default_rng(6)
    sh, dt = ThresholdShape(), 0.002
    minimum = rng.uniform(0.5, 2.0, (4, 4))
    env, integral, err_prev = np.zeros((3, 4, 4))
    ref = (integral.copy(), err_prev.copy(), env.copy())
    for k in range(400):
        magnitude = rng.uniform(0.0, 4.0, (4, 4))
        frozen = np.array([k > 300, False, k > 150, False])
        ref = _numpy_adapted(sh, dt, minimum, ref[2], ref[0], ref[1], magnitude, frozen)
        adapt_thresholds(
            minimum, env, integral, err_prev, magnitude, frozen, dt, sh.slew, sh.lam,
            (sh.lam / 2.0) ** 2, sh.cap,
        )  # fmt: skip
        assert_array_equal(integral, ref[0], err_msg=str(k))
        assert_array_equal(err_prev, ref[1], err_msg=str(k))
        assert_array_equal(env, ref[2], err_msg=str(k))
    assert np.all(env[:, 1] > 0.0) and np.all(env <= sh.cap)  # it adapted, within its cap


def test_after_decision_kernel_is_the_numpy_ts_estimate_and_baseline() -> None:
    rng = np.random.default_rng(9)
    sh, dt, sharp = ThresholdShape(), 0.002, 6.0
    for k in range(100):
        frozen = rng.uniform(size=4) < 0.3
        encoder_out = rng.uniform(size=4) < 0.3
        minimum = rng.uniform(0.5, 2.0, (4, 4))
        env, integral, err_prev = np.zeros((3, 4, 4))
        magnitude = rng.uniform(0.0, 3.0, (4, 4))
        baseline = rng.normal(0.0, 1e-3, (2, 4))
        faults = rng.normal(0.0, 1e-3, (2, 4))
        residual_tau, r_torque = rng.normal(0.0, 1e-3, (2, 4))
        th_sensor, th_fault_tau = rng.uniform(1e-4, 2e-3, (2, 4))
        a = 1.0 / (k + 1)
        want_baseline = np.where(frozen, baseline, baseline + a * faults)
        z = np.stack([np.abs(residual_tau) / th_sensor, np.abs(faults[1]) / th_fault_tau])
        consistent_r, consistent_f = 1.0 / (1.0 + np.exp(sharp * (z - 1.0)))
        trust = np.where(encoder_out, 1.0, consistent_r * consistent_f)
        want = faults[0] + trust * (r_torque - faults[0])
        out = np.empty(4)
        after_decision(
            frozen, minimum, env, integral, err_prev, magnitude, dt, sh.slew, sh.lam,
            (sh.lam / 2.0) ** 2, sh.cap, baseline, a, faults, True, residual_tau, r_torque,
            th_sensor, th_fault_tau, sharp, encoder_out, out,
        )  # fmt: skip
        assert_array_equal(baseline, want_baseline)
        assert_allclose(out, want, rtol=1e-14, atol=1e-20)  # through exp: see the module
        after_decision(
            frozen, minimum, env, integral, err_prev, magnitude, dt, sh.slew, sh.lam,
            (sh.lam / 2.0) ** 2, sh.cap, baseline, a, faults, False, residual_tau, r_torque,
            th_sensor, th_fault_tau, sharp, encoder_out, out,
        )  # fmt: skip
        assert_array_equal(out, faults[0])  # not T-S: O_u's own estimate
