"""The seeded slave the plant node and the batch engine share."""

from __future__ import annotations

import numpy as np

from sinus_robot_sim.dynamics import SlavePlant, load_plant_params, perturbed
from sinus_robot_sim.params import PlantConfig
from sinus_robot_sim.plant_noise import SensorNoise
from sinus_robot_sim.slave import (
    DEFAULT_ENCODER_NOISE_STD,
    DEFAULT_INITIAL_POSITION,
    DEFAULT_TORQUE_NOISE_STD,
    default_plant_path,
    seeded_slave,
    seeded_slave_from,
    step_period_ns,
)


def test_one_seed_spawns_the_parameter_and_the_noise_streams() -> None:
    nominal = load_plant_params(default_plant_path())
    plant, noise = seeded_slave(nominal, 11)
    param_seq, noise_seq = np.random.SeedSequence(11).spawn(2)
    true = perturbed(nominal, np.random.default_rng(param_seq), 0.15)
    twin = SlavePlant(true, np.array(DEFAULT_INITIAL_POSITION), substeps=10)
    twin_noise = SensorNoise(
        np.random.default_rng(noise_seq),
        np.array(DEFAULT_ENCODER_NOISE_STD),
        np.array(DEFAULT_TORQUE_NOISE_STD),
    )
    tau = np.array([1e-4, -2e-5, 3e-5, 1e-5])
    for _ in range(3):
        for a, b in zip(
            noise.measure(plant.q, plant.qd, tau),
            twin_noise.measure(twin.q, twin.qd, tau),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
        plant.step(tau, 0.002)
        twin.step(tau, 0.002)
    other, _ = seeded_slave(nominal, 12)
    assert other.params.carriage_mass != plant.params.carriage_mass


def test_the_lockstep_period_is_whole_nanoseconds() -> None:
    assert step_period_ns(500.0) == 2_000_000
    assert step_period_ns(300.0) == 3_333_333


def test_the_slave_from_a_plant_config_is_seeded_slave_with_its_fields() -> None:
    nominal = load_plant_params(default_plant_path())
    config = PlantConfig(
        seed=5,
        perturbation=0.1,
        initial_position=(0.001, 0.1, 0.2, 0.3),
        encoder_noise_std=(1e-6, 1e-4, 1e-4, 1e-4),
        torque_noise_std=(2e-4, 2e-5, 2e-5, 2e-5),
        substeps=4,
    )
    plant, noise = seeded_slave_from(config)  # reads the installed plant file
    twin, twin_noise = seeded_slave(
        nominal,
        5,
        perturbation=0.1,
        initial_position=[0.001, 0.1, 0.2, 0.3],
        encoder_noise_std=np.array([1e-6, 1e-4, 1e-4, 1e-4]),
        torque_noise_std=np.array([2e-4, 2e-5, 2e-5, 2e-5]),
        substeps=4,
    )
    assert plant.params.carriage_mass == twin.params.carriage_mass
    tau = np.array([1e-4, -2e-5, 3e-5, 1e-5])
    for _ in range(3):  # the same steps (substeps and all) and the same noise, bit for bit
        plant.step(tau, 0.002)
        twin.step(tau, 0.002)
        for a, b in zip(
            noise.measure(plant.q, plant.qd, tau),
            twin_noise.measure(twin.q, twin.qd, tau),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
    other, _ = seeded_slave_from(config, nominal)
    np.testing.assert_array_equal(other.q, np.array(config.initial_position))
