"""Observer plug-ins (`sinus_fdi_observer.plugins`): the built-ins satisfy the bank's
protocol, an installed plug-in is taken by name with its parameters checked, and a bad
one is one line naming it, at build or (the node's case) at run time."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from sinus_common.params import from_mapping
from sinus_common.plugins import PluginError
from sinus_common.testing_plugins import install_fake_plugins
from sinus_fdi_observer.builder import build_diagnosis_core, observer_parameters
from sinus_fdi_observer.diagnosis import DiagnosisCore
from sinus_fdi_observer.model import default_model_path, load_model
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.pipeline import build_core
from sinus_fdi_observer.plugins import (
    ObserverBank,
    PluginObserver,
    needs_model,
    observer_names,
)
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file


@pytest.fixture
def fake_plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.syspath_prepend(str(install_fake_plugins(tmp_path)))
    return tmp_path


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(default_plant_file())


def core_of(name: str, nominal, **params) -> DiagnosisCore:  # type: ignore[no-untyped-def]
    config = from_mapping(DiagnosisNodeConfig, {"observer": name})
    return build_diagnosis_core(
        config, nominal, observer_params=observer_parameters(config, params)
    )


def test_the_builtin_observers_are_banks(nominal) -> None:  # type: ignore[no-untyped-def]
    identified = load_model(default_model_path())
    for name in OBSERVERS:
        core = build_core(name, default_settings_path(), None, nominal, identified=identified)
        assert isinstance(core.obs_u, ObserverBank), name
        assert isinstance(core.obs_tau, ObserverBank), name


def test_an_installed_plugin_is_an_observer_by_name(fake_plugins, nominal) -> None:  # type: ignore[no-untyped-def]
    assert observer_names()[: len(OBSERVERS)] == OBSERVERS
    assert "test_zero" in observer_names()
    assert not needs_model("test_zero") and needs_model("ts_rflo") and not needs_model("gmo")
    core = core_of("test_zero", nominal)
    assert isinstance(core.obs_u, PluginObserver)
    step = core.step(0, np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4))
    assert step.actuator_fault.tolist() == [0.0] * 4
    assert step.residual_position.tolist() == [0.0] * 4


def one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(exc.value)
    assert "\n" not in text, text
    return text


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("test_missing", r"cannot load: ModuleNotFoundError: No module named 'sinus_no_such"),
        ("test_raises", r"cannot build: RuntimeError: the observer cannot be made"),
        ("test_shape", r"step's residual has shape \(3,\), expected \(4,\)"),
        ("test_nan", r"step's fault is not finite: \[nan, nan, nan, nan\]"),
        ("not_installed", r"'not_installed' is not one of flo, rflo, ts_rflo, gmo nor an inst"),
    ],
)
def test_a_bad_plugin_is_one_line_naming_it(fake_plugins, nominal, name, says) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError) as exc:
        core_of(name, nominal)
    text = one_line(exc)
    assert f"'{name}'" in text
    assert re.search(says, text), text


def test_the_node_struct_refuses_a_bad_plugin_in_one_line(fake_plugins) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError) as exc:
        from_mapping(DiagnosisNodeConfig, {"observer": "test_missing"}, source="diagnosis")
    text = one_line(exc)
    assert text.startswith("diagnosis: parameter observer: plug-in 'test_missing'")


def test_plugin_parameters_are_checked_as_the_builtins_are(fake_plugins, nominal) -> None:  # type: ignore[no-untyped-def]
    config = from_mapping(DiagnosisNodeConfig, {"observer": "test_late_nan"})
    params = observer_parameters(config, {"fail_after_steps": 7})
    assert params.fail_after_steps == 7 and params.gain == 1.0
    with pytest.raises(PluginError, match=r"parameter test_late_nan\.gain: 3\.0 out of range"):
        observer_parameters(config, {"gain": 3.0})
    with pytest.raises(PluginError, match=r"no parameter typo"):
        observer_parameters(config, {"typo": 1})
    builtin = from_mapping(DiagnosisNodeConfig, {"observer": "gmo"})
    with pytest.raises(PluginError, match=r"gmo is built in: no parameters gmo\.gain"):
        observer_parameters(builtin, {"gain": 1.0})


def test_a_plugin_failing_at_run_time_raises_its_line_at_that_step(fake_plugins, nominal) -> None:  # type: ignore[no-untyped-def]
    core = core_of("test_late_nan", nominal, fail_after_steps=3)
    zeros = np.zeros(4)
    for k in range(3):
        core.step(k, zeros, zeros, zeros, zeros)
    with pytest.raises(PluginError) as exc:
        core.step(3, zeros, zeros, zeros, zeros)
    assert "plug-in 'test_late_nan'" in one_line(exc)
