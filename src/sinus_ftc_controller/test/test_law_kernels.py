"""The control laws' kernels against the numpy formulas they replaced (seeded inputs).

The law's products I v and the solve with F_c were BLAS and LAPACK calls; the kernel
adds in index order and eliminates in plain loops, so the torques agree within a few
ulp (rtol 1e-12, the tolerance test_flc.py always used against its hand formula).
The fuzzy inputs and the factor's filter are elementwise: compared exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sinus_ftc_controller.flc import FeedbackLinearizationController
from sinus_ftc_controller.law_kernels import adaptive_filter, adaptive_inputs, flc_law, solve4
from sinus_ftc_controller.oflc import AdaptiveConfig, AdaptiveFuzzyOflc, default_flc_config
from sinus_robot_sim.dynamics import PlantParams, dynamics_terms, load_plant_params
from sinus_robot_sim.slave import default_plant_file

HOME = np.array([0.002, 0.0, 0.05, 0.9])


@pytest.fixture(scope="module")
def nominal() -> PlantParams:
    return load_plant_params(default_plant_file())


def test_solve4_is_numpys_solve() -> None:
    rng = np.random.default_rng(1)
    for k in range(500):
        a = rng.normal(size=(4, 4)) + 4.0 * np.eye(4)
        if k % 2:
            a = np.triu(a)  # F_c's shape
        b = rng.normal(size=4)
        out = np.empty(4)
        solve4(a, b, out)
        assert_allclose(out, np.linalg.solve(a, b), rtol=1e-12, atol=1e-14)
    # a matrix needing a row exchange
    a = np.array([[0.0, 1.0, 0, 0], [1.0, 0, 0, 0], [0, 0, 2.0, 0], [0, 0, 0, 3.0]])
    solve4(a, np.array([1.0, 2.0, 3.0, 4.0]), out)
    assert_allclose(out, [2.0, 1.0, 1.5, 4.0 / 3.0], rtol=1e-15)


def test_flc_kernel_is_the_numpy_law(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    rng = np.random.default_rng(2)
    integral = np.zeros(4)
    saturated_seen = np.zeros(4, dtype=bool)
    for _ in range(400):
        q = HOME + rng.uniform(-1, 1, 4) * np.array([0.001, 0.2, 0.04, 0.1]) + [0.01, 0, 1, 0]
        qd = rng.normal(0, 1, 4) * np.array([0.005, 0.3, 0.3, 0.3])
        far = 10.0 ** rng.uniform(-1.0, 1.5)
        q_d = q + far * rng.normal(0, 1, 4) * np.array([2e-4, 0.02, 0.05, 0.02])
        qd_d = qd + far * rng.normal(0, 1, 4) * np.array([0.002, 0.1, 0.2, 0.1])
        qdd_d = rng.normal(0, 1, 4)
        scale = rng.uniform(0.2, 3.5, 4)
        f_hat = rng.normal(0, 1, 4) * 0.3 * nominal.max_torque
        dt = 0.002
        # eq. 33-34 as flc.py and oflc.py computed them in numpy
        e, de = q_d - q, qd_d - qd
        v = qdd_d + (cfg.kp * scale) * e + (cfg.kd * scale) * de + (cfg.ki * scale) * integral
        inertia, velocity, gravity, coefficients = dynamics_terms(q, qd, nominal)
        tau = np.linalg.solve(coefficients, inertia @ v + velocity + gravity)
        wanted = np.clip(tau, -cfg.torque_limit, cfg.torque_limit)
        sat = wanted != tau
        grow = ~sat | (np.sign(e) != np.sign(integral))
        new_integral = np.clip(
            np.where(grow, integral + e * dt, integral), -cfg.integral_limit, cfg.integral_limit
        )
        command = np.clip(wanted - f_hat, -cfg.torque_limit, cfg.torque_limit)

        out = np.empty((3, 4))
        flags = np.empty((2, 4), dtype=bool)
        flc_law(
            q, qd, q_d, qd_d, qdd_d, dt, cfg.kp, cfg.kd, cfg.ki, scale, integral, inertia,
            velocity, gravity, coefficients, cfg.torque_limit, cfg.integral_limit, f_hat,
            out[0], out[1], flags[0], flags[1], out[2],
        )  # fmt: skip
        limit = cfg.torque_limit
        # within a few ulp; at the limit both clip to it (a torque a few ulp from the
        # limit may be clipped on one side only, so the flags are compared away from it)
        assert_allclose(out[0], wanted, rtol=1e-12, atol=1e-18)
        assert_allclose(out[1], command, rtol=1e-12, atol=1e-18)
        clear = np.abs(np.abs(tau) - limit) > 1e-9 * limit
        assert_array_equal(flags[0][clear], sat[clear])
        assert_allclose(out[2], new_integral, rtol=1e-12, atol=1e-18)
        saturated_seen |= sat
        integral = new_integral
    assert saturated_seen.any()  # the saturation and anti-windup paths ran


def test_adaptive_kernels_are_the_numpy_factor(nominal) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    for symmetric, sign in ((True, -1.0), (False, -1.0), (False, 1.0)):
        law = AdaptiveFuzzyOflc(
            default_flc_config(nominal.max_torque),
            nominal,
            AdaptiveConfig(symmetric=symmetric, error_sign=sign),
        )
        filtered = np.full(4, law.reference)
        for _ in range(100):
            q, q_d = HOME + rng.normal(0, 0.01, (2, 4))
            qd, qd_d = rng.normal(0, 0.5, (2, 4))
            s_hat = rng.normal(0, 0.005, 4)
            e_n, de_n = np.empty((2, 4))
            adaptive_inputs(
                q, qd, q_d, qd_d, s_hat, law._e_scale, law._de_scale, symmetric, sign, e_n, de_n
            )
            want_e, want_de = law.fuzzy_inputs(q_d - (q - s_hat), qd_d - qd)
            assert_array_equal(e_n, want_e)
            assert_array_equal(de_n, want_de)
            raw = law.fuzzy.evaluate(e_n, de_n)
            gain = 0.095
            out = np.empty((3, 4))
            adaptive_filter(raw, filtered, False, gain, 0.1, 2.0, law.reference, *out)
            want_filtered = filtered + gain * (raw - filtered)
            assert_array_equal(out[0], want_filtered)
            assert_array_equal(out[1], np.clip(want_filtered, 0.1, 2.0))
            assert_array_equal(out[2], np.clip(want_filtered, 0.1, 2.0) / law.reference)
            filtered = out[0].copy()


def test_the_flc_and_its_compensated_step_are_one_kernel(nominal) -> None:  # type: ignore[no-untyped-def]
    """`step` is `compensated_step` with no fault: the same wanted torque, bit for bit."""
    cfg = default_flc_config(nominal.max_torque)
    a = FeedbackLinearizationController(cfg, nominal)
    b = FeedbackLinearizationController(cfg, nominal)
    q_d = HOME + np.array([2e-4, 0.02, 0.02, 0.02])
    for _ in range(20):
        tau = a.step(HOME, np.zeros(4), q_d, np.zeros(4), np.zeros(4), 0.002)
        wanted, command, _ = b.compensated_step(
            HOME, np.zeros(4), q_d, np.zeros(4), np.zeros(4), 0.002, np.zeros(4)
        )
        assert_array_equal(tau, wanted)
        assert_array_equal(tau, command)
        assert_array_equal(a.saturated, b.saturated)
