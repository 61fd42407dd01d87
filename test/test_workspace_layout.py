"""The workspace as colcon and ros2 run see it."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

WORKSPACE = Path(__file__).resolve().parents[1]
PACKAGES = (
    "sinus_robot_sim",
    "sinus_master_input",
    "sinus_fdi_observer",
    "sinus_ftc_controller",
    "sinus_bringup",
)
EXECUTABLES = {
    "sinus_robot_sim": ("plant_node", "bridge_node"),
    "sinus_master_input": ("master_node",),
    "sinus_fdi_observer": ("diagnosis_node", "identify"),
    "sinus_ftc_controller": ("controller_node",),
    "sinus_bringup": ("recorder", "scenario", "demo"),
}


def test_colcon_sees_every_package_as_ament_python() -> None:
    out = subprocess.run(
        ["colcon", "list"], cwd=WORKSPACE, capture_output=True, text=True, check=True
    ).stdout
    for package in PACKAGES:
        assert f"{package}\tsrc/{package}\t(ros.ament_python)" in out


@pytest.mark.parametrize("package", PACKAGES)
def test_executables_where_ros2_run_looks(package: str) -> None:
    prefix = WORKSPACE / "install" / package
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).exists()
    for exe in EXECUTABLES[package]:
        assert os.access(prefix / "lib" / package / exe, os.X_OK), exe
