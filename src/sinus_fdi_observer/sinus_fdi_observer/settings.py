"""The diagnosis configuration file: observer noise levels, threshold minimums, decision timing.

`config/diagnosis.yaml` of this package holds one section per observer (the thresholds
differ because the observers' residuals differ) and the settings they share. Its
threshold minimums come from `python -m sinus_fdi_observer.calibrate` on healthy runs whose
seeds are not the benchmark's (see the file's header).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sinus_common.joints import N_JOINTS
from sinus_common.yaml_errors import describe
from sinus_fdi_observer.diagnosis import DiagnosisConfig, ThresholdShape
from sinus_fdi_observer.observers import OBSERVERS, ObserverGains
from sinus_fdi_observer.plugins import plugin_settings

SHARED_KEYS = {
    "dt",
    "torque_threshold",
    "shape",
    "settle_s",
    "release_s",
    "torque_filter_steps",
    "rewind_steps",
    "baseline_s",
    "coupling_s",
    "jump_factor",
    "input_uncertainty",
    "input_memory_s",
    "observers",
}
OBSERVER_KEYS = {
    "encoder_std",
    "model_std",
    "fault_rate",
    "kappa",
    "ts_alpha",
    "ts_sharpness",
    "position_threshold",
    "sensor_threshold",
    "fault_threshold",
}
SHAPE_KEYS = {"slew", "lam", "gain", "cap"}


class SettingsError(ValueError):
    """A diagnosis file that cannot be used; the message names the file and the key."""


def default_settings_path() -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("sinus_fdi_observer"))
        path = share / "config" / "diagnosis.yaml"
        if path.is_file():
            return path
    except (ImportError, LookupError, ValueError):
        pass
    return Path(__file__).resolve().parent.parent / "config" / "diagnosis.yaml"


def _vector(data: dict[str, Any], key: str, where: str) -> np.ndarray:
    if key not in data:
        raise SettingsError(f"{where}: missing key '{key}'")
    value = data[key]
    if (
        not isinstance(value, list)
        or len(value) != N_JOINTS
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise SettingsError(f"{where}.{key}: expected a list of {N_JOINTS} numbers, got {value!r}")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise SettingsError(f"{where}.{key}: every entry must be a positive number")
    return arr


def _number(data: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in data:
        if default is None:
            raise SettingsError(f"{where}: missing key '{key}'")
        return default
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise SettingsError(f"{where}.{key}: expected a number, got {value!r}")
    return float(value)


def _unknown(data: dict[str, Any], known: set[str], where: str) -> None:
    for key in data:
        if key not in known:
            raise SettingsError(f"{where}: unknown key '{key}' (keys: {sorted(known)})")


def read_settings(path: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise SettingsError(f"{path}: cannot read: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise SettingsError(f"{path}: not valid YAML: {describe(exc)}") from exc
    if not isinstance(data, dict):
        raise SettingsError(f"{path}: expected a mapping at the top level")
    return data


def diagnosis_config(
    path: str | os.PathLike[str], observer: str, overrides: dict[str, Any] | None = None
) -> DiagnosisConfig:
    """The configuration of `observer` from the file at `path` (validated). A plug-in
    observer (`plugins`) without an ``observers.<name>`` section in the file takes the
    section it ships (its ``settings``)."""
    data = read_settings(path)
    where = str(path)
    _unknown(data, SHARED_KEYS, where)
    observers = data.get("observers")
    owhere = f"{where}: observers.{observer}"
    if isinstance(observers, dict) and observer in observers:
        section = observers[observer]
    elif observer in OBSERVERS:
        raise SettingsError(f"{where}: observers.{observer}: missing section")
    else:
        shipped = plugin_settings(observer)  # PluginError (a ValueError) if not installed
        if shipped is None:
            raise SettingsError(
                f"{where}: observers.{observer}: missing section (and the plug-in ships "
                "no settings of its own)"
            )
        section, owhere = dict(shipped), f"observer plug-in '{observer}': settings"
    if not isinstance(section, dict):
        raise SettingsError(f"{owhere}: expected a mapping")
    section = {**section, **(overrides or {})}
    _unknown(section, OBSERVER_KEYS, owhere)
    shape_data = data.get("shape", {})
    if not isinstance(shape_data, dict):
        raise SettingsError(f"{where}: shape: expected a mapping")
    _unknown(shape_data, SHAPE_KEYS, f"{where}: shape")
    defaults = ThresholdShape()
    shape = ThresholdShape(
        slew=_number(shape_data, "slew", f"{where}: shape", defaults.slew),
        lam=_number(shape_data, "lam", f"{where}: shape", defaults.lam),
        gain=_number(shape_data, "gain", f"{where}: shape", defaults.gain),
        cap=_number(shape_data, "cap", f"{where}: shape", defaults.cap),
    )
    ts_alpha = section.get("ts_alpha", [3.0, -1.0, 0.0])
    if not isinstance(ts_alpha, list) or len(ts_alpha) != 3:
        raise SettingsError(f"{owhere}.ts_alpha: expected three numbers")
    gains = ObserverGains(
        encoder_std=_vector(section, "encoder_std", owhere),
        model_std=_vector(section, "model_std", owhere),
        fault_rate=_vector(section, "fault_rate", owhere),
        kappa=_number(section, "kappa", owhere, 0.3),
        ts_alpha=(float(ts_alpha[0]), float(ts_alpha[1]), float(ts_alpha[2])),
        ts_sharpness=_number(section, "ts_sharpness", owhere, 6.0),
    )
    steps = int(_number(data, "torque_filter_steps", where, 3))
    if steps < 1:
        raise SettingsError(f"{where}.torque_filter_steps: must be >= 1")
    return DiagnosisConfig(
        observer=observer,
        dt=_number(data, "dt", where),
        torque_threshold=_vector(data, "torque_threshold", where),
        position_threshold=_vector(section, "position_threshold", owhere),
        sensor_threshold=_vector(section, "sensor_threshold", owhere),
        fault_threshold=_vector(section, "fault_threshold", owhere),
        gains=gains,
        shape=shape,
        settle_s=_number(data, "settle_s", where, 0.006),
        release_s=_number(data, "release_s", where, 0.200),
        torque_filter_steps=steps,
        rewind_steps=int(_number(data, "rewind_steps", where, 100)),
        baseline_s=_number(data, "baseline_s", where, 1.0),
        coupling_s=_number(data, "coupling_s", where, 0.3),
        jump_factor=_number(data, "jump_factor", where, 5.0),
        input_uncertainty=_number(data, "input_uncertainty", where, 5.0),
        input_memory_s=_number(data, "input_memory_s", where, 0.15),
    )
