"""The controller's parameter struct (params.py) and the core built from it, without ROS."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from sinus_common.params import ParameterError, from_mapping, names
from sinus_ftc_controller.controller_core import ControllerCore, build_controller, build_law
from sinus_ftc_controller.params import ControllerConfig
from sinus_robot_sim.dynamics import load_plant_params

PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"
DT_NS = 2_000_000
HOME = np.array([0.002, 0.0, 0.05, 0.9])

#: The node's parameters and defaults as it declared them before the struct.
NODE_DEFAULTS: dict[str, Any] = {
    "controller": "flc",
    "kp": (3000.0,) * 4,
    "kd": (160.0,) * 4,
    "ki": (20000.0,) * 4,
    "integral_limit": (0.002, 0.02, 0.02, 0.02),
    "estimate_timeout_s": 0.05,
    "lockstep_estimate_wait_s": 1.0,
    "fuzzy_inputs": "symmetric",
    "fuzzy_error_full_scale": (1.0e-3, 0.05, 0.05, 0.05),
    "fuzzy_change_full_scale": (0.05, 2.5, 2.5, 2.5),
    "alpha_reference": 0.0,
    "alpha_smoothing_s": 0.02,
    "params_file": "",
    "diagnostics_every": 500,
    "realtime_diagnostics_gap_s": 0.05,
    "setpoint_timeout_s": 0.030,
    "state_timeout_periods": 3,
    "rate_hz": 500.0,
    "intruder_poll_s": 0.2,
    "lockstep_setpoint_wait_s": 1.0,
    "lockstep_state_wait_s": 3.0,
    "recover_s": 0.3,
    "recover_velocity": (0.05, 4.0, 5.0, 3.0),
    "link_age_warn_s": 0.02,
    "link_clean_s": 0.5,
    "duration_s": 0.0,
    "dither_nm": (0.0,) * 4,
    "seed": 0,
    "dither_hold_steps": 5,
    "input_clock_tolerance_s": 0.5,
}


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


def test_the_struct_has_the_nodes_parameters_and_defaults() -> None:
    assert names(ControllerConfig) == tuple(NODE_DEFAULTS)
    config = ControllerConfig()
    for name, value in NODE_DEFAULTS.items():
        got = getattr(config, name)
        assert got == value and type(got) is type(value), name
    assert not config.uses_estimates
    assert from_mapping(ControllerConfig, {"controller": "adaptive"}).uses_estimates


def test_the_way_back_is_at_the_consoles_velocity_limit() -> None:
    from sinus_master_input.console import DEFAULT_VELOCITY_LIMIT

    assert ControllerConfig().recover_velocity == DEFAULT_VELOCITY_LIMIT


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"controller": "pid"}, "parameter controller: 'pid' is not one of flc, oflc, adaptive"),
        ({"fuzzy_inputs": "odd"}, "parameter fuzzy_inputs: 'odd' is not one of symmetric"),
        ({"dither_nm": [0.0, -1e-4, 0.0, 0.0]}, "dither_nm: expected four non-negative"),
        ({"dither_nm": [0.0, 0.0]}, "dither_nm: expected four non-negative"),
        ({"recover_velocity": [0.05, 0.0, 5.0, 3.0]}, "recover_velocity: expected positive"),
        ({"recover_velocity": [0.05, 4.0]}, "recover_velocity: expected four values"),
        ({"estimate_timeout_s": 0.0}, "estimate_timeout_s: 0.0 out of range"),
        ({"seed": -1}, "seed: -1 out of range"),
        ({"kp": 3000.0}, "kp: expected an array"),
        ({"gain": 1.0}, "no parameter gain"),
    ],
)
def test_bad_values_are_named(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        from_mapping(ControllerConfig, changes, source="controller")


@pytest.mark.parametrize("kind", ["flc", "oflc", "adaptive"])
def test_the_core_built_from_the_struct_is_the_nodes_bit_for_bit(nominal, kind: str) -> None:  # type: ignore[no-untyped-def]
    dither = [1.6e-4, 8.0e-5, 4.0e-5, 4.0e-5]
    config = from_mapping(ControllerConfig, {"controller": kind, "seed": 7, "dither_nm": dither})
    core = build_controller(config, nominal)
    # what the node built from its declared parameters before the struct
    twin = ControllerCore(build_law(kind, nominal), nominal.max_torque, dither_nm=dither, seed=7)
    rng = np.random.default_rng(3)
    for k in range(40):
        q = HOME + rng.normal(0, 1e-3, 4)
        qd = rng.normal(0, 1e-2, 4)
        q_d = HOME + 0.01 * np.sin(0.1 * k)
        qd_d = np.full(4, 0.1 * np.cos(0.1 * k))
        est = None if kind == "flc" or k % 7 == 3 else (rng.normal(0, 1e-4, 4), np.zeros(4))
        got = core.command(k * DT_NS, q, qd, q_d, qd_d, est)
        want = twin.command(k * DT_NS, q, qd, q_d, qd_d, est)
        assert_array_equal(got, want, err_msg=str(k))
        assert_array_equal(core.gain_scale, twin.gain_scale)
