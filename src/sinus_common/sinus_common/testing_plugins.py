"""Plug-ins for tests: bad observers and control laws, and a fake installed distribution
that registers them (no pip, no rclpy).

`install_fake_plugins(directory)` writes ``sinus_test_plugins-0.0.dist-info`` into
`directory` with entry points naming the classes below (and one that names a module that
does not exist); with `directory` on sys.path (or PYTHONPATH, for the nodes' processes)
importlib.metadata finds them as it finds any installed package's. Each class misbehaves
in one way the plug-in checks must catch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from sinus_common.params import param

OBSERVER_GROUP = "sinus_fdi_observer.observers"
LAW_GROUP = "sinus_ftc_controller.laws"
_HERE = "sinus_common.testing_plugins"

#: name -> class of each observer plug-in registered by `install_fake_plugins`.
OBSERVERS = {
    "test_zero": "ZeroObserver",  # well behaved: estimates nothing
    "test_raises": "RaisingObserver",  # raises while built
    "test_shape": "WrongShapeObserver",  # three joints
    "test_nan": "NanObserver",  # NaN from the first step
    "test_late_nan": "LateNanObserver",  # NaN after `fail_after_steps`
    "test_missing": None,  # names a module that does not exist
}
LAWS = {
    "test_hold": "HoldLaw",  # well behaved: zero torque
    "test_law_raises": "RaisingLaw",
    "test_law_shape": "WrongShapeLaw",
    "test_law_nan": "NanLaw",
    "test_law_late": "LateFailingLaw",  # raises after `fail_after_steps`
    "test_law_missing": None,
}


def install_fake_plugins(directory: Path) -> Path:
    """Register every plug-in above from a dist-info in `directory`; returns it."""
    dist = directory / "sinus_test_plugins-0.0.dist-info"
    dist.mkdir(parents=True, exist_ok=True)
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: sinus-test-plugins\nVersion: 0.0\n"
    )
    lines = []
    for group, table in ((OBSERVER_GROUP, OBSERVERS), (LAW_GROUP, LAWS)):
        lines.append(f"[{group}]")
        for name, cls in table.items():
            target = f"{_HERE}:{cls}" if cls else "sinus_no_such_module.plugins:Thing"
            lines.append(f"{name} = {target}")
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return directory


@dataclass
class Output:
    residual: Any
    position: Any
    velocity: Any
    fault: Any


@dataclass(frozen=True)
class FailParams:
    fail_after_steps: int = param(
        100, "Steps before the plug-in starts to misbehave.", low=0, high=10**9
    )
    gain: float = param(1.0, "A gain with a range, to be refused out of it [-].", low=0.0, high=2.0)


class ZeroObserver:
    """Estimates no fault: its position is the reading."""

    settings: ClassVar[dict[str, list[float]]] = {
        key: [1e-3] * 4
        for key in (
            "encoder_std",
            "model_std",
            "fault_rate",
            "position_threshold",
            "sensor_threshold",
            "fault_threshold",
        )
    }

    def __init__(self, context: Any, params: Any) -> None:
        self.fault = [0.0] * 4

    def start(self, y0: Any, v0: Any, u0: Any) -> None:
        pass

    def step(self, y: Any, v: Any, u: Any, torque_z: Any, torque_raw_z: Any = None) -> Output:
        zeros = [0.0] * 4
        return Output(zeros, list(y), list(v), zeros)


class RaisingObserver(ZeroObserver):
    def __init__(self, context: Any, params: Any) -> None:
        raise RuntimeError("the observer\ncannot be made")


class WrongShapeObserver(ZeroObserver):
    def step(self, y: Any, v: Any, u: Any, torque_z: Any, torque_raw_z: Any = None) -> Output:
        return Output([0.0] * 3, list(y), list(v), [0.0] * 4)


class NanObserver(ZeroObserver):
    def step(self, y: Any, v: Any, u: Any, torque_z: Any, torque_raw_z: Any = None) -> Output:
        return Output([0.0] * 4, list(y), list(v), [math.nan] * 4)


class LateNanObserver(ZeroObserver):
    Params = FailParams

    def __init__(self, context: Any, params: FailParams) -> None:
        super().__init__(context, params)
        self.left = params.fail_after_steps

    def step(self, y: Any, v: Any, u: Any, torque_z: Any, torque_raw_z: Any = None) -> Output:
        self.left -= 1
        fault = [math.nan] * 4 if self.left < 0 else [0.0] * 4
        return Output([0.0] * 4, list(y), list(v), fault)


class HoldLaw:
    """Zero torque, whatever the state."""

    def __init__(self, context: Any, params: Any) -> None:
        self.saturated = [False] * 4

    def step(self, q: Any, qd: Any, q_d: Any, qd_d: Any, qdd_d: Any, dt: float) -> Any:
        return [0.0] * 4


class RaisingLaw(HoldLaw):
    def __init__(self, context: Any, params: Any) -> None:
        raise ValueError("no gains")


class WrongShapeLaw(HoldLaw):
    def step(self, q: Any, qd: Any, q_d: Any, qd_d: Any, qdd_d: Any, dt: float) -> Any:
        return [[0.0] * 4]


class NanLaw(HoldLaw):
    def step(self, q: Any, qd: Any, q_d: Any, qd_d: Any, qdd_d: Any, dt: float) -> Any:
        return [math.inf, 0.0, 0.0, 0.0]


class LateFailingLaw(HoldLaw):
    Params = FailParams

    def __init__(self, context: Any, params: FailParams) -> None:
        super().__init__(context, params)
        self.left = params.fail_after_steps

    def step(self, q: Any, qd: Any, q_d: Any, qd_d: Any, qdd_d: Any, dt: float) -> Any:
        self.left -= 1
        if self.left < 0:
            raise ZeroDivisionError("division by zero in the law")
        return [0.0] * 4
