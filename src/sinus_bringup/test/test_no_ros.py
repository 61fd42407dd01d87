"""The batch engine and every core it runs import no rclpy and no message types: in a
fresh interpreter where those cannot be imported, they import and a short run works."""

from __future__ import annotations

import subprocess
import sys
import textwrap

#: What a ROS-free process refuses: rclpy, the message and interface packages, rosidl.
REFUSED = ("rclpy", "rosidl", "rcl_interfaces")

ENGINE_MODULES = (
    "sinus_bringup.engine",
    "sinus_bringup.engine.step",
    "sinus_bringup.engine.nodes",
    "sinus_bringup.engine.batch",
    "sinus_bringup.engine.compare",
    "sinus_bringup.batch",
    "sinus_bringup.analysis.summary",
    "sinus_bringup.analysis.fdi_score",
)
CORE_MODULES = (
    "sinus_fdi_observer.pipeline",
    "sinus_fdi_observer.diagnosis",
    "sinus_fdi_observer.observers",
    "sinus_ftc_controller.controller_core",
    "sinus_ftc_controller.flc",
    "sinus_ftc_controller.oflc",
    "sinus_master_input.console",
    "sinus_master_input.teleop",
    "sinus_master_input.trajectories",
    "sinus_robot_sim.slave",
    "sinus_robot_sim.faults",
    "sinus_robot_sim.dynamics",
    "sinus_robot_sim.kinematics",
    "sinus_common.contract",
    "sinus_common.params",
)

PROGRAM = textwrap.dedent(
    """
    import importlib
    import importlib.abc
    import sys

    REFUSED = {refused!r}

    def refused(name):
        top = name.split(".")[0]
        return top.startswith(REFUSED) or "_msgs" in top

    class Refuse(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if refused(name):
                raise ImportError(f"{{name}} refused: the batch engine must not need ROS")
            return None

    sys.meta_path.insert(0, Refuse())
    for name in {modules!r}:
        importlib.import_module(name)
    from sinus_bringup.engine import batch

    result = batch.run("normal", "flc", duration_s=0.05)
    assert result.summary["steps"] == 25, result.summary["steps"]
    loaded = sorted(name for name in sys.modules if refused(name))
    assert not loaded, loaded
    print("ok", len(result.arrays["stamps"]))
    """
)


def run_refusing(program: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", program], capture_output=True, text=True, timeout=300
    )


def test_the_engine_and_its_cores_run_with_ros_unimportable() -> None:
    program = PROGRAM.format(refused=REFUSED, modules=ENGINE_MODULES + CORE_MODULES)
    done = run_refusing(program)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["ok", "26"]


def test_the_finder_does_refuse_rclpy_and_messages() -> None:
    """The check can fail: a module that imports a refused one does not import."""
    for module in ("rclpy", "sensor_msgs.msg", "rosidl_runtime_py", "rcl_interfaces.msg"):
        program = PROGRAM.format(refused=REFUSED, modules=(module,))
        done = run_refusing(program)
        assert done.returncode != 0, module
        assert "refused: the batch engine must not need ROS" in done.stderr, done.stderr
