"""The batch engine: a lock-step run in one process, without ROS, for sweeps and Monte Carlo.

    ./env.sh python -m sinus_bringup.batch --scenario actuator_sensor --controller adaptive \\
        [--observer ts_rflo] [--seed N] [--duration T] [--rate HZ] --out DIR

runs the cores the graph's nodes run, in the order the lock-step graph runs them, and
writes DIR/summary.json (shaped like a graph run's, `engine: batch`) and DIR/arrays.npz.
Per step k, stamped ``t_k = k * dt`` (integer ns):

1. plant: its true state at t_k, read by its sensors (encoder, drive velocity, joint
   torque sensor reading the last applied motor torque; zero before the first command):
   /slave/plant/measured_js; the true tip pose: /slave/plant/measured_cp;
2. bridge: the scenario's sensor faults at t_k: /slave/measured_js;
3. master: the scripted setpoint for t_k and its tip pose: /master/setpoint_*;
4. diagnosis: the measurement paired with the command of t_(k-1) (the torque sensor's
   reading at k = 0: `pipeline.StepPairer`) through `DiagnosisCore.step`: /fdi/*;
5. controller: `ControllerCore.command` on the measurement and setpoint, with step k's
   estimates for oflc / adaptive: /slave/servo_jf;
6. bridge: the scenario's actuator faults: /slave/plant/servo_jf;
7. plant: one period under the applied torques (not after the last step, as the plant
   node stops stepping at the run's duration).

Every object is built by the function its node builds it with (`slave.seeded_slave`,
`faults.FaultInjector`, `console.scripted_trajectory` / `console_teleop`,
`pipeline.build_core`, `controller_core.build_law`), from the same seeds and files, and
message fields are float64 and stamps integers, so a lock-step run of the graph and this
engine compute the same numbers; `compare_with_bag` measures it on a recorded run. What
the engine does not model: real time, message loss, a node that stops (the controller's
fallback), /diagnostics message timing.

`run_many(specs, jobs)` runs a list of `RunSpec`s on `jobs` processes (sweeps, Monte
Carlo); `run` takes node-parameter overrides per node (`plant`, `diagnosis`, `control`,
`master`: the names of the nodes' ROS parameters).
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_bringup import scenario_files
from sinus_bringup.fdi_score import (
    JointEvents,
    Recording,
    TruthFault,
    events_from_steps,
    fault_lines,
    load_recording,
    score,
)
from sinus_bringup.summary import error_stats_mm, paired, tip_errors
from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_fdi_observer.diagnosis import DiagnosisCore, DiagnosisStep
from sinus_fdi_observer.model import IdentifiedModel, default_model_path, load_model
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.pipeline import MODELS, build_core
from sinus_fdi_observer.settings import default_settings_path
from sinus_ftc_controller.controller_core import (
    CONTROLLERS,
    DEFAULT_DITHER_HOLD_STEPS,
    ControllerCore,
    build_law,
)
from sinus_master_input.console import (
    DEFAULT_MOTION_SCALE,
    DEFAULT_VELOCITY_LIMIT,
    console_teleop,
    script_position,
    scripted_trajectory,
)
from sinus_robot_sim.dynamics import PlantParams, load_plant_params
from sinus_robot_sim.faults import NS_PER_S, FaultInjector
from sinus_robot_sim.kinematics import tip_poses
from sinus_robot_sim.slave import (
    DEFAULT_ENCODER_NOISE_STD,
    DEFAULT_INITIAL_POSITION,
    DEFAULT_PERTURBATION,
    DEFAULT_SUBSTEPS,
    DEFAULT_TORQUE_NOISE_STD,
    default_plant_path,
    seeded_slave,
    step_period_ns,
)

FloatArray = npt.NDArray[np.float64]

ENGINE = "batch"

#: Node parameters `run` takes as overrides, per node, with the nodes' defaults.
PLANT_DEFAULTS: dict[str, Any] = {
    "params_file": "",
    "perturbation": DEFAULT_PERTURBATION,
    "substeps": DEFAULT_SUBSTEPS,
    "initial_position": list(DEFAULT_INITIAL_POSITION),
    "encoder_noise_std": list(DEFAULT_ENCODER_NOISE_STD),
    "torque_noise_std": list(DEFAULT_TORQUE_NOISE_STD),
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
    "motion_scale": list(DEFAULT_MOTION_SCALE),
    "velocity_limit": list(DEFAULT_VELOCITY_LIMIT),
}

#: The per-step arrays of a BatchResult: name -> what it holds (shapes (T, ...)).
ARRAYS: dict[str, str] = {
    "stamps": "step stamps [ns], (T,)",
    "plant_position": "true joint positions [m, rad], (T, 4)",
    "plant_velocity": "true joint velocities, (T, 4)",
    "plant_measured_position": "/slave/plant/measured_js position (encoder), (T, 4)",
    "plant_measured_velocity": "/slave/plant/measured_js velocity (drive), (T, 4)",
    "plant_measured_effort": "/slave/plant/measured_js effort (torque sensor) [N*m], (T, 4)",
    "measured_position": "/slave/measured_js position (after sensor faults), (T, 4)",
    "measured_velocity": "/slave/measured_js velocity, (T, 4)",
    "measured_effort": "/slave/measured_js effort, (T, 4)",
    "setpoint_position": "/master/setpoint_js position, (T, 4)",
    "setpoint_velocity": "/master/setpoint_js velocity, (T, 4)",
    "setpoint_tip_pose": "/master/setpoint_cp as a homogeneous transform [m], (T, 4, 4)",
    "tip_pose": "/slave/plant/measured_cp (the true tip) as a transform [m], (T, 4, 4)",
    "tip_error": "distance of the true tip from the setpoint's tip [m], (T,)",
    "command": "/slave/servo_jf effort (motor torque commands) [N*m], (T, 4)",
    "applied_command": "/slave/plant/servo_jf effort (after actuator faults), (T, 4)",
    "gain_scale": "/ftc/gains position: the PID gain factor, (T, 4)",
    "alpha": "/ftc/gains velocity: Table 4's alpha (adaptive; NaN otherwise), (T, 4)",
    "saturated": "controller torque saturated, (T, 4) bool",
    "estimate_position": "/fdi/state_estimate position, (T, 4)",
    "estimate_velocity": "/fdi/state_estimate velocity, (T, 4)",
    "actuator_estimate": "/fdi/state_estimate effort: actuator-fault estimate [N*m], (T, 4)",
    "encoder_estimate": "/fdi/sensor_fault_estimate position: encoder fault, (T, 4)",
    "torque_sensor_estimate": "/fdi/sensor_fault_estimate effort: torque-sensor fault, (T, 4)",
    "residual_position": "/fdi/residuals position: O_u's output error, (T, 4)",
    "residual_sensor": "/fdi/residuals velocity: O_tau's output error, (T, 4)",
    "residual_torque": "/fdi/residuals effort: the torque channel [N*m], (T, 4)",
    "threshold_position": "/fdi/thresholds position, (T, 4)",
    "threshold_sensor": "/fdi/thresholds velocity, (T, 4)",
    "threshold_torque": "/fdi/thresholds effort, (T, 4)",
    "threshold_fault": "threshold of the fault estimates [N*m], (T, 4)",
    "flags": "diagnosis flags (1 torque, 2 O_u, 4 O_tau), (T, 4) int",
    "level": "diagnosis level per joint (0 OK, 1 WARN, 2 ERROR), (T, 4) int",
}


@dataclass
class BatchResult:
    """One batch run: its `summary` (shaped like summary.json), the per-step `arrays`
    (`ARRAYS`; empty when dropped by `run_many(keep_arrays=False)`), the diagnosis
    `events` per joint, the injected faults' `truth` windows and what an `analyse`
    function of `run_many` made of the run (`extra`)."""

    summary: dict[str, Any]
    arrays: dict[str, npt.NDArray[Any]] = field(default_factory=dict)
    events: list[JointEvents] = field(default_factory=list)
    truth: list[TruthFault] = field(default_factory=list)
    extra: Any = None

    def __getattr__(self, name: str) -> npt.NDArray[Any]:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]  # type: ignore[no-any-return]
        raise AttributeError(name)

    def recording(self) -> Recording:
        """The run as `fdi_score.Recording` (what scoring reads from a bag)."""
        a = self.arrays
        stamps = a["stamps"]
        return Recording(
            stamps=stamps,
            measured=a["measured_position"],
            measured_velocity=a["measured_velocity"],
            measured_effort=a["measured_effort"],
            plant_position=a["plant_measured_position"],
            plant_effort=a["plant_measured_effort"],
            commands=_by_stamp(stamps, a["command"]),
            plant_commands=_by_stamp(stamps, a["applied_command"]),
            truth=self.truth,
            end_ns=int(stamps[-1]) if stamps.size else 0,
            diagnostics=self.events,
            estimates={
                "actuator": a["actuator_estimate"],
                "encoder": a["encoder_estimate"],
                "torque_sensor": a["torque_sensor_estimate"],
            },
        )

    def save(self, out: Path, *, arrays: bool = True) -> None:
        """DIR/summary.json and (with `arrays`) DIR/arrays.npz."""
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(self.summary, indent=2) + "\n")
        if arrays and self.arrays:
            np.savez_compressed(out / "arrays.npz", **self.arrays)  # type: ignore[arg-type]


def _by_stamp(stamps: npt.NDArray[np.int64], values: FloatArray) -> dict[int, FloatArray]:
    return {int(t): values[k] for k, t in enumerate(stamps)}


# --- what every run of a process shares: files read once -------------------------------

_CACHE: dict[tuple[str, str], Any] = {}


def _plant_params(path: str) -> PlantParams:
    key = ("plant", path or str(default_plant_path()))
    if key not in _CACHE:
        _CACHE[key] = load_plant_params(key[1])
    return _CACHE[key]  # type: ignore[no-any-return]


def _identified(path: str) -> IdentifiedModel:
    key = ("model", path or str(default_model_path()))
    if key not in _CACHE:
        _CACHE[key] = load_model(key[1])
    return _CACHE[key]  # type: ignore[no-any-return]


def _diagnosis_core(observer: str, diag_p: Mapping[str, Any]) -> DiagnosisCore:
    """A fresh diagnosis core as the node builds it (`pipeline.build_core`). Building one
    designs the observers' Kalman gains (0.1-0.4 s); a process builds each kind once and
    hands out deep copies, which start in the same state (the identified model and the
    nominal parameters, read only, are shared)."""
    settings = str(diag_p["settings_file"] or default_settings_path())
    nominal = _plant_params(diag_p["params_file"])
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


def _merged(name: str, defaults: Mapping[str, Any], given: Mapping[str, Any] | None) -> dict:  # type: ignore[type-arg]
    unknown = sorted(set(given or {}) - set(defaults))
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {unknown}; known: {sorted(defaults)}")
    return {**defaults, **(given or {})}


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


def _truth(injector: FaultInjector, stamps: npt.NDArray[np.int64]) -> list[TruthFault]:
    """The injected faults' active windows at the step stamps, as /fault/truth gives them
    (the bridge publishes every change of the active set at the stamp it happens)."""
    faults: dict[int, TruthFault] = {}
    active_prev: set[int] = set()
    for t in stamps:
        t_ns = int(t)
        active = injector.active(t_ns / NS_PER_S)
        now = {f.index for f in active}
        for f in active:
            if f.index not in faults:
                faults[f.index] = TruthFault(f.index, f.kind, f.joint_index, t_ns)
        for fid in sorted(now - active_prev):
            faults[fid].intervals.append((t_ns, None))
        for fid in sorted(active_prev - now):
            start, _ = faults[fid].intervals[-1]
            faults[fid].intervals[-1] = (start, t_ns)
        active_prev = now
    return [faults[k] for k in sorted(faults)]


def refuse_link(sc: scenario_files.Scenario) -> scenario_files.Scenario:
    """The scenario, unless it has master-link faults: the engine passes the master's
    setpoint to the controller directly and does not model the link (delays, drops),
    so such a scenario runs only on the graph (`sinus_bringup.scenario`)."""
    if sc.link:
        raise scenario_files.ScenarioError(
            f"{sc.path}: link: the batch engine does not model the master link "
            f"({len(sc.link)} link fault(s)); run this scenario with sinus_bringup.scenario"
        )
    return sc


def run(
    scenario: str | Path | scenario_files.Scenario,
    controller: str = "flc",
    observer: str = "ts_rflo",
    seed: int = 0,
    duration_s: float | None = None,
    rate_hz: float = 500.0,
    *,
    plant: Mapping[str, Any] | None = None,
    diagnosis: Mapping[str, Any] | None = None,
    control: Mapping[str, Any] | None = None,
    master: Mapping[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> BatchResult:
    """One lock-step run of `scenario` (a catalogued name, a YAML path or a Scenario)
    under `controller` with the diagnosis node's `observer`, every seeded stream from
    `seed`, for `duration_s` (default: the scenario's) at `rate_hz`.

    `plant`, `diagnosis`, `control`, `master`: node-parameter overrides by the nodes'
    parameter names (`PLANT_DEFAULTS`, ...), e.g. ``control={"kp": [4000.0] * 4}``.
    Raises ScenarioError (also for a scenario with master-link faults, which the engine
    does not model), ValueError (bad option) or the cores' configuration errors.
    """
    wall_start = time.monotonic()
    sc = refuse_link(
        scenario
        if isinstance(scenario, scenario_files.Scenario)
        else scenario_files.load(str(scenario))
    )
    if controller not in CONTROLLERS:
        raise ValueError(f"controller '{controller}' is not one of {', '.join(CONTROLLERS)}")
    if observer not in OBSERVERS:
        raise ValueError(f"observer '{observer}' is not one of {', '.join(OBSERVERS)}")
    plant_p = _merged("plant", PLANT_DEFAULTS, plant)
    diag_p = _merged("diagnosis", DIAGNOSIS_DEFAULTS, diagnosis)
    ctl_p = _merged("control", CONTROL_DEFAULTS, control)
    master_p = _merged("master", MASTER_DEFAULTS, master)
    if diag_p["model"] not in MODELS:
        raise ValueError(f"diagnosis: model '{diag_p['model']}' is not one of {MODELS}")
    duration = float(duration_s if duration_s is not None else sc.duration_s)
    if not duration > 0.0:
        raise ValueError(f"duration_s must be positive, got {duration}")

    # The nodes' objects, built as the nodes build them.
    slave, sensors = seeded_slave(
        _plant_params(plant_p["params_file"]),
        int(seed),
        perturbation=float(plant_p["perturbation"]),
        initial_position=plant_p["initial_position"],
        encoder_noise_std=plant_p["encoder_noise_std"],
        torque_noise_std=plant_p["torque_noise_std"],
        substeps=int(plant_p["substeps"]),
    )
    injector = FaultInjector(sc.faults, int(seed))
    trajectory = scripted_trajectory(
        sc.trajectory, seed=int(seed), duration_scale=float(master_p["duration_scale"])
    )
    teleop = console_teleop(
        trajectory, float(rate_hz), master_p["motion_scale"], master_p["velocity_limit"]
    )
    core = _diagnosis_core(observer, diag_p)
    nominal = _plant_params(ctl_p["params_file"])
    law = build_law(controller, nominal, **_law_options(ctl_p))
    dither = ctl_p["dither_nm"] if ctl_p["dither_nm"] is not None else list(sc.dither_nm)
    ctl = ControllerCore(
        law,
        nominal.max_torque,
        dither_nm=dither,
        seed=int(seed),
        dither_hold_steps=int(ctl_p["dither_hold_steps"]),
    )

    dt_ns = step_period_ns(rate_hz)
    dt_s = dt_ns * 1e-9
    end_ns = round(duration * 1e9)
    n_steps = -(-end_ns // dt_ns)  # the plant steps until t >= duration, then publishes
    n = n_steps + 1  # states 0..n_steps
    a: dict[str, npt.NDArray[Any]] = {
        name: np.zeros((n, N_JOINTS))
        for name in ARRAYS
        if name not in ("stamps", "tip_pose", "setpoint_tip_pose", "tip_error")
    }
    a["stamps"] = np.arange(n, dtype=np.int64) * dt_ns
    a["saturated"] = np.zeros((n, N_JOINTS), dtype=bool)
    a["flags"] = np.zeros((n, N_JOINTS), dtype=np.int64)
    a["level"] = np.zeros((n, N_JOINTS), dtype=np.int64)
    a["alpha"][:] = np.nan

    uses_estimates = ctl.uses_estimates
    applied = np.zeros(N_JOINTS)  # the plant's last motor torque command
    command_prev: FloatArray | None = None
    steps: list[DiagnosisStep] = []
    for k in range(n):
        t_ns = k * dt_ns
        t_s = t_ns / NS_PER_S
        # 1. plant: state and sensors at t_k
        q_true, qd_true = slave.q, slave.qd
        q_m, qd_m, tau_m = sensors.measure(q_true, qd_true, applied)
        a["plant_position"][k] = q_true
        a["plant_velocity"][k] = qd_true
        a["plant_measured_position"][k] = q_m
        a["plant_measured_velocity"][k] = qd_m
        a["plant_measured_effort"][k] = tau_m
        # 2. bridge: sensor faults
        q_f, v_f, tau_f = injector.apply_sensor(t_s, q_m, qd_m, tau_m)
        a["measured_position"][k] = q_f
        a["measured_velocity"][k] = v_f
        a["measured_effort"][k] = tau_f
        # 3. master: the setpoint for t_k
        out = teleop.step(script_position(trajectory, t_ns), clutch=False, operator_present=True)
        a["setpoint_position"][k] = out.q
        a["setpoint_velocity"][k] = out.qd
        # 4. diagnosis: the measurement with the command that led to it
        u_prev = tau_f if command_prev is None else command_prev
        s = core.step(t_ns, q_f, v_f, tau_f, u_prev)
        steps.append(s)
        # 5. controller
        estimates = (s.actuator_fault, s.encoder_fault) if uses_estimates else None
        tau = ctl.command(t_ns, q_f, v_f, out.q, out.qd, estimates)
        a["command"][k] = tau
        a["gain_scale"][k] = ctl.gain_scale
        if ctl.alpha is not None:
            a["alpha"][k] = ctl.alpha
        a["saturated"][k] = ctl.saturated
        command_prev = tau
        # 6. bridge: actuator faults
        applied = injector.apply_actuator(t_s, tau)
        a["applied_command"][k] = applied
        # 7. plant: one period (none after the last state)
        if k < n_steps:
            slave.step(applied, dt_s)
        if progress is not None:
            progress(k + 1, n)
    _diagnosis_arrays(a, steps)
    # The tip poses the plant and the master publish, for the whole run at once.
    a["tip_pose"] = tip_poses(a["plant_position"])
    a["setpoint_tip_pose"] = tip_poses(a["setpoint_position"])

    events = events_from_steps(steps)
    truth = _truth(injector, a["stamps"])
    result = BatchResult(summary={}, arrays=a, events=events, truth=truth)
    rec = result.recording()
    fdi = score(rec, events, rec.estimates)
    stamps = a["stamps"]
    errors = tip_errors(
        _by_stamp(stamps, a["tip_pose"][:, :3, 3]),
        _by_stamp(stamps, a["setpoint_tip_pose"][:, :3, 3]),
    )
    a["tip_error"] = errors
    measured, desired = paired(
        _by_stamp(stamps, a["plant_measured_position"]), _by_stamp(stamps, a["setpoint_position"])
    )
    joint_rms = np.sqrt(np.mean((measured - desired) ** 2, axis=0))
    result.summary = {
        "engine": ENGINE,
        "scenario": sc.name,
        "controller": controller,
        "observer": observer,
        "mode": "lockstep",
        "seed": int(seed),
        "rate_hz": float(rate_hz),
        "duration_s": duration,
        "steps": n_steps,
        "wall_time_s": time.monotonic() - wall_start,
        "tip_error_mm": error_stats_mm(errors),
        "tip_error_samples": int(errors.size),
        "joint_rms_error": {name: float(v) for name, v in zip(JOINT_NAMES, joint_rms, strict=True)},
        "joint_rms_error_units": {
            "translation": "m",
            "rotation": "rad",
            "deflection": "rad",
            "gripper": "rad",
        },
        **fdi,
        "parameters": {
            "plant": plant_p,
            "diagnosis": diag_p,
            "control": {**ctl_p, "dither_nm": list(map(float, dither))},
            "master": master_p,
        },
    }
    return result


def _diagnosis_arrays(a: dict[str, npt.NDArray[Any]], steps: Sequence[DiagnosisStep]) -> None:
    fields = {
        "estimate_position": "position",
        "estimate_velocity": "velocity",
        "actuator_estimate": "actuator_fault",
        "encoder_estimate": "encoder_fault",
        "torque_sensor_estimate": "torque_sensor_fault",
        "residual_position": "residual_position",
        "residual_sensor": "residual_sensor",
        "residual_torque": "residual_torque",
        "threshold_position": "threshold_position",
        "threshold_sensor": "threshold_sensor",
        "threshold_torque": "threshold_torque",
        "threshold_fault": "threshold_fault",
        "flags": "flags",
    }
    for name, attr in fields.items():
        a[name] = np.array([getattr(s, attr) for s in steps], dtype=a[name].dtype)
    a["level"] = np.array([[vd.level for vd in s.verdicts] for s in steps], dtype=np.int64)


# --- many runs ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One run of `run_many`: `run`'s arguments; `out` (optional) gets summary.json and
    arrays.npz."""

    scenario: str
    controller: str = "flc"
    observer: str = "ts_rflo"
    seed: int = 0
    duration_s: float | None = None
    rate_hz: float = 500.0
    plant: Mapping[str, Any] | None = None
    diagnosis: Mapping[str, Any] | None = None
    control: Mapping[str, Any] | None = None
    master: Mapping[str, Any] | None = None
    out: Path | None = None
    save_arrays: bool = True


Analysis = Callable[[BatchResult], Any]


def run_spec(
    spec: RunSpec, keep_arrays: bool = True, analyse: Analysis | None = None
) -> BatchResult:
    """`run` for one RunSpec; `analyse(result)` (if given) goes to `result.extra`; saved
    to `spec.out` if given; the arrays dropped unless kept."""
    result = run(
        spec.scenario,
        spec.controller,
        spec.observer,
        spec.seed,
        spec.duration_s,
        spec.rate_hz,
        plant=spec.plant,
        diagnosis=spec.diagnosis,
        control=spec.control,
        master=spec.master,
    )
    if analyse is not None:
        result.extra = analyse(result)
    if spec.out is not None:
        result.save(spec.out, arrays=spec.save_arrays)
    if not keep_arrays:
        result.arrays = {}
    return result


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def run_many(
    specs: Iterable[RunSpec],
    jobs: int | None = None,
    *,
    keep_arrays: bool = False,
    analyse: Analysis | None = None,
    on_done: Callable[[int, RunSpec, BatchResult], None] | None = None,
) -> list[BatchResult]:
    """Run every spec, `jobs` processes at a time (default: both cores), results in the
    order of `specs`. The per-step arrays are dropped unless `keep_arrays` (they are
    several MB a run; a spec's `out` keeps them on disk); `analyse(result)`, a
    module-level function (or a functools.partial of one), runs in the worker while
    they are there and its value is the result's `extra`. `on_done(i, spec, result)` is
    called as each run finishes, in completion order."""
    todo = list(specs)
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    results: list[BatchResult | None] = [None] * len(todo)
    worker = functools.partial(run_spec, keep_arrays=keep_arrays, analyse=analyse)
    if jobs == 1 or len(todo) <= 1:
        for i, spec in enumerate(todo):
            results[i] = worker(spec)
            if on_done is not None:
                on_done(i, spec, results[i])  # type: ignore[arg-type]
        return [r for r in results if r is not None]
    # fork: the workers inherit the imported modules and the cached files.
    context = multiprocessing.get_context("fork")
    with context.Pool(processes=min(jobs, len(todo)), maxtasksperchild=None) as pool:
        pending = {i: pool.apply_async(worker, (spec,)) for i, spec in enumerate(todo)}
        while pending:
            for i in [i for i, r in pending.items() if r.ready()]:
                results[i] = pending.pop(i).get()
                if on_done is not None:
                    on_done(i, todo[i], results[i])  # type: ignore[arg-type]
            if pending:
                time.sleep(0.02)
    return [r for r in results if r is not None]


# --- the batch engine against a recorded graph run ------------------------------------


def _stamp(msg: Any) -> int:
    stamp = msg.header.stamp
    ns: int = int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
    return ns


#: What compare_with_bag compares: (topic, field) -> the BatchResult array.
COMPARED: dict[tuple[str, str], str] = {
    ("/slave/plant/measured_js", "position"): "plant_measured_position",
    ("/slave/plant/measured_js", "velocity"): "plant_measured_velocity",
    ("/slave/plant/measured_js", "effort"): "plant_measured_effort",
    ("/slave/measured_js", "position"): "measured_position",
    ("/slave/measured_js", "velocity"): "measured_velocity",
    ("/slave/measured_js", "effort"): "measured_effort",
    ("/master/setpoint_js", "position"): "setpoint_position",
    ("/master/setpoint_js", "velocity"): "setpoint_velocity",
    ("/slave/servo_jf", "effort"): "command",
    ("/slave/plant/servo_jf", "effort"): "applied_command",
    ("/fdi/state_estimate", "position"): "estimate_position",
    ("/fdi/state_estimate", "velocity"): "estimate_velocity",
    ("/fdi/state_estimate", "effort"): "actuator_estimate",
    ("/fdi/sensor_fault_estimate", "position"): "encoder_estimate",
    ("/fdi/sensor_fault_estimate", "effort"): "torque_sensor_estimate",
    ("/fdi/residuals", "position"): "residual_position",
    ("/fdi/residuals", "velocity"): "residual_sensor",
    ("/fdi/residuals", "effort"): "residual_torque",
    ("/fdi/thresholds", "position"): "threshold_position",
    ("/fdi/thresholds", "velocity"): "threshold_sensor",
    ("/fdi/thresholds", "effort"): "threshold_torque",
    ("/ftc/gains", "position"): "gain_scale",
}
_POSES = {"/master/setpoint_cp": "setpoint_tip_pose", "/slave/plant/measured_cp": "tip_pose"}


def _fallback_steps(msg: Any) -> int:
    """The controller's count of steps answered without the observer's estimates (its
    "controller: estimates" status): the batch engine never falls back."""
    for status in msg.status:
        if status.name == "controller: estimates":
            for kv in status.values:
                if kv.key == "fallback_steps":
                    return int(kv.value)
    return 0


def _events_dict(events: Sequence[JointEvents]) -> dict[str, dict[str, Any]]:
    return {
        name: {
            "detections_ns": list(ev.detections),
            "identified_ns": ev.identified_ns,
            "identified_as": ev.identified_as,
        }
        for name, ev in zip(JOINT_NAMES, events, strict=True)
    }


def compare_with_bag(result: BatchResult, bag_path: str | Path) -> dict[str, Any]:
    """How far the batch run is from a lock-step graph run's bag (same scenario,
    controller, observer, seed): per compared stream (`COMPARED`, the tip poses'
    positions) the max abs difference over the stamps both have and whether the values
    are bit-identical, and the diagnoses (detections, identification stamps and
    classes per joint, from the bag's /diagnostics).

    Returns {"bag", "stamps": {batch, bag, common, missing_in_bag, missing_in_batch},
    "max_abs_diff": {stream: float}, "bit_identical": {stream: bool},
    "max_abs_diff_all", "all_bit_identical", "graph_fallback_steps",
    "diagnosis": {"equal", "batch", "bag"}}. `graph_fallback_steps` > 0: the graph's
    oflc / adaptive controller answered that many states without the estimates (they
    were later than its lock-step wait, `lockstep_estimate_wait_s` of wall time), which
    the engine does not model; the runs differ from the first such step on.
    """
    from sinus_bringup.bag_io import read_messages

    bag = Path(bag_path)
    a = result.arrays
    if not a:
        raise ValueError("compare_with_bag needs the run's arrays (keep_arrays=True)")
    index = {int(t): k for k, t in enumerate(a["stamps"])}
    topics = sorted({topic for topic, _ in COMPARED} | set(_POSES) | {"/diagnostics"})
    recorded: dict[str, dict[int, Any]] = {topic: {} for topic in topics}
    fallbacks = 0
    for topic, _t, msg in read_messages(bag, topics=topics):
        if topic == "/diagnostics":
            fallbacks = max(fallbacks, _fallback_steps(msg))
            continue
        recorded[topic][_stamp(msg)] = msg
    max_diff: dict[str, float] = {}
    identical: dict[str, bool] = {}
    bag_stamps: set[int] = set()
    missing_in_bag: dict[str, int] = {}
    for (topic, channel), name in COMPARED.items():
        msgs = recorded[topic]
        bag_stamps |= set(msgs)
        common = sorted(t for t in msgs if t in index)
        missing_in_bag[f"{topic}"] = len(index) - len(common)
        key = f"{topic}.{channel}"
        if not common:
            max_diff[key], identical[key] = float("nan"), False
            continue
        ours = a[name][[index[t] for t in common]]
        theirs = np.array([np.asarray(getattr(msgs[t], channel), dtype=float) for t in common])
        if theirs.shape != ours.shape:
            max_diff[key], identical[key] = float("inf"), False
            continue
        max_diff[key] = float(np.max(np.abs(ours - theirs)))
        identical[key] = bool(np.array_equal(ours, theirs))
    for topic, name in _POSES.items():
        msgs = recorded[topic]
        common = sorted(t for t in msgs if t in index)
        key = f"{topic}.position"
        if not common:
            max_diff[key], identical[key] = float("nan"), False
            continue
        ours = a[name][[index[t] for t in common], :3, 3]
        theirs = np.array(
            [
                [msgs[t].pose.position.x, msgs[t].pose.position.y, msgs[t].pose.position.z]
                for t in common
            ]
        )
        max_diff[key] = float(np.max(np.abs(ours - theirs)))
        identical[key] = bool(np.array_equal(ours, theirs))
    rec = load_recording(bag)
    bag_events = rec.diagnostics or [JointEvents() for _ in JOINT_NAMES]
    ours_ev, theirs_ev = _events_dict(result.events), _events_dict(bag_events)
    finite = [v for v in max_diff.values() if np.isfinite(v)]
    return {
        "bag": str(bag),
        "stamps": {
            "batch": len(index),
            "bag": len(bag_stamps),
            "common": len(bag_stamps & set(index)),
            "missing_in_bag": missing_in_bag,
            "missing_in_batch": len(bag_stamps - set(index)),
        },
        "max_abs_diff": max_diff,
        "bit_identical": identical,
        "max_abs_diff_all": max(finite) if len(finite) == len(max_diff) else float("inf"),
        "graph_fallback_steps": fallbacks,
        "all_bit_identical": all(identical.values()),
        "diagnosis": {"equal": ours_ev == theirs_ev, "batch": ours_ev, "bag": theirs_ev},
    }


# --- command line ------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.batch", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--scenario", required=True, help="catalogued name or a YAML path")
    parser.add_argument("--controller", default="flc", choices=CONTROLLERS)
    parser.add_argument("--observer", default="ts_rflo", choices=OBSERVERS)
    parser.add_argument("--seed", type=int, default=0, help="seed (the first one with --seeds)")
    parser.add_argument(
        "--seeds",
        type=int,
        default=1,
        metavar="K",
        help="Monte Carlo: K runs on seeds SEED..SEED+K-1, into DIR/seed<N>/",
    )
    parser.add_argument(
        "--jobs", type=int, default=default_jobs(), help="processes for --seeds (default 2)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated seconds (default: the scenario's)"
    )
    parser.add_argument("--rate", type=float, default=500.0, help="control rate [Hz]")
    parser.add_argument("--out", type=Path, required=True, help="directory for the results")
    parser.add_argument(
        "--compare", type=Path, default=None, help="a graph run's bag to compare with"
    )
    a = parser.parse_args(argv)
    if a.seeds < 1 or a.jobs < 1:
        parser.error("--seeds and --jobs must be >= 1")
    if a.compare is not None and a.seeds != 1:
        parser.error("--compare needs a single run (no --seeds)")
    if a.duration is not None and a.duration <= 0:
        parser.error("--duration must be positive")
    if not 10.0 <= a.rate <= 5000.0:
        parser.error("--rate must be within 10..5000 Hz")
    return a


def _print_summary(s: Mapping[str, Any], where: Path) -> None:
    tip = s["tip_error_mm"]
    print(
        f"tip error [mm]: min {tip['min']:.3f}  mean {tip['mean']:.3f}  max {tip['max']:.3f}"
        f"  rms {tip['rms']:.3f}; {s['steps']} steps in {s['wall_time_s']:.1f} s; "
        f"wrote {where / 'summary.json'}"
    )
    for line in fault_lines(s):
        print(line)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        refuse_link(scenario_files.load(a.scenario))  # a bad scenario stops here
        if a.seeds > 1:
            return _monte_carlo(a)
        result = run(a.scenario, a.controller, a.observer, a.seed, a.duration, a.rate)
    except scenario_files.ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result.save(a.out)
    _print_summary(result.summary, a.out)
    if a.compare is not None:
        report = compare_with_bag(result, a.compare)
        (a.out / "compare.json").write_text(json.dumps(report, indent=2) + "\n")
        print(
            f"against {a.compare}: max abs difference {report['max_abs_diff_all']:.3g}, "
            f"bit-identical: {report['all_bit_identical']}, "
            f"diagnoses equal: {report['diagnosis']['equal']}"
        )
    return 0


def _monte_carlo(a: argparse.Namespace) -> int:
    seeds = range(a.seed, a.seed + a.seeds)
    specs = [
        RunSpec(
            a.scenario,
            a.controller,
            a.observer,
            seed,
            a.duration,
            a.rate,
            out=a.out / f"seed{seed}",
        )
        for seed in seeds
    ]
    start = time.monotonic()

    def done(i: int, spec: RunSpec, result: BatchResult) -> None:
        tip = result.summary["tip_error_mm"]
        print(
            f"[batch] seed {spec.seed}: tip error mean {tip['mean']:.3f} mm, max "
            f"{tip['max']:.3f} mm, false alarms {result.summary['false_alarms']} "
            f"({time.monotonic() - start:.0f} s)",
            flush=True,
        )

    results = run_many(specs, a.jobs, on_done=done)
    means = np.array([r.summary["tip_error_mm"]["mean"] for r in results])
    report = {
        "engine": ENGINE,
        "scenario": results[0].summary["scenario"],
        "controller": a.controller,
        "observer": a.observer,
        "seeds": list(seeds),
        "jobs": a.jobs,
        "wall_time_s": time.monotonic() - start,
        "tip_error_mm_mean": {
            "mean": float(means.mean()),
            "min": float(means.min()),
            "max": float(means.max()),
        },
        "runs": [r.summary for r in results],
    }
    (a.out / "runs.json").write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"[batch] {len(results)} runs in {report['wall_time_s']:.1f} s on {a.jobs} processes; "
        f"mean tip error over seeds {means.mean():.3f} mm; wrote {a.out / 'runs.json'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
