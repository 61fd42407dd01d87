"""The batch engine: lock-step runs in one process, without ROS, for sweeps and Monte Carlo.

`run` steps the ring of the graph's node cores (`engine.step.Ring`, built by
`engine.nodes.build_ring` as the nodes build their objects) over a scenario and keeps
every step's values as arrays (`ARRAYS`), the diagnosis events and the injected faults'
truth, and a summary shaped like a graph run's summary.json (`engine: batch`). Message
fields are float64 and stamps integers, so a lock-step run of the graph and this engine
compute the same numbers (`engine.compare.compare_with_bag` measures it on a recorded
run). What the engine does not model: real time, message loss, a node that stops (the
controller's fallback), /diagnostics message timing, the master link (`refuse_link`).

`run_many(specs, jobs)` runs a list of `RunSpec`s on `jobs` processes (sweeps, Monte
Carlo); `run` takes node-parameter overrides per node (`plant`, `diagnosis`, `control`,
`master`: the names of the nodes' ROS parameters, `engine.nodes`). The command line is
`python -m sinus_bringup.batch`.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_bringup import scenario_files
from sinus_bringup.analysis.fdi_score import (
    JointEvents,
    Recording,
    TruthFault,
    events_from_steps,
    score,
)
from sinus_bringup.analysis.summary import error_stats_mm, paired, tip_errors
from sinus_bringup.engine.nodes import build_ring, node_parameters
from sinus_bringup.engine.step import Ring, StepRecord
from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_common.reading import NS_PER_S
from sinus_fdi_observer.diagnosis import DiagnosisStep
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.plugins import observer_plugin
from sinus_ftc_controller.controller_core import CONTROLLERS
from sinus_ftc_controller.plugins import law_plugin
from sinus_robot_sim.faults import FaultInjector
from sinus_robot_sim.kinematics import tip_poses

FloatArray = npt.NDArray[np.float64]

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


#: The `engine` of a batch run's summary.json (a graph run's summary has no such key).
ENGINE = "batch"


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
    parameter names (the nodes' structs, `engine.nodes.node_parameters`), e.g.
    ``control={"kp": [4000.0] * 4}``. `progress(done, total)` is called after each step.
    Raises ScenarioError (also for a scenario with master-link faults, which the engine
    does not model), ValueError (bad option) or the cores' configuration errors.
    """
    wall_start = time.monotonic()
    sc = refuse_link(
        scenario
        if isinstance(scenario, scenario_files.Scenario)
        else scenario_files.load(str(scenario))
    )
    # a name neither built in nor an installed plug-in: PluginError (a ValueError)
    if controller not in CONTROLLERS:
        law_plugin(controller)
    if observer not in OBSERVERS:
        observer_plugin(observer)
    params = node_parameters(
        plant,
        diagnosis,
        control,
        master,
        sc=sc,
        controller=controller,
        observer=observer,
        seed=int(seed),
        rate_hz=rate_hz,
    )
    duration = float(duration_s if duration_s is not None else sc.duration_s)
    if not duration > 0.0:
        raise ValueError(f"duration_s must be positive, got {duration}")
    ring = build_ring(sc, params, duration, master_ahead=True)
    a, steps = _stepped(ring, progress)
    events = events_from_steps(steps)
    truth = _truth(ring.injector, a["stamps"])
    result = BatchResult(summary={}, arrays=a, events=events, truth=truth)
    rec = result.recording()
    fdi = score(rec, events, rec.estimates)
    tracking = _tracking(a)
    result.summary = {
        "engine": ENGINE,
        "scenario": sc.name,
        "controller": controller,
        "observer": observer,
        "mode": "lockstep",
        "seed": int(seed),
        "rate_hz": float(rate_hz),
        "duration_s": duration,
        "steps": ring.n_steps,
        "wall_time_s": time.monotonic() - wall_start,
        **tracking,
        **fdi,
        "parameters": params.as_mappings(),
    }
    return result


def _stepped(
    ring: Ring, progress: Callable[[int, int], None] | None
) -> tuple[dict[str, npt.NDArray[Any]], list[DiagnosisStep]]:
    """Every state of the ring stepped: the per-step arrays (`ARRAYS`, but the tip error)
    and the diagnosis steps."""
    n = ring.n_states
    a: dict[str, npt.NDArray[Any]] = {
        name: np.zeros((n, N_JOINTS))
        for name in ARRAYS
        if name not in ("stamps", "tip_pose", "setpoint_tip_pose", "tip_error")
    }
    a["stamps"] = np.arange(n, dtype=np.int64) * ring.dt_ns
    a["saturated"] = np.zeros((n, N_JOINTS), dtype=bool)
    a["flags"] = np.zeros((n, N_JOINTS), dtype=np.int64)
    a["level"] = np.zeros((n, N_JOINTS), dtype=np.int64)
    a["alpha"][:] = np.nan
    steps: list[DiagnosisStep] = []
    stream = ring.setpoints
    for k in range(n):
        r = ring.step(k)
        _store(a, k, r, setpoint=stream is None)
        steps.append(r.diagnosis)
        if progress is not None:
            progress(k + 1, n)
    _diagnosis_arrays(a, steps)
    # The tip poses the plant and the master publish, for the whole run at once (the
    # master's with its setpoints when they were stepped ahead: runs share them).
    a["tip_pose"] = tip_poses(a["plant_position"])
    if stream is not None:
        a["setpoint_position"] = np.array(stream.position)
        a["setpoint_velocity"] = np.array(stream.velocity)
        a["setpoint_tip_pose"] = np.array(stream.tip_poses())
    else:
        a["setpoint_tip_pose"] = tip_poses(a["setpoint_position"])
    return a, steps


def _store(a: dict[str, npt.NDArray[Any]], k: int, r: StepRecord, *, setpoint: bool) -> None:
    """Step k's values but the diagnosis' (and, unless `setpoint`, the setpoint's) into
    the arrays."""
    a["plant_position"][k] = r.plant_position
    a["plant_velocity"][k] = r.plant_velocity
    a["plant_measured_position"][k] = r.plant_measured.position
    a["plant_measured_velocity"][k] = r.plant_measured.velocity
    a["plant_measured_effort"][k] = r.plant_measured.effort
    a["measured_position"][k] = r.measured.position
    a["measured_velocity"][k] = r.measured.velocity
    a["measured_effort"][k] = r.measured.effort
    if setpoint:
        a["setpoint_position"][k] = r.setpoint.q
        a["setpoint_velocity"][k] = r.setpoint.qd
    a["command"][k] = r.command
    a["gain_scale"][k] = r.gain_scale
    if r.alpha is not None:
        a["alpha"][k] = r.alpha
    a["saturated"][k] = r.saturated
    a["applied_command"][k] = r.applied_command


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


def _tracking(a: dict[str, npt.NDArray[Any]]) -> dict[str, Any]:
    """The tip error (also into `a["tip_error"]`) and the joints' RMS errors of a run."""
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
    return {
        "tip_error_mm": error_stats_mm(errors),
        "tip_error_samples": int(errors.size),
        "joint_rms_error": {name: float(v) for name, v in zip(JOINT_NAMES, joint_rms, strict=True)},
        "joint_rms_error_units": {
            "translation": "m",
            "rotation": "rad",
            "deflection": "rad",
            "gripper": "rad",
        },
    }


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
