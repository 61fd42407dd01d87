from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from sinus_ftc_controller.flc import FeedbackLinearizationController, FlcConfig
from sinus_robot_sim.dynamics import (
    SlavePlant,
    force_coefficients,
    gravity_elastic,
    inertia_matrix,
    load_plant_params,
    velocity_forces,
)

PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


def config(nominal, **changes):  # type: ignore[no-untyped-def]
    base = {
        "kp": np.full(4, 900.0),
        "kd": np.full(4, 60.0),
        "ki": np.zeros(4),
        "torque_limit": np.asarray(nominal.max_torque),
    }
    base.update(changes)
    return FlcConfig(**base)


def test_on_the_trajectory_it_is_exact_inverse_dynamics(nominal) -> None:  # type: ignore[no-untyped-def]
    law = FeedbackLinearizationController(config(nominal), nominal)
    q = np.array([0.01, 0.4, 1.2, 0.5])
    qd = np.array([0.002, 0.1, -0.2, 0.05])
    qdd = np.array([0.01, 0.5, -0.3, 0.2])
    tau = law.step(q, qd, q, qd, qdd, 0.002)
    expected = np.linalg.solve(
        force_coefficients(q, nominal),
        inertia_matrix(q, nominal) @ qdd
        + velocity_forces(q, qd, nominal)
        + gravity_elastic(q, nominal),
    )
    assert_allclose(tau, expected, rtol=1e-12)


def test_error_adds_the_pd_correction_through_the_inertia(nominal) -> None:  # type: ignore[no-untyped-def]
    law = FeedbackLinearizationController(config(nominal), nominal)
    q = np.array([0.01, 0.0, 0.5, 0.5])
    zero = np.zeros(4)
    e = np.array([1e-4, 0.0, 0.01, 0.0])
    tau = law.step(q, zero, q + e, zero, zero, 0.002)
    at_rest = np.linalg.solve(force_coefficients(q, nominal), gravity_elastic(q, nominal))
    correction = np.linalg.solve(
        force_coefficients(q, nominal), inertia_matrix(q, nominal) @ (900.0 * e)
    )
    assert_allclose(tau - at_rest, correction, rtol=1e-9)


def test_torque_saturates_per_actuator_and_freezes_the_integral(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = config(nominal, kp=np.full(4, 1.0e5), ki=np.full(4, 1000.0))
    law = FeedbackLinearizationController(cfg, nominal)
    q = np.array([0.01, 0.0, 0.5, 0.5])
    far = q + np.array([0.0, 3.0, 0.0, 0.0])  # 3 rad of rotation error
    for _ in range(50):
        tau = law.step(q, np.zeros(4), far, np.zeros(4), np.zeros(4), 0.002)
    assert tau[1] == pytest.approx(cfg.torque_limit[1])
    assert law.saturated[1]
    assert np.all(np.abs(tau) <= cfg.torque_limit)
    # conditional integration: the first step (integral 0) adds e*dt = 3 rad * 2 ms, then
    # the saturated joint stops integrating for the other 49 steps
    assert law._integral[1] == pytest.approx(3.0 * 0.002)


def test_closed_loop_tracks_a_perturbed_plant(nominal) -> None:  # type: ignore[no-untyped-def]
    from sinus_robot_sim.dynamics import perturbed

    true = perturbed(nominal, np.random.default_rng(3), 0.15)
    q0 = np.array([0.01, 0.0, 0.5, 0.5])
    plant = SlavePlant(true, q0)
    law = FeedbackLinearizationController(FlcConfig.from_poles(8.0, nominal.max_torque), nominal)
    step = np.array([0.002, 0.2, 0.2, 0.1])
    target = q0 + step
    for _ in range(1500):  # 3 s at 500 Hz, a step held
        tau = law.step(plant.q, plant.qd, target, np.zeros(4), np.zeros(4), 0.002)
        plant.step(tau, 0.002)
    # The true plant's friction and stiffness differ from the model by up to 15 %; the
    # integral removes most of the step, friction mismatch leaves a slow residual hunt.
    assert np.all(np.abs(plant.q - target) < 0.05 * step)


@pytest.mark.parametrize("field", ["kp", "kd", "ki", "torque_limit"])
def test_bad_gains_are_named(nominal, field: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=f"FLC config: {field}"):
        config(nominal, **{field: np.array([1.0, -1.0, 1.0, 1.0])})
    with pytest.raises(ValueError, match=f"FLC config: {field}"):
        config(nominal, **{field: np.array([1.0, 1.0])})
