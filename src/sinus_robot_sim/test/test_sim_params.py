"""The plant's and bridge's parameter structs, and that the package's cores need no rclpy."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sinus_common.params import ParameterError, from_mapping, names
from sinus_robot_sim.params import BridgeConfig, PlantConfig
from sinus_robot_sim.slave import default_plant_file

#: The package's modules that must import with rclpy unimportable.
CORES = (
    "sinus_robot_sim.params",
    "sinus_robot_sim.stepper",
    "sinus_robot_sim.bridge_core",
    "sinus_robot_sim.bridge_messages",
    "sinus_robot_sim.slave",
    "sinus_robot_sim.faults",
    "sinus_robot_sim.link",
    "sinus_robot_sim.scenario_yaml",
    "sinus_robot_sim.dynamics",
    "sinus_robot_sim.kinematics",
    "sinus_robot_sim.ranges",
)


def test_the_plant_defaults_are_the_nodes() -> None:
    config = PlantConfig()
    assert (config.rate_hz, config.substeps, config.seed, config.perturbation) == (
        500.0,
        10,
        0,
        0.15,
    )
    assert config.initial_position == (0.002, 0.0, 0.05, 0.9)
    assert config.encoder_noise_std == (2.0e-6, 2.0e-4, 2.0e-4, 2.0e-4)
    assert config.torque_noise_std == (1.0e-4, 1.0e-5, 1.0e-5, 1.0e-5)
    assert (config.command_timeout_s, config.lockstep_command_wait_s) == (0.030, 2.0)
    assert (config.lockstep_brake_period_s, config.intruder_poll_s) == (0.01, 0.2)
    assert (config.duration_s, config.backbone_every, config.diagnostics_period_s) == (
        0.0,
        10,
        1.0,
    )
    assert config.plant_file() == default_plant_file()
    assert PlantConfig(params_file="mine.yaml").plant_file() == "mine.yaml"


def test_the_plant_struct_checks_ranges_and_the_joint_count() -> None:
    with pytest.raises(
        ParameterError, match=r"rate_hz: 5\.0 out of range \(expected 10 \.\. 5000\)"
    ):
        from_mapping(PlantConfig, {"rate_hz": 5.0})
    with pytest.raises(
        ParameterError,
        match=r"^plant: initial_position, encoder_noise_std and torque_noise_std need 4 "
        r"values each$",
    ):
        from_mapping(PlantConfig, {"torque_noise_std": [0.0] * 3}, source="plant")
    assert from_mapping(PlantConfig, {"initial_position": [0, 0, 0, 1]}).initial_position == (
        0.0,
        0.0,
        0.0,
        1.0,
    )


def test_the_bridge_defaults_are_the_nodes() -> None:
    config = BridgeConfig()
    assert names(BridgeConfig) == (
        "scenario_file",
        "seed",
        "truth_period_s",
        "params_file",
        "input_clock_tolerance_s",
        "diagnostics_period_s",
        "link_timer_s",
    )
    assert (config.truth_period_s, config.input_clock_tolerance_s) == (0.1, 0.5)
    assert (config.diagnostics_period_s, config.link_timer_s) == (1.0, 0.001)
    with pytest.raises(ParameterError, match=r"link_timer_s: 0\.5 out of range"):
        from_mapping(BridgeConfig, {"link_timer_s": 0.5})


def test_the_cores_import_without_rclpy() -> None:
    script = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'rclpy' or name.startswith('rclpy.'):\n"
        "            raise ImportError(f'{name} blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
        f"for module in {CORES!r}:\n"
        "    __import__(module)\n"
        "assert 'rclpy' not in sys.modules\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr
