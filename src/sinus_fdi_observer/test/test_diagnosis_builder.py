"""The diagnosis node's objects built from its parameter struct, as the node builds them."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from sinus_common import contract
from sinus_fdi_observer.builder import build_diagnosis_core, input_gates, nominal_plant
from sinus_fdi_observer.model import default_model_path
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.pipeline import build_core
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.ranges import input_range
from sinus_robot_sim.slave import default_plant_file


def test_empty_file_parameters_are_the_installed_files() -> None:
    config = DiagnosisNodeConfig(observer="gmo")
    nominal = nominal_plant(config)
    expected = load_plant_params(default_plant_file())
    np.testing.assert_array_equal(nominal.torque_limit, expected.torque_limit)
    built = build_diagnosis_core(config, nominal)
    reference = build_core("gmo", default_settings_path(), default_model_path(), nominal)
    q, v = np.array([0.02, 0.3, 1.2, 0.5]), np.array([0.004, -0.1, 0.2, 0.05])
    tau, u = np.array([1e-3, -4e-4, 3e-4, 5e-5]), np.array([1e-3, -5e-4, 2e-4, 1e-4])
    for k in range(5):
        a = built.step(k * 2_000_000, q + 1e-4 * k, v, tau, u)
        b = reference.step(k * 2_000_000, q + 1e-4 * k, v, tau, u)
        np.testing.assert_array_equal(a.residual_torque, b.residual_torque)
        np.testing.assert_array_equal(a.actuator_fault, b.actuator_fault)


def test_the_gates_hold_the_physical_range_and_the_clock_tolerance() -> None:
    config = DiagnosisNodeConfig(input_clock_tolerance_s=0.25)
    nominal = nominal_plant(config)
    gates = input_gates(config, nominal)
    assert list(gates) == [contract.MEASURED_JS.name, contract.SERVO_JF.name]
    measured, command = gates.values()
    assert measured.channels == ("position", "velocity", "effort")
    assert command.channels == ("effort",)
    assert measured.clock_tolerance_ns == command.clock_tolerance_ns == 250_000_000
    assert measured.physical is not None
    np.testing.assert_array_equal(measured.physical.effort_max, input_range(nominal).effort_max)


CORES = ("sinus_fdi_observer.params", "sinus_fdi_observer.status", "sinus_fdi_observer.builder")


def test_the_struct_status_and_builder_modules_import_no_rclpy() -> None:
    code = f"import sys, {', '.join(CORES)}; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
