"""The graph's nodes in process: their parameters and their objects (pure core).

The node parameters the batch engine takes, with the nodes' defaults, are in one place
here (`PLANT_DEFAULTS`, `DIAGNOSIS_DEFAULTS`, `CONTROL_DEFAULTS`, `MASTER_DEFAULTS`,
merged with a run's overrides by `node_parameters`). `build_ring` builds every object of
a lock-step ring by the function its node builds it with (`slave.seeded_slave`,
`faults.FaultInjector`, `console.scripted_trajectory` / `console_teleop`,
`pipeline.build_core`, `controller_core.build_law`), from the same seeds and files.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sinus_bringup import scenario_files
from sinus_bringup.engine.step import Ring
from sinus_fdi_observer.diagnosis import DiagnosisCore
from sinus_fdi_observer.model import IdentifiedModel, default_model_path, load_model
from sinus_fdi_observer.pipeline import MODELS, build_core
from sinus_fdi_observer.settings import default_settings_path
from sinus_ftc_controller.controller_core import (
    DEFAULT_DITHER_HOLD_STEPS,
    ControllerCore,
    build_law,
)
from sinus_master_input import console
from sinus_robot_sim import slave
from sinus_robot_sim.dynamics import PlantParams, load_plant_params
from sinus_robot_sim.faults import FaultInjector

# --- the node parameters: defaults and overrides -------------------------------------------
# (one place: these become the nodes' parameter structs)

#: Node parameters `run` takes as overrides, per node, with the nodes' defaults.
PLANT_DEFAULTS: dict[str, Any] = {
    "params_file": "",
    "perturbation": slave.DEFAULT_PERTURBATION,
    "substeps": slave.DEFAULT_SUBSTEPS,
    "initial_position": list(slave.DEFAULT_INITIAL_POSITION),
    "encoder_noise_std": list(slave.DEFAULT_ENCODER_NOISE_STD),
    "torque_noise_std": list(slave.DEFAULT_TORQUE_NOISE_STD),
}
DIAGNOSIS_DEFAULTS: dict[str, Any] = {
    "model": "fuzzy_arx_laguerre",
    "model_file": "",
    "settings_file": "",
    "params_file": "",
}
CONTROL_DEFAULTS: dict[str, Any] = {
    "params_file": "",
    "kp": None,  # None: the law's defaults (oflc.DEFAULT_KP etc.)
    "kd": None,
    "ki": None,
    "integral_limit": None,
    "fuzzy_inputs": "symmetric",
    "fuzzy_error_full_scale": None,
    "fuzzy_change_full_scale": None,
    "alpha_reference": 0.0,
    "alpha_smoothing_s": 0.02,
    "dither_nm": None,  # None: the scenario's dither_nm
    "dither_hold_steps": DEFAULT_DITHER_HOLD_STEPS,
}
MASTER_DEFAULTS: dict[str, Any] = {
    "duration_scale": 1.0,
    "motion_scale": list(console.DEFAULT_MOTION_SCALE),
    "velocity_limit": list(console.DEFAULT_VELOCITY_LIMIT),
}


def _merged(name: str, defaults: Mapping[str, Any], given: Mapping[str, Any] | None) -> dict:  # type: ignore[type-arg]
    unknown = sorted(set(given or {}) - set(defaults))
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {unknown}; known: {sorted(defaults)}")
    return {**defaults, **(given or {})}


@dataclass(frozen=True)
class NodeParameters:
    """A run's node parameters by the nodes' parameter names, overrides merged in."""

    plant: dict[str, Any]
    diagnosis: dict[str, Any]
    control: dict[str, Any]
    master: dict[str, Any]


def node_parameters(
    plant: Mapping[str, Any] | None = None,
    diagnosis: Mapping[str, Any] | None = None,
    control: Mapping[str, Any] | None = None,
    master: Mapping[str, Any] | None = None,
) -> NodeParameters:
    """The defaults with the overrides; ValueError for an unknown name or model."""
    p = NodeParameters(
        plant=_merged("plant", PLANT_DEFAULTS, plant),
        diagnosis=_merged("diagnosis", DIAGNOSIS_DEFAULTS, diagnosis),
        control=_merged("control", CONTROL_DEFAULTS, control),
        master=_merged("master", MASTER_DEFAULTS, master),
    )
    if p.diagnosis["model"] not in MODELS:
        raise ValueError(f"diagnosis: model '{p.diagnosis['model']}' is not one of {MODELS}")
    return p


def _law_options(control: Mapping[str, Any]) -> dict[str, Any]:
    names = {
        "kp": "kp",
        "kd": "kd",
        "ki": "ki",
        "integral_limit": "integral_limit",
        "fuzzy_error_full_scale": "error_full_scale",
        "fuzzy_change_full_scale": "change_full_scale",
    }
    options = {new: control[old] for old, new in names.items() if control[old] is not None}
    options["fuzzy_inputs"] = control["fuzzy_inputs"]
    options["alpha_reference"] = float(control["alpha_reference"])
    options["alpha_smoothing_s"] = float(control["alpha_smoothing_s"])
    return options


def dither_nm(control: Mapping[str, Any], sc: scenario_files.Scenario) -> list[float]:
    """The controller's dither: its `dither_nm` parameter, else the scenario's."""
    given = control["dither_nm"]
    return given if given is not None else list(sc.dither_nm)  # type: ignore[no-any-return]


# --- what every run of a process shares: files read once -------------------------------

_CACHE: dict[tuple[str, str], Any] = {}


def plant_params(path: str) -> PlantParams:
    key = ("plant", path or str(slave.default_plant_path()))
    if key not in _CACHE:
        _CACHE[key] = load_plant_params(key[1])
    return _CACHE[key]  # type: ignore[no-any-return]


def _identified(path: str) -> IdentifiedModel:
    key = ("model", path or str(default_model_path()))
    if key not in _CACHE:
        _CACHE[key] = load_model(key[1])
    return _CACHE[key]  # type: ignore[no-any-return]


def diagnosis_core(observer: str, diag_p: Mapping[str, Any]) -> DiagnosisCore:
    """A fresh diagnosis core as the node builds it (`pipeline.build_core`). Building one
    designs the observers' Kalman gains (0.1-0.4 s); a process builds each kind once and
    hands out deep copies, which start in the same state (the identified model and the
    nominal parameters, read only, are shared)."""
    settings = str(diag_p["settings_file"] or default_settings_path())
    nominal = plant_params(diag_p["params_file"])
    identified = None if observer == "gmo" else _identified(diag_p["model_file"])
    key = (
        "core",
        repr((observer, settings, diag_p["model_file"], diag_p["model"], diag_p["params_file"])),
    )
    if key not in _CACHE:
        _CACHE[key] = build_core(
            observer, settings, None, nominal, diag_p["model"], identified=identified
        )
    memo: dict[int, Any] = {id(nominal): nominal}
    if identified is not None:
        memo[id(identified)] = identified
        for part in vars(identified).values():
            memo[id(part)] = part
    return copy.deepcopy(_CACHE[key], memo)  # type: ignore[no-any-return]


# --- the ring ----------------------------------------------------------------------------


def build_ring(
    sc: scenario_files.Scenario,
    controller: str,
    observer: str,
    seed: int,
    rate_hz: float,
    duration_s: float,
    p: NodeParameters,
    *,
    ring: type[Ring] = Ring,
) -> Ring:
    """The nodes' objects for a lock-step run of `sc` (`ring`: Ring or a subclass),
    stepping the plant until t >= `duration_s` at `rate_hz`."""
    plant_p, master_p, ctl_p = p.plant, p.master, p.control
    plant, sensors = slave.seeded_slave(
        plant_params(plant_p["params_file"]),
        int(seed),
        perturbation=float(plant_p["perturbation"]),
        initial_position=plant_p["initial_position"],
        encoder_noise_std=plant_p["encoder_noise_std"],
        torque_noise_std=plant_p["torque_noise_std"],
        substeps=int(plant_p["substeps"]),
    )
    injector = FaultInjector(sc.faults, int(seed))
    trajectory = console.scripted_trajectory(
        sc.trajectory, seed=int(seed), duration_scale=float(master_p["duration_scale"])
    )
    teleop = console.console_teleop(
        trajectory, float(rate_hz), master_p["motion_scale"], master_p["velocity_limit"]
    )
    core = diagnosis_core(observer, p.diagnosis)
    nominal = plant_params(ctl_p["params_file"])
    law = build_law(controller, nominal, **_law_options(ctl_p))
    ctl = ControllerCore(
        law,
        nominal.max_torque,
        dither_nm=dither_nm(ctl_p, sc),
        seed=int(seed),
        dither_hold_steps=int(ctl_p["dither_hold_steps"]),
    )
    dt_ns = slave.step_period_ns(rate_hz)
    end_ns = round(duration_s * 1e9)
    n_steps = -(-end_ns // dt_ns)  # the plant steps until t >= duration, then publishes
    return ring(plant, sensors, injector, trajectory, teleop, core, ctl, dt_ns, n_steps)
