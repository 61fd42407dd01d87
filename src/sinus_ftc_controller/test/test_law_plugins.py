"""Control-law plug-ins (`sinus_ftc_controller.plugins`): an installed law is taken by
name with its parameters checked, a bad one is one line naming it, and one that fails
while running is replaced by the FLC on the measurement (never a torque from it) and
reported as `controller: law` ERROR."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sinus_common.params import from_mapping
from sinus_common.plugins import PluginError
from sinus_common.safety import ERROR, OK
from sinus_common.testing_plugins import install_fake_plugins
from sinus_ftc_controller.controller_core import build_controller, fallback_law
from sinus_ftc_controller.params import ControllerConfig, law_parameters
from sinus_ftc_controller.parts import build_parts
from sinus_ftc_controller.plugins import PluginLaw, law_names, uses_estimates
from sinus_robot_sim.dynamics import load_plant_params

PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"
HOME = np.array([0.002, 0.0, 0.05, 0.9])
ZERO = np.zeros(4)
MS = 1_000_000


@pytest.fixture
def fake_plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.syspath_prepend(str(install_fake_plugins(tmp_path)))
    return tmp_path


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


def config(name: str) -> ControllerConfig:
    return from_mapping(ControllerConfig, {"controller": name})


def test_an_installed_law_is_a_controller_by_name(fake_plugins: Path, nominal: Any) -> None:
    assert law_names()[:3] == ("flc", "oflc", "adaptive") and "test_hold" in law_names()
    assert not uses_estimates("test_hold") and uses_estimates("oflc")
    core = build_controller(config("test_hold"), nominal)
    assert isinstance(core.law, PluginLaw) and core.plugin == "test_hold"
    assert not config("test_hold").uses_estimates
    tau = core.command(0, HOME, ZERO, HOME + 0.01, ZERO)
    assert tau.tolist() == [0.0] * 4 and core.law_failure is None


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("test_law_missing", r"cannot load: ModuleNotFoundError: No module named"),
        ("test_law_raises", r"cannot build: ValueError: no gains"),
        ("test_law_shape", r"torques of shape \(1, 4\), expected \(4,\)"),
        ("test_law_nan", r"step returned torques \[inf, 0\.0, 0\.0, 0\.0\]"),
        ("nope", r"control law 'nope' is not one of flc, oflc, adaptive nor an installed"),
    ],
)
def test_a_bad_law_is_one_line_naming_it(
    fake_plugins: Path, nominal: Any, name: str, says: str
) -> None:
    with pytest.raises(ValueError) as exc:
        build_controller(ControllerConfig(controller=name), nominal)
    text = str(exc.value)
    assert "\n" not in text and f"'{name}'" in text, text
    assert re.search(says, text), text


def test_the_node_struct_refuses_a_missing_law_in_one_line(fake_plugins: Path) -> None:
    with pytest.raises(ValueError) as exc:
        from_mapping(ControllerConfig, {"controller": "test_law_missing"}, source="controller")
    text = str(exc.value)
    assert "\n" not in text
    assert text.startswith("controller: parameter controller: plug-in 'test_law_missing'")


def test_law_parameters_are_checked(fake_plugins: Path) -> None:
    cfg = config("test_law_late")
    assert law_parameters(cfg, {"fail_after_steps": 2}).fail_after_steps == 2
    with pytest.raises(PluginError, match=r"parameter test_law_late\.gain: -1\.0 out of range"):
        law_parameters(cfg, {"gain": -1.0})
    with pytest.raises(PluginError, match=r"flc is built in: no parameters flc\.kp"):
        law_parameters(config("flc"), {"kp": 1.0})


def test_a_law_failing_at_run_time_gives_way_to_the_flc(fake_plugins: Path, nominal: Any) -> None:
    cfg = config("test_law_late")
    core = build_controller(cfg, nominal, law_parameters(cfg, {"fail_after_steps": 2}))
    reference = fallback_law(cfg, nominal)
    target = HOME + np.array([0.001, 0.1, 0.1, 0.05])
    for k in range(2):
        assert core.command(k * 2 * MS, HOME, ZERO, target, ZERO).tolist() == [0.0] * 4
    assert core.law_failure is None
    tau = core.command(4 * MS, HOME, ZERO, target, ZERO)
    # the failed step is answered by a fresh FLC (base gains) on the measurement
    expected = reference.step(HOME, ZERO, target, ZERO, ZERO, 0.002)
    assert np.all(np.isfinite(tau)) and tau.tolist() == expected.tolist()
    assert core.law_failure is not None and "\n" not in core.law_failure
    assert "plug-in 'test_law_late'" in core.law_failure
    assert "ZeroDivisionError: division by zero in the law" in core.law_failure


def test_the_law_status_reports_the_failure(fake_plugins: Path, nominal: Any) -> None:
    cfg = config("test_law_late")
    p = build_parts(
        cfg,
        nominal,
        lockstep=True,
        adopt_after_ns=250 * MS,
        clear_after_ns=500 * MS,
        epoch=lambda: 1_700_000_000.0,
        law_params=law_parameters(cfg, {"fail_after_steps": 1}),
    )
    status = {name: s for name, _, s in p.status.statuses(0, 0)}
    assert status["controller: law"][:2] == (OK, "control law plug-in test_law_late in use")
    before = p.status.levels(0)
    p.core.command(0, HOME, ZERO, HOME, ZERO)
    p.core.command(2 * MS, HOME, ZERO, HOME, ZERO)
    status = {name: s for name, _, s in p.status.statuses(0, 0)}
    level, message, values = status["controller: law"]
    assert level == ERROR and message.startswith("control law failed at 0.002 s: plug-in")
    assert values == {"controller": "test_law_late", "plugin": "test_law_late"}
    assert p.status.levels(0) != before  # a change of level: published at once
