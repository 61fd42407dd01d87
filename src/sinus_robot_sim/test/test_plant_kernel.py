"""The compiled plant step (plant_kernel) against the numpy RK4 it replaced.

`reference_step` is SlavePlant.step as it was in numpy: the model terms from
dynamics._eq3_terms and _force_coefficients, np.linalg.solve, numpy vector arithmetic.
The kernel evaluates the same formulas in the same order; it may differ from numpy in
the 4x4 solve (elimination without pivoting against LAPACK's LU), in matrix-vector sums
and in tanh, by a few units in the last place. Measured over the two comparison tests
(22,400 values, 1 or 10 substeps): 97 % bit-identical; the largest deviation 1.2e-19
absolute among values below 1e-6, and beyond atol = 1e-15 no value deviates by more
than 3.4e-16 of itself, so rtol = 1e-12 leaves a margin of ~3000.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sinus_common.joints import JointLimits
from sinus_robot_sim import dynamics as dyn
from sinus_robot_sim import plant_kernel

PLANT_YAML = Path(__file__).resolve().parents[1] / "config" / "plant.yaml"
DT = 0.002  # the lock-step period [s]
#: Per step, |kernel - reference| <= ATOL + RTOL |reference|, element by element.
RTOL, ATOL = 1e-12, 1e-15

FloatArray = np.ndarray


@pytest.fixture(scope="module")
def plants() -> list[dyn.PlantParams]:
    """The nominal plant and three perturbed ones (as the simulation runs them)."""
    nominal = dyn.load_plant_params(PLANT_YAML)
    rng = np.random.default_rng(20261218)
    return [nominal] + [dyn.perturbed(nominal, rng, 0.15) for _ in range(3)]


def reference_step(
    p: dyn.PlantParams,
    q: FloatArray,
    qd: FloatArray,
    tau: FloatArray,
    dt: float,
    delta: FloatArray | None = None,
    *,
    brake: bool = False,
    substeps: int = 10,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(q, qd, applied torque) after one step: SlavePlant.step's numpy RK4."""

    def qdd(qv: FloatArray, qdv: FloatArray) -> FloatArray:
        force = dyn._force_coefficients(float(qv[2]), p) @ applied
        if delta is not None:
            force = force - delta
        inertia, velocity, gravity = dyn._eq3_terms(qv, qdv, p)
        return np.linalg.solve(inertia, force - velocity - gravity)

    applied = np.zeros(4) if brake else np.clip(tau, -p.torque_limit, p.torque_limit)
    h = dt / substeps
    half, sixth = 0.5 * h, h / 6.0
    lower, upper = p.limits.lower, p.limits.upper
    for _ in range(substeps):
        if brake:
            inertia, velocity, gravity = dyn._eq3_terms(q, qd, p)
            damped = inertia + h * np.diag(p.brake_damping)
            forces = velocity + gravity + (np.zeros(4) if delta is None else delta)
            qd = np.linalg.solve(damped, inertia @ qd - h * forces)
            q = q + h * qd
        else:
            k1q, k1v = qd, qdd(q, qd)
            q2, v2 = q + half * k1q, qd + half * k1v
            k2q, k2v = v2, qdd(q2, v2)
            q3, v3 = q + half * k2q, qd + half * k2v
            k3q, k3v = v3, qdd(q3, v3)
            q4, v4 = q + h * k3q, qd + h * k3v
            k4q, k4v = v4, qdd(q4, v4)
            q = q + sixth * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
            qd = qd + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        below, above = q < lower, q > upper
        q = np.clip(q, lower, upper)
        qd = np.where(below, np.maximum(qd, 0.0), np.where(above, np.minimum(qd, 0.0), qd))
    return q, qd, applied


def assert_step_matches(
    plant: dyn.SlavePlant,
    tau: FloatArray,
    delta: FloatArray | None,
    brake: bool,
    substeps: int = 10,
) -> tuple[FloatArray, FloatArray]:
    """Step `plant` and the reference from the plant's state; assert they agree."""
    q, qd = plant.q, plant.qd
    want_q, want_qd, want_applied = reference_step(
        plant.params, q, qd, tau, DT, delta, brake=brake, substeps=substeps
    )
    plant.step(tau, DT, delta, brake=brake)
    assert_allclose(plant.q, want_q, rtol=RTOL, atol=ATOL)
    assert_allclose(plant.qd, want_qd, rtol=RTOL, atol=ATOL)
    assert_array_equal(plant.applied_torque, want_applied)  # clipping is exact
    return want_q, want_qd


def random_state(p: dyn.PlantParams, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """A state anywhere in the joint range, a third of them on a stop, moving fast."""
    lower, upper = p.limits.lower, p.limits.upper
    q = rng.uniform(lower, upper)
    on_stop = rng.random(4) < 1 / 3
    q[on_stop] = np.where(rng.random(4) < 0.5, lower, upper)[on_stop]
    qd = rng.normal(0.0, [0.02, 2.0, 2.0, 2.0])
    return q, qd


def test_one_step_from_random_states_matches_numpy(plants: list[dyn.PlantParams]) -> None:
    rng = np.random.default_rng(7)
    stops = braked = with_delta = 0
    for p in plants:
        for _ in range(150):
            q, qd = random_state(p, rng)
            tau = rng.uniform(-1.5, 1.5, 4) * p.torque_limit  # some clipped
            delta = rng.normal(0.0, [0.3, 0.01, 0.01, 0.001]) if rng.random() < 0.5 else None
            brake = bool(rng.random() < 0.25)
            substeps = int(rng.choice([1, 4, 10]))
            plant = dyn.SlavePlant(p, q, qd0=qd, substeps=substeps)
            want_q, _ = assert_step_matches(plant, tau, delta, brake, substeps)
            stops += bool(np.any((want_q == p.limits.lower) | (want_q == p.limits.upper)))
            braked += brake
            with_delta += delta is not None
    # The draws cover what they are meant to: stops, brake, delta (not a vacuous pass).
    assert stops > 100 and braked > 100 and with_delta > 200


def test_trajectories_through_the_joint_stops_match_numpy_step_by_step(
    plants: list[dyn.PlantParams],
) -> None:
    rng = np.random.default_rng(11)
    for p in plants:
        plant = dyn.SlavePlant(p, [0.02, 0.0, 2.0, 0.5])
        at_stop = 0
        signs = np.ones(4)
        for k in range(400):
            # Full torque, its signs redrawn every 40 ms: every joint runs into its stops
            # and is pulled off them; braked for 20 ms every 0.2 s; a delta half the time.
            if k % 20 == 0:
                signs = np.where(rng.random(4) < 0.5, -1.0, 1.0)
            tau = signs * p.torque_limit * rng.uniform(0.5, 1.2, 4)
            delta = rng.normal(0.0, [0.3, 0.01, 0.01, 0.001]) if (k // 50) % 2 else None
            want_q, _ = assert_step_matches(plant, tau, delta, brake=k % 100 >= 90)
            at_stop += bool(np.any((want_q == p.limits.lower) | (want_q == p.limits.upper)))
        assert at_stop > 100  # the joints did sit on their stops


def test_no_delta_is_a_zero_delta_bit_for_bit(plants: list[dyn.PlantParams]) -> None:
    p = plants[1]
    a = dyn.SlavePlant(p, [0.02, 0.3, 2.0, 0.5], qd0=[0.002, 0.8, -0.5, 0.3])
    b = dyn.SlavePlant(p, [0.02, 0.3, 2.0, 0.5], qd0=[0.002, 0.8, -0.5, 0.3])
    tau = np.array([2e-3, -1e-4, 3e-4, 1e-5])
    for brake in (False, True):
        for _ in range(20):
            a.step(tau, DT, brake=brake)
            b.step(tau, DT, np.zeros(4), brake=brake)
            assert_array_equal(a.q, b.q)
            assert_array_equal(a.qd, b.qd)


def test_read_only_and_strided_inputs_give_the_same_step(plants: list[dyn.PlantParams]) -> None:
    p = plants[0]
    tau = np.array([2e-3, -1e-4, 3e-4, 1e-5])
    delta = np.array([0.01, 0.0, 0.001, 0.0])
    frozen_tau, frozen_delta = tau.copy(), delta.copy()
    frozen_tau.flags.writeable = frozen_delta.flags.writeable = False
    strided = np.empty(8)
    strided[::2] = tau
    plants_ = [dyn.SlavePlant(p, [0.02, 0.3, 2.0, 0.5]) for _ in range(3)]
    plants_[0].step(tau, DT, delta)
    plants_[1].step(frozen_tau, DT, frozen_delta)
    plants_[2].step(strided[::2], DT, list(delta))
    for other in plants_[1:]:
        assert_array_equal(other.q, plants_[0].q)
        assert_array_equal(other.qd, plants_[0].qd)


def test_a_refused_step_leaves_the_plant_as_it_was(plants: list[dyn.PlantParams]) -> None:
    plant = dyn.SlavePlant(plants[0], [0.02, 0.3, 2.0, 0.5], qd0=[0.002, 0.8, -0.5, 0.3])
    plant.step(np.full(4, 1e-3), DT)
    before = (plant.q, plant.qd, plant.applied_torque, plant.t)
    with pytest.raises(ValueError, match="tau must be finite"):
        plant.step([0.0, 0.0, np.inf, 0.0], DT, [np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="delta must be finite"):
        plant.step(np.zeros(4), DT, [0.0, 0.0, 0.0, np.nan])
    with pytest.raises(ValueError, match="dt must be positive"):
        plant.step(np.zeros(4), np.nan, [0.0, 0.0, 0.0, np.nan])
    with pytest.raises(ValueError, match=r"delta must have shape \(4,\)"):
        plant.step(np.zeros(4), DT, np.zeros(3))
    after = (plant.q, plant.qd, plant.applied_torque, plant.t)
    for was, now in zip(before, after, strict=True):
        assert_array_equal(now, was)


def test_the_packed_parameters_are_the_plants(plants: list[dyn.PlantParams]) -> None:
    p = dataclasses.replace(plants[2], limits=JointLimits(np.full(4, -2.0), np.full(4, 2.0)))
    packed = plant_kernel.pack_plant(p)
    assert packed.shape == (plant_kernel.PACKED_SIZE,) and not packed.flags.writeable
    assert_array_equal(packed[:16], p.constant_inertia.ravel())
    assert_array_equal(packed[16:32], p.transmission.T.ravel())
    assert_array_equal(packed[56:64], np.concatenate([p.limits.lower, p.limits.upper]))
    assert packed[plant_kernel._P_BENDING_STIFFNESS] == p.backbone_bending_stiffness


def test_compiled_model_terms_are_dynamics_terms(plants: list[dyn.PlantParams]) -> None:
    """dynamics.ModelTerms (plant_kernel.model_terms) gives dynamics_terms' (I, N, G, F_c):
    I, G and F_c bit for bit (the same elementwise formulas, exp and sin/cos of libm);
    N within the kernel's tolerance (numpy's tanh may differ from libm's in the last
    bit), at straight and bent states, slow and fast, on every plant."""
    rng = np.random.default_rng(7)
    for p in plants:
        terms = dyn.ModelTerms(p)
        lower, upper = p.limits.lower, p.limits.upper
        for k in range(200):
            q = rng.uniform(lower, upper)
            if k % 4 == 0:
                q[2] = rng.uniform(-0.04, 0.04)  # the arc functions' series branch
            qd = rng.normal(0.0, 0.5, 4) * (10.0 if k % 2 else 0.01)
            want = dyn.dynamics_terms(q, qd, p)
            got = terms(q, qd)
            for name, w, g in zip(("I", "N", "G", "F_c"), want, got, strict=True):
                assert g.shape == w.shape, name
                if name == "N":
                    assert_allclose(g, w, rtol=RTOL, atol=ATOL, err_msg=name)
                else:
                    assert_array_equal(g, w, err_msg=name)


def test_compiled_model_terms_check_their_state(plants: list[dyn.PlantParams]) -> None:
    terms = dyn.ModelTerms(plants[0])
    with pytest.raises(ValueError, match="q must be finite"):
        terms([0.0, float("nan"), 0.0, 0.0], np.zeros(4))
    with pytest.raises(ValueError, match=r"qd must have shape \(4,\)"):
        terms(np.zeros(4), np.zeros(3))
