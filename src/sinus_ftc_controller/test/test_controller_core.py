"""What the controller node computes per state (controller_core), without ROS."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from sinus_ftc_controller.controller_core import ControllerCore, build_law
from sinus_ftc_controller.flc import FeedbackLinearizationController
from sinus_ftc_controller.oflc import AdaptiveFuzzyOflc, ObserverBasedFlc, default_flc_config
from sinus_robot_sim.dynamics import load_plant_params

PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"
DT_NS = 2_000_000
HOME = np.array([0.002, 0.0, 0.05, 0.9])
ZERO = np.zeros(4)


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


def test_build_law_gives_each_kind_with_the_node_defaults(nominal) -> None:  # type: ignore[no-untyped-def]
    assert type(build_law("flc", nominal)) is FeedbackLinearizationController
    assert type(build_law("oflc", nominal)) is ObserverBasedFlc
    law = build_law("adaptive", nominal)
    assert isinstance(law, AdaptiveFuzzyOflc)
    assert_array_equal(law.base.kp, default_flc_config(nominal.max_torque).kp)
    with pytest.raises(ValueError, match="controller"):
        build_law("pid", nominal)
    with pytest.raises(ValueError, match="fuzzy_inputs"):
        build_law("adaptive", nominal, fuzzy_inputs="odd")


def test_desired_acceleration_and_dt_come_from_successive_stamps(nominal) -> None:  # type: ignore[no-untyped-def]
    core = ControllerCore(build_law("flc", nominal), nominal.max_torque)
    twin = FeedbackLinearizationController(default_flc_config(nominal.max_torque), nominal)
    qd_d = [np.array([0.0, 0.1, 0.2, 0.0]), np.array([0.001, 0.12, 0.25, 0.01])]
    got0 = core.command(0, HOME, ZERO, HOME, qd_d[0])
    assert_array_equal(got0, twin.step(HOME, ZERO, HOME, qd_d[0], ZERO, 0.0))
    got1 = core.command(DT_NS, HOME, ZERO, HOME, qd_d[1])
    qdd_d = (qd_d[1] - qd_d[0]) / (DT_NS * 1e-9)
    assert_array_equal(got1, twin.step(HOME, ZERO, HOME, qd_d[1], qdd_d, DT_NS * 1e-9))
    assert core.commands == 2 and core.alpha is None


def test_adaptive_without_estimates_is_the_flc_with_the_base_gains(nominal) -> None:  # type: ignore[no-untyped-def]
    core = ControllerCore(build_law("adaptive", nominal), nominal.max_torque)
    q_d = HOME + np.array([2e-4, 0.02, 0.02, 0.02])
    core.command(0, HOME, ZERO, q_d, ZERO, (ZERO, ZERO))
    assert core.alpha is not None and np.all(core.gain_scale > 1.0)
    law = core.law
    assert isinstance(law, AdaptiveFuzzyOflc)
    core.command(DT_NS, HOME, ZERO, q_d, ZERO, None)
    assert_array_equal(core.gain_scale, np.ones(4))
    assert_array_equal(core.alpha, np.full(4, law.reference))


def test_the_dither_is_a_seeded_prbs_held_for_its_steps(nominal) -> None:  # type: ignore[no-untyped-def]
    dither = np.array([1e-4, 5e-5, 2e-5, 2e-5])
    plain = ControllerCore(build_law("flc", nominal), nominal.max_torque)
    core = ControllerCore(
        build_law("flc", nominal), nominal.max_torque, dither_nm=dither, seed=4, dither_hold_steps=3
    )
    rng = np.random.default_rng([4, 0xD17])
    for k in range(7):
        if k % 3 == 0:
            signs = np.where(rng.random(4) < 0.5, -1.0, 1.0)
        want = np.clip(
            plain.command(k * DT_NS, HOME, ZERO, HOME, ZERO) + signs * dither,
            -nominal.max_torque,
            nominal.max_torque,
        )
        assert_array_equal(core.command(k * DT_NS, HOME, ZERO, HOME, ZERO), want)
    with pytest.raises(ValueError, match="dither_nm"):
        ControllerCore(plain.law, nominal.max_torque, dither_nm=[-1.0, 0.0, 0.0, 0.0])
