"""Unit tests of the slave dynamics (paper eq. 3) and the plant integrator."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from sinus_common import joints
from sinus_robot_sim import dynamics as dyn

ConfigError = joints.ConfigError
JointLimits = joints.JointLimits

PLANT_YAML = Path(__file__).resolve().parents[1] / "config" / "plant.yaml"
G = 9.81


@pytest.fixture(scope="module")
def params() -> dyn.PlantParams:
    return dyn.load_plant_params(PLANT_YAML)


def grid() -> list[np.ndarray]:
    """States over the whole joint range (the inertia depends on theta only)."""
    limits = JointLimits()
    points = []
    for theta in np.linspace(0.0, 1.5 * math.pi, 61):
        for phi in (-math.pi, 0.3, math.pi):
            points.append(np.array([limits.upper[0], phi, theta, limits.upper[3]]))
    return points


def frictionless(p: dyn.PlantParams) -> dyn.PlantParams:
    return dataclasses.replace(p, viscous_friction=np.zeros(4), coulomb_friction=np.zeros(4))


# --- parameters -------------------------------------------------------------------------


def test_backbone_stiffness_from_table_1_tube(params: dyn.PlantParams) -> None:
    # I = pi (0.508^4 - 0.305^4) / 64 mm^4 = 2.8443e-3 mm^4 (Table 1 tube)
    area_moment = math.pi * (0.508e-3**4 - 0.305e-3**4) / 64
    assert_allclose(params.backbone_area_moment, 2.8443e-15, rtol=1e-4)
    assert_allclose(params.backbone_bending_stiffness, 50e9 * area_moment / 0.030, rtol=1e-12)


def test_torque_limits_are_finite_and_above_the_controller_saturation(
    params: dyn.PlantParams,
) -> None:
    assert np.all(np.isfinite(params.torque_limit))
    assert np.all(params.max_torque <= params.torque_limit)


def test_load_errors_name_file_and_key(tmp_path: Path) -> None:
    values = yaml.safe_load(PLANT_YAML.read_text())

    def write(changed: dict[str, object]) -> Path:
        path = tmp_path / "plant.yaml"
        path.write_text(yaml.safe_dump(changed))
        return path

    missing = {k: v for k, v in values.items() if k != "gripper_mass"}
    path = write(missing)
    with pytest.raises(ConfigError, match=rf"{path}: gripper_mass: missing key"):
        dyn.load_plant_params(path)
    with pytest.raises(ConfigError, match=r"plant.yaml: gripper_masss: unknown key"):
        dyn.load_plant_params(write({**values, "gripper_masss": 1.0}))
    with pytest.raises(ConfigError, match=r"plant.yaml: carriage_mass: must be positive"):
        dyn.load_plant_params(write({**values, "carriage_mass": -0.3}))
    with pytest.raises(ConfigError, match=r"plant.yaml: module_mass: must be finite"):
        dyn.load_plant_params(write({**values, "module_mass": math.nan}))
    with pytest.raises(ConfigError, match=r"plant.yaml: viscous_friction: must be a list of 4"):
        dyn.load_plant_params(write({**values, "viscous_friction": [1.0, 2.0]}))
    with pytest.raises(ConfigError, match=r"plant.yaml: torque_limit: must be positive"):
        dyn.load_plant_params(write({**values, "torque_limit": [0.02, 0.0, 0.005, 0.005]}))
    with pytest.raises(ConfigError, match=r"plant.yaml: backbone_youngs_modulus: .*write 5.0e\+10"):
        dyn.load_plant_params(write({**values, "backbone_youngs_modulus": "5.0e10"}))
    with pytest.raises(ConfigError, match=r"plant.yaml: max_torque: must not exceed torque_limit"):
        dyn.load_plant_params(write({**values, "max_torque": [1.0, 1.0, 1.0, 1.0]}))
    bad_limits = {**values, "joint_limits": {"lower": [0, 0, 0, 0], "upper": [0, 1, 1, 1]}}
    with pytest.raises(ConfigError, match=r"plant.yaml: joint_limits: lower limits"):
        dyn.load_plant_params(write(bad_limits))
    (tmp_path / "broken.yaml").write_text("carriage_mass: [1,\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: <yaml>: not valid YAML"):
        dyn.load_plant_params(tmp_path / "broken.yaml")


def test_perturbed_is_seeded_and_bounded(params: dyn.PlantParams) -> None:
    fraction = 0.15
    a = dyn.perturbed(params, np.random.default_rng(7), fraction)
    b = dyn.perturbed(params, np.random.default_rng(7), fraction)
    c = dyn.perturbed(params, np.random.default_rng(8), fraction)
    changed = 0
    for f in dataclasses.fields(params):
        if not f.init or f.name == "limits":
            continue
        nominal = np.asarray(getattr(params, f.name))
        assert_allclose(getattr(a, f.name), getattr(b, f.name), rtol=0, atol=0)
        if f.name in dyn.UNPERTURBED_FIELDS:
            assert_allclose(getattr(a, f.name), nominal, rtol=0, atol=0)
            continue
        changed += 1
        assert np.all(np.asarray(getattr(a, f.name)) != np.asarray(getattr(c, f.name)))
        nonzero = nominal != 0.0
        deviation = np.abs(np.asarray(getattr(a, f.name))[nonzero] / nominal[nonzero] - 1.0)
        if f.name == "efficiency":  # capped at 1
            assert np.all(np.asarray(a.efficiency) <= 1.0)
        assert np.all(deviation >= fraction / 2 - 1e-12)
        assert np.all(deviation <= fraction + 1e-12)
    assert changed >= 15
    assert a.limits is params.limits
    with pytest.raises(ValueError, match=r"fraction must be in \[0, 1\)"):
        dyn.perturbed(params, np.random.default_rng(0), 1.5)


# --- the eq. 3 terms ------------------------------------------------------------------------


def test_inertia_is_symmetric_positive_definite_over_the_range(params: dyn.PlantParams) -> None:
    for p in (params, dyn.perturbed(params, np.random.default_rng(3))):
        for q in grid():
            inertia = dyn.inertia_matrix(q, p)
            assert_allclose(inertia, inertia.T, rtol=0, atol=0)
            assert np.linalg.eigvalsh(inertia).min() > 1e-6


def test_straight_module_inertia_by_hand(params: dyn.PlantParams) -> None:
    p = params
    inertia = dyn.inertia_matrix([0.0, 0.0, 0.0, 0.0], p)
    drum3 = p.deflection_gear_ratio / p.deflection_pulley_radius
    drum4 = p.gripper_gear_ratio / p.gripper_pulley_radius
    jm = p.motor_rotor_inertia
    lead = 2 * math.pi / p.lead_screw_lead
    # translation: carriage + module + gripper + rotor through the lead screw
    assert_allclose(
        inertia[0, 0], p.carriage_mass + p.module_mass + p.gripper_mass + jm[0] * lead**2
    )
    # rotation of the straight module: hub + gearhead + deflection cable twist, no offset mass
    assert_allclose(
        inertia[1, 1],
        p.rotation_hub_inertia
        + jm[1] * p.rotation_gear_ratio**2
        + jm[2] * (drum3 * p.rotation_cable_coupling) ** 2,
    )
    assert inertia[0, 1] == 0.0 and inertia[0, 3] == 0.0  # translation decoupled
    # rotation-deflection coupling through the deflection drive
    assert_allclose(
        inertia[1, 2], jm[2] * drum3**2 * p.rotation_cable_coupling * p.deflection_cable_offset
    )
    # deflection-gripper coupling through the gripper cable
    assert_allclose(
        inertia[2, 3], jm[3] * drum4**2 * p.gripper_cable_offset * p.gripper_jaw_pulley_radius
    )
    assert_allclose(
        inertia[3, 3], p.gripper_jaw_inertia + jm[3] * (drum4 * p.gripper_jaw_pulley_radius) ** 2
    )


def test_rotation_inertia_grows_with_bending(params: dyn.PlantParams) -> None:
    def rotation_inertia(theta: float) -> float:
        return float(dyn.inertia_matrix([0.0, 0.0, theta, 0.0], params)[1, 1])

    straight = rotation_inertia(0.0)
    rising = [rotation_inertia(t) for t in np.linspace(0.0, math.pi / 2, 30)]
    assert np.all(np.diff(rising) > 0.0)
    assert all(rotation_inertia(t) > straight for t in np.linspace(0.05, 1.5 * math.pi, 50))
    # hand value at 90 deg: the lumped masses sit y off the axis, the rod is tilted by 90 deg
    half, h = 0.015, 0.005
    y_module = half * (1 - math.cos(math.pi / 4)) / (math.pi / 4)
    y_gripper = 0.030 * 1.0 / (math.pi / 2) + h
    added = (
        params.module_mass * y_module**2
        + params.gripper_mass * y_gripper**2
        + params.gripper_mass * 0.010**2 / 12
    )
    assert_allclose(rotation_inertia(math.pi / 2) - straight, added, rtol=1e-12)


def test_gravity_and_elastic_by_hand(params: dyn.PlantParams) -> None:
    p = params
    q = np.array([0.01, 0.0, math.pi / 2, 0.5])
    y_module = 0.015 * (1 - math.cos(math.pi / 4)) / (math.pi / 4)
    y_gripper = 0.030 / (math.pi / 2) + 0.005
    expected = [
        0.0,
        G * (p.module_mass * y_module + p.gripper_mass * y_gripper),
        p.backbone_bending_stiffness * math.pi / 2,  # sin(phi) = 0: no gravity moment on theta
        p.gripper_spring_stiffness * 0.5,
    ]
    assert_allclose(dyn.gravity_elastic(q, p), expected, rtol=1e-12)
    assert_allclose(dyn.gravity_elastic([0.0, 0.7, 0.0, 0.0], p)[:2], 0.0, atol=1e-18)


def test_gravity_elastic_is_the_gradient_of_the_potential(params: dyn.PlantParams) -> None:
    eps = 1e-6
    for q in ([0.01, 0.7, 0.02, 0.3], [0.02, -2.0, 2.5, 1.0], [0.0, 1.2, 4.6, 0.0]):
        qv = np.asarray(q)
        gradient = [
            (
                dyn.potential_energy(qv + eps * e, params)
                - dyn.potential_energy(qv - eps * e, params)
            )
            / (2 * eps)
            for e in np.eye(4)
        ]
        assert_allclose(dyn.gravity_elastic(qv, params), gradient, rtol=1e-7, atol=1e-12)


def test_force_coefficients_by_hand_and_invertible(params: dyn.PlantParams) -> None:
    p = params
    theta = 2.0
    fc = dyn.force_coefficients([0.0, 0.0, theta, 0.0], p)
    capstan = math.exp(-p.cable_friction_coefficient * theta)
    eta = p.efficiency
    drum3 = p.deflection_gear_ratio / p.deflection_pulley_radius
    drum4 = p.gripper_gear_ratio / p.gripper_pulley_radius
    expected = np.zeros((4, 4))
    expected[0, 0] = 2 * math.pi / p.lead_screw_lead * eta[0]
    expected[1, 1] = p.rotation_gear_ratio * eta[1]
    expected[1, 2] = drum3 * p.rotation_cable_coupling * eta[2] * capstan
    expected[2, 2] = drum3 * p.deflection_cable_offset * eta[2] * capstan
    expected[2, 3] = drum4 * p.gripper_cable_offset * eta[3] * capstan  # gripper tension bends
    expected[3, 3] = drum4 * p.gripper_jaw_pulley_radius * eta[3] * capstan
    assert_allclose(fc, expected, rtol=1e-12)
    for q in grid():
        assert np.linalg.cond(dyn.force_coefficients(q, p)) < 1e6


def test_smooth_coulomb_and_viscous_friction(params: dyn.PlantParams) -> None:
    q = np.array(
        [0.01, 0.0, 0.0, 0.2]
    )  # straight module: the Coriolis terms vanish for qd_theta = 0
    qd = np.array([0.002, -0.3, 0.0, 0.05])
    expected = params.viscous_friction * qd + params.coulomb_friction * np.tanh(
        qd / params.coulomb_velocity_scale
    )
    assert_allclose(dyn.velocity_forces(q, qd, params), expected, rtol=1e-12)
    assert_allclose(dyn.velocity_forces(q, np.zeros(4), params), 0.0, atol=0)


def test_velocity_forces_are_consistent_with_the_inertia(params: dyn.PlantParams) -> None:
    # Without friction, qd^T (N - dI/dt qd / 2) = 0: N is the Christoffel term of I(q).
    p = frictionless(params)
    rng = np.random.default_rng(1)
    for theta in (0.01, 1.0, 2.5, 4.5):
        q = np.array([0.01, 0.2, theta, 0.4])
        qd = rng.normal(size=4) * [0.01, 1.0, 1.0, 1.0]
        eps = 1e-6
        di = (
            dyn.inertia_matrix(q + eps * np.eye(4)[2], p)
            - dyn.inertia_matrix(q - eps * np.eye(4)[2], p)
        ) / (2 * eps)
        assert_allclose(dyn.inertia_derivative(q, p), di, rtol=1e-6, atol=1e-15)
        n = dyn.velocity_forces(q, qd, p)
        assert_allclose(qd @ n, 0.5 * qd[2] * (qd @ di @ qd), rtol=1e-6, atol=1e-15)
        # Lagrange: N = I' qd theta' - e_theta qd^T I' qd / 2
        expected = di @ qd * qd[2]
        expected[2] -= 0.5 * qd @ di @ qd
        assert_allclose(n, expected, rtol=1e-6, atol=1e-14)


def test_joint_acceleration_solves_eq3(params: dyn.PlantParams) -> None:
    q = np.array([0.01, 0.5, 2.0, 0.4])
    qd = np.array([0.003, 0.4, -0.6, 0.2])
    tau = np.array([1e-3, -2e-4, 1.5e-3, 2e-4])
    delta = np.array([0.1, 1e-4, -2e-4, 0.0])
    qdd = dyn.joint_acceleration(q, qd, tau, params, delta)
    inertia, n, g, fc = dyn.dynamics_terms(q, qd, params)
    assert_allclose(inertia @ qdd + n + g + delta, fc @ tau, rtol=1e-10, atol=1e-16)
    x_dot = dyn.state_derivative(0.0, np.concatenate([q, qd]), tau, params)
    assert_allclose(x_dot, np.concatenate([qd, dyn.joint_acceleration(q, qd, tau, params)]))


def test_sinus_access_manoeuvre_is_within_the_controller_saturation(
    params: dyn.PlantParams,
) -> None:
    # Minimum-jerk moves: insert 30 mm, rotate 90 deg and bend to 180 deg in 3 s each,
    # close the gripper from 60 deg in 1 s; inverse dynamics of eq. 3 along the path.
    start = np.array([0.0, 0.0, 0.0, math.pi / 3])
    goal = np.array([0.030, math.pi / 2, math.pi, 0.0])
    duration = np.array([3.0, 3.0, 3.0, 1.0])
    peak = np.zeros(4)
    for t in np.arange(0.0, 3.0, 0.002):
        s = np.clip(t / duration, 0.0, 1.0)
        q = start + (goal - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
        qd = (goal - start) * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        qdd = (goal - start) * (60 * s - 180 * s**2 + 120 * s**3) / duration**2
        inertia, n, g, fc = dyn.dynamics_terms(q, qd, params)
        peak = np.maximum(peak, np.abs(np.linalg.solve(fc, inertia @ qdd + n + g)))
    assert np.all(peak < 0.5 * params.max_torque)


# --- the plant ----------------------------------------------------------------------------


def test_energy_is_conserved_without_friction(params: dyn.PlantParams) -> None:
    # The backbone swings the module through straight, so the stops are moved out of reach:
    # an inelastic stop would (rightly) take energy out.
    wide = JointLimits(np.array([-1.0, -10.0, -10.0, -10.0]), np.array([1.0, 10.0, 10.0, 10.0]))
    p = dataclasses.replace(frictionless(params), limits=wide)
    plant = dyn.SlavePlant(p, [0.02, 0.3, 2.0, 0.5], qd0=[0.002, 0.8, -0.5, 0.3], substeps=10)

    def energy() -> float:
        return dyn.kinetic_energy(plant.q, plant.qd, p) + dyn.potential_energy(plant.q, p)

    start = energy()
    for _ in range(250):  # 0.5 s at 500 Hz, clear of the stops
        plant.step(np.zeros(4), 0.002)
        assert_allclose(energy(), start, rtol=1e-9)
    assert_allclose(plant.t, 0.5, rtol=1e-12)


def test_friction_dissipates_energy(params: dyn.PlantParams) -> None:
    plant = dyn.SlavePlant(params, [0.02, 0.3, 2.0, 0.5], qd0=[0.002, 0.8, -0.5, 0.3])

    def energy() -> float:
        return dyn.kinetic_energy(plant.q, plant.qd, params) + dyn.potential_energy(plant.q, params)

    previous = energy()
    for _ in range(50):
        plant.step(np.zeros(4), 0.002)
        assert energy() < previous
        previous = energy()


def test_static_equilibrium_holds_the_plant_still(params: dyn.PlantParams) -> None:
    q0 = np.array([0.015, 0.8, 4.0, 0.6])
    tau = np.linalg.solve(dyn.force_coefficients(q0, params), dyn.gravity_elastic(q0, params))
    assert np.all(np.abs(tau) < params.torque_limit)
    plant = dyn.SlavePlant(params, q0)
    for _ in range(500):
        plant.step(tau, 0.002)
    assert_allclose(plant.q, q0, atol=1e-12)
    assert_allclose(plant.qd, 0.0, atol=1e-12)


def test_unheld_module_springs_back_straight(params: dyn.PlantParams) -> None:
    plant = dyn.SlavePlant(params, [0.0, 0.0, math.pi, 0.0])
    for _ in range(1500):
        plant.step(np.zeros(4), 0.002)
    assert plant.q[2] < 0.3  # the NiTi backbone straightens it against friction


def test_joint_stops_are_inelastic(params: dyn.PlantParams) -> None:
    limits = params.limits
    plant = dyn.SlavePlant(params, [0.0, 0.0, limits.upper[2], 0.0], qd0=[-0.01, 0.0, 2.0, -1.0])
    push = np.array([-params.torque_limit[0], 0.0, params.torque_limit[2], -params.torque_limit[3]])
    for _ in range(20):
        plant.step(push, 0.002)
        assert plant.q[0] == limits.lower[0] and plant.qd[0] == 0.0
        assert plant.q[2] == limits.upper[2] and plant.qd[2] <= 0.0
        assert plant.q[3] == limits.lower[3] and plant.qd[3] == 0.0
    plant.step(np.zeros(4), 0.002)  # released: the backbone pulls away from the stop
    assert plant.q[2] < limits.upper[2]


def test_torque_is_clipped_and_the_brake_ignores_it(params: dyn.PlantParams) -> None:
    plant = dyn.SlavePlant(params, [0.02, 0.0, 1.0, 0.5], qd0=[0.01, 1.0, 1.0, 1.0])
    plant.step([1.0, -1.0, 1.0, -1.0], 0.002)
    assert_allclose(plant.applied_torque, params.torque_limit * [1, -1, 1, -1])
    for _ in range(10):  # 20 ms braking: ~1 ms time constants
        plant.step([1.0, 1.0, 1.0, 1.0], 0.002, brake=True)
    assert_allclose(plant.applied_torque, 0.0)
    assert np.all(np.abs(plant.qd) < [1e-4, 0.02, 0.02, 0.02])


def test_braked_module_creeps_at_backbone_moment_over_damping(params: dyn.PlantParams) -> None:
    q0 = np.array([0.01, 0.0, 4.6, 0.0])  # phi = 0: no gravity moment on the bending
    plant = dyn.SlavePlant(params, q0, qd0=[0.01, 1.0, 1.0, 1.0])
    for _ in range(500):  # 1 s braked
        plant.step(np.zeros(4), 0.002, brake=True)
    creep = params.backbone_bending_stiffness * 4.6 / params.brake_damping[2]  # rad/s
    assert_allclose(plant.qd[2], -creep, rtol=0.02)
    assert abs(plant.q[2] - q0[2]) < 1.5 * creep * 1.0
    assert abs(plant.q[0] - q0[0]) < 1e-4


def test_delta_acts_like_an_opposing_generalized_force(params: dyn.PlantParams) -> None:
    q0 = np.array([0.02, 0.0, 1.0, 0.5])
    a, b = dyn.SlavePlant(params, q0), dyn.SlavePlant(params, q0)
    delta = np.array([0.05, 0.0, 0.0, 0.0])
    fc = dyn.force_coefficients(q0, params)
    tau_equivalent = np.linalg.solve(fc, -delta)
    a.step(np.zeros(4), 0.002, delta)
    b.step(tau_equivalent, 0.002)
    assert_allclose(a.q, b.q, rtol=1e-12, atol=1e-15)


def test_plant_rejects_bad_inputs(params: dyn.PlantParams) -> None:
    with pytest.raises(ValueError, match=r"q0 .* is outside the joint limits"):
        dyn.SlavePlant(params, [0.1, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"q0 must have shape \(4,\)"):
        dyn.SlavePlant(params, [0.0, 0.0])
    with pytest.raises(ValueError, match="substeps must be a positive integer"):
        dyn.SlavePlant(params, np.zeros(4), substeps=0)
    plant = dyn.SlavePlant(params, np.zeros(4))
    with pytest.raises(ValueError, match=r"tau must have shape \(4,\)"):
        plant.step(np.zeros(3), 0.002)
    with pytest.raises(ValueError, match="tau must be finite"):
        plant.step([0.0, math.nan, 0.0, 0.0], 0.002)
    with pytest.raises(ValueError, match="dt must be positive"):
        plant.step(np.zeros(4), 0.0)
    with pytest.raises(ValueError, match="delta must be finite"):
        plant.step(np.zeros(4), 0.002, [math.inf, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"x must have shape \(8,\)"):
        dyn.state_derivative(0.0, np.zeros(4), np.zeros(4), params)
    q = plant.q
    q[0] = 1.0  # the property is a copy
    assert plant.q[0] == 0.0
