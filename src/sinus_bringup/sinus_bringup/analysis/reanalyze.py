"""Offline re-analysis of a recorded run: the diagnosis core replayed on the bag's inputs.

    ./env.sh python -m sinus_bringup.reanalyze BAG [--observer NAME] [--params FILE] --out DIR

BAG is a rosbag2 directory or a run directory holding `bag/` (a bag cut short when its
recorder was killed works too: what it holds is used and how much is said). The
diagnosis core (`sinus_fdi_observer.pipeline.build_core`, no ROS) runs over the recorded
measurements (/slave/measured_js) and commands (/slave/servo_jf), paired as the diagnosis
node pairs them (`pipeline.replay`), and is scored against /fault/truth with the rules of
the run summaries (`fdi_score.score`). Writes

- DIR/summary.json: `faults[]`, `false_alarms`, `false_alarm_events` of the replay, the
  recorded run's tip errors, which observer and which files were used, the in-graph
  diagnosis of the same run for comparison, how far the replay is from the recorded
  /fdi/* streams, and the bag's recovery note;
- DIR/estimates.npz: the recomputed per-step streams by stamp (`stamps` (T,) and (T, 4)
  arrays named as `DiagnosisStep`'s fields: position, velocity, actuator_fault,
  encoder_fault, torque_sensor_fault, residual_*, threshold_*, flags, level).

Parameters: by default those recorded with the run (the diagnosis section of BAG's
run directory's params.yaml; the node's defaults for what it does not set). `--params
FILE` takes either a ROS parameter file (its `diagnosis` or `/**` section: observer,
model, model_file, settings_file, params_file) or a diagnosis settings file in the
format of sinus_fdi_observer's config/diagnosis.yaml. `--observer` overrides the
observer. The replay is open-loop: with an OFLC or adaptive controller the recorded
commands answered the in-graph observer's estimates, so another observer's replay says
what it would have diagnosed on the same inputs, not how that loop would have run.

Exit status 0, or 2 with one line on stderr for bad input (not a bag, missing topics,
an unreadable or invalid parameter, settings or model file).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from sinus_bringup.analysis.fdi_score import (
    Recording,
    estimates_from_steps,
    events_from_steps,
    fault_lines,
    load_recording,
    score,
)
from sinus_bringup.analysis.rundir import (
    Streams,
    open_run,
    read_run_summary,
    read_streams,
    run_directory,
    run_identity,
)
from sinus_bringup.analysis.summary import error_stats_mm, tip_error_text, tip_errors_of_bag
from sinus_bringup.record.bag_io import BagInfo
from sinus_common import contract
from sinus_common import params as structs
from sinus_common.joints import N_JOINTS
from sinus_common.plugins import split_prefixed
from sinus_fdi_observer.builder import observer_parameters
from sinus_fdi_observer.diagnosis import DiagnosisCore, DiagnosisStep
from sinus_fdi_observer.model import default_model_path, load_model
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.pipeline import build_core, replay
from sinus_fdi_observer.plugins import needs_model
from sinus_fdi_observer.settings import default_settings_path, diagnosis_config, read_settings
from sinus_robot_sim.dynamics import load_plant_params

FloatArray = npt.NDArray[np.float64]
NS = 1_000_000_000
#: What the replay needs: the diagnosis node's inputs and the truth it is scored against.
REQUIRED_TOPICS = (
    contract.MEASURED_JS.name,
    contract.SERVO_JF.name,
    contract.PLANT_MEASURED_JS.name,
    contract.FAULT_TRUTH.name,
)
#: The diagnosis node's parameters (fields of `DiagnosisNodeConfig`) that decide what its
#: core computes.
DIAGNOSIS_KEYS = ("observer", "model", "model_file", "settings_file", "params_file")
#: The published per-step streams, as (topic, JointState channel, DiagnosisStep field).
FDI_STREAMS = (
    (contract.FDI_STATE_ESTIMATE.name, "position", "position"),
    (contract.FDI_STATE_ESTIMATE.name, "velocity", "velocity"),
    (contract.FDI_STATE_ESTIMATE.name, "effort", "actuator_fault"),
    (contract.FDI_SENSOR_FAULT_ESTIMATE.name, "position", "encoder_fault"),
    (contract.FDI_SENSOR_FAULT_ESTIMATE.name, "effort", "torque_sensor_fault"),
    (contract.FDI_RESIDUALS.name, "position", "residual_position"),
    (contract.FDI_RESIDUALS.name, "velocity", "residual_sensor"),
    (contract.FDI_RESIDUALS.name, "effort", "residual_torque"),
    (contract.FDI_THRESHOLDS.name, "position", "threshold_position"),
    (contract.FDI_THRESHOLDS.name, "velocity", "threshold_sensor"),
    (contract.FDI_THRESHOLDS.name, "effort", "threshold_torque"),
)
#: Every (T, 4) array of estimates.npz (the published ones, the fault threshold, flags).
STEP_FIELDS = (*(f for _, _, f in FDI_STREAMS), "threshold_fault", "sensor_fault_estimate")
REPRODUCTION_TOLERANCE = 1e-9


class InputError(ValueError):
    """Bad input for a command of this module: reported as one line, exit status 2."""


# --- the diagnosis parameters ---------------------------------------------------------------


@dataclass(frozen=True)
class DiagnosisSetup:
    """What the diagnosis core is built from, and where each part was decided."""

    observer: str
    settings_file: Path
    model_file: Path
    model: str
    params_file: Path
    source: str
    # a plug-in observer's parameter struct (its <name>.<parameter> values), else None
    observer_params: Any = None

    def describe(self) -> dict[str, Any]:
        def file(path: Path) -> dict[str, str]:
            try:
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
            except OSError:
                digest = ""
            return {"path": str(path), "sha256": digest}

        return {
            "observer": self.observer,
            "model": self.model,
            "settings_file": file(self.settings_file),
            "model_file": file(self.model_file),
            "params_file": file(self.params_file),
            "source": self.source,
            **(
                {"observer_parameters": structs.to_mapping(self.observer_params)}
                if self.observer_params is not None
                else {}
            ),
        }


def _load_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: not valid YAML: {first}") from None


def is_ros_parameter_file(data: Any) -> bool:
    """Is this YAML mapping a ROS 2 parameter file (node: {ros__parameters: {...}})?"""
    return isinstance(data, dict) and any(
        isinstance(v, dict) and "ros__parameters" in v for v in data.values()
    )


def diagnosis_parameters(data: dict[str, Any], where: Path) -> dict[str, Any]:
    """The diagnosis node's section of a ROS parameter file (`diagnosis`, `/diagnosis` or
    `/**`, merged in that order of precedence), only the keys that shape its core."""
    merged: dict[str, Any] = {}
    found = False
    for key in ("/**", "/diagnosis", "diagnosis"):
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            found = True
            merged.update(section["ros__parameters"])
    if not found:
        raise InputError(f"{where}: no 'diagnosis' (or '/**') section with ros__parameters")
    # and a plug-in observer's own parameters (<name>.<parameter>), checked with the
    # observer finally chosen (resolve_setup)
    out = {k: merged[k] for k in merged if k in DIAGNOSIS_KEYS or "." in k}
    _diagnosis_struct(out, str(where))  # checked as the node checks them
    return out


def resolve_setup(
    run_dir: Path, observer: str | None, params: Path | None
) -> tuple[DiagnosisSetup, str]:
    """The setup of the replay and the observer the run itself used ("" if unknown).

    Recorded parameters first (run_dir/params.yaml), then `params` (a ROS parameter
    file or a diagnosis settings file), then `observer`; whatever none of them sets is the
    diagnosis node's default.
    """
    chosen: dict[str, Any] = {}
    sources = []
    recorded_file = run_dir / "params.yaml"
    if recorded_file.is_file():
        data = _load_yaml(recorded_file)
        if is_ros_parameter_file(data):
            chosen.update(diagnosis_parameters(data, recorded_file))
            sources.append(f"recorded {recorded_file}")
            # The orchestration copies the files into RUN_DIR/config/; a run directory
            # that was moved still finds its own copies there.
            for key in ("settings_file", "model_file", "params_file"):
                recorded_path = Path(str(chosen.get(key) or ""))
                moved = run_dir / "config" / recorded_path.name
                if chosen.get(key) and not recorded_path.is_file() and moved.is_file():
                    chosen[key] = str(moved)
    recorded_observer = str(chosen.get("observer", ""))
    if not recorded_observer:
        recorded_observer = str(read_run_summary(run_dir).get("observer", ""))
        if recorded_observer:
            chosen["observer"] = recorded_observer
    if params is not None:
        data = _load_yaml(params)
        if is_ros_parameter_file(data):
            chosen.update(diagnosis_parameters(data, params))
            sources.append(f"--params {params} (ROS parameter file)")
        else:
            read_settings(params)  # a mapping, or a SettingsError naming the file
            chosen["settings_file"] = str(params)
            sources.append(f"--params {params} (diagnosis settings file)")
    if observer is not None:
        chosen["observer"] = observer
        sources.append(f"--observer {observer}")
    config = _diagnosis_struct({k: v for k, v in chosen.items() if v}, "")
    _, plugin_values = split_prefixed(chosen, f"{config.observer}.")
    setup = DiagnosisSetup(
        observer=config.observer,
        settings_file=Path(config.settings_file or default_settings_path()),
        model_file=Path(config.model_file or default_model_path()),
        model=config.model,
        params_file=Path(config.params_file or _default_plant_file()),
        source="; ".join(sources) or "the diagnosis node's defaults",
        observer_params=observer_parameters(config, plugin_values),
    )
    diagnosis_config(setup.settings_file, setup.observer)  # validate now, naming the file
    return setup, recorded_observer


def _diagnosis_struct(values: dict[str, Any], where: str) -> DiagnosisNodeConfig:
    """The diagnosis node's struct of `values` (its core-shaping keys), checked as the
    node checks them, or InputError "WHERE: diagnosis.PARAMETER: what is wrong"."""
    try:
        return structs.from_mapping(
            DiagnosisNodeConfig, {k: v for k, v in values.items() if k in DIAGNOSIS_KEYS}
        )
    except structs.ParameterError as exc:
        problem = str(exc).removeprefix("parameter ")
        raise InputError(f"{where}: diagnosis.{problem}" if where else problem) from None


def _default_plant_file() -> str:
    from sinus_robot_sim.slave import default_plant_file

    return str(default_plant_file())


# --- replay ---------------------------------------------------------------------------------


def make_core(setup: DiagnosisSetup) -> DiagnosisCore:
    """The diagnosis core `setup` describes (its files read and validated)."""
    return build_core(
        setup.observer,
        setup.settings_file,
        setup.model_file,
        load_plant_params(setup.params_file),
        setup.model,
        identified=load_model(setup.model_file) if needs_model(setup.observer) else None,
        observer_params=setup.observer_params,
    )


def replay_recording(
    rec: Recording, setup: DiagnosisSetup, core: DiagnosisCore | None = None
) -> list[DiagnosisStep]:
    """The diagnosis core of `setup` (or `core`, fresh) run over a recording's measurements
    and commands, paired as the node pairs them."""
    core = core if core is not None else make_core(setup)
    return list(
        replay(
            core, rec.stamps, rec.measured, rec.measured_velocity, rec.measured_effort, rec.commands
        )
    )


def step_arrays(steps: Sequence[DiagnosisStep]) -> dict[str, npt.NDArray[Any]]:
    """The per-step streams of a replay: `stamps` (T,) and each STEP_FIELDS array (T, 4),
    `flags` (T, 4) and the /diagnostics level of each joint `level` (T, 4)."""
    out: dict[str, npt.NDArray[Any]] = {"stamps": np.array([s.t_ns for s in steps], dtype=np.int64)}
    for name in STEP_FIELDS:
        out[name] = np.array([getattr(s, name) for s in steps], dtype=float).reshape(-1, N_JOINTS)
    out["flags"] = np.array([s.flags for s in steps], dtype=np.int64).reshape(-1, N_JOINTS)
    out["level"] = np.array([[v.level for v in s.verdicts] for s in steps], dtype=np.int64).reshape(
        -1, N_JOINTS
    )
    return out


def read_fdi_streams(bag: Path) -> dict[str, dict[int, FloatArray]]:
    """The recorded /fdi/* streams by DiagnosisStep field name, then by header stamp."""
    return fdi_streams_of(read_streams(bag, sorted({topic for topic, _, _ in FDI_STREAMS})))


def fdi_streams_of(streams: Streams) -> dict[str, dict[int, FloatArray]]:
    """`read_fdi_streams` of streams already read."""
    return {field: streams.joint(topic).by_stamp(channel) for topic, channel, field in FDI_STREAMS}


def compare_with_recorded(
    arrays: dict[str, npt.NDArray[Any]], recorded: dict[str, dict[int, FloatArray]]
) -> dict[str, Any]:
    """How far the replay is from the recorded streams: per field, the largest absolute
    difference over the stamps both have, and how many stamps that was."""
    stamps = [int(t) for t in arrays["stamps"]]
    diffs: dict[str, float | None] = {}
    compared: dict[str, int] = {}
    for field, by_stamp in recorded.items():
        rows = [k for k, t in enumerate(stamps) if t in by_stamp]
        compared[field] = len(rows)
        if not rows:
            diffs[field] = None
            continue
        mine = arrays[field][rows]
        theirs = np.array([by_stamp[stamps[k]] for k in rows])
        diffs[field] = float(np.max(np.abs(mine - theirs)))
    known = [d for d in diffs.values() if d is not None]
    return {
        "compared_steps": compared,
        "max_abs_difference": diffs,
        "reproduced": bool(known) and max(known) <= REPRODUCTION_TOLERANCE,
        "tolerance": REPRODUCTION_TOLERANCE,
    }


# --- the command ----------------------------------------------------------------------------


def open_bag(path: Path, needed: Sequence[str], needed_by: str) -> tuple[Path, BagInfo]:
    """The bag directory of `path` and its BagInfo, with `needed` topics present.

    Raises InputError for a missing path, BagError (one line) if it is not a bag or lacks
    a needed topic.
    """
    if not path.exists():
        raise InputError(f"{path}: no such bag or run directory")
    run = open_run(path, needed, needed_by)
    return run.bag, run.info


def reanalyze(
    path: Path,
    out: Path,
    observer: str | None = None,
    params: Path | None = None,
) -> dict[str, Any]:
    """Replay, score and write DIR/summary.json and DIR/estimates.npz; the summary."""
    started = time.monotonic()
    bag, info = open_bag(path, REQUIRED_TOPICS, "re-analysis")
    run_dir = run_directory(bag)
    setup, recorded_observer = resolve_setup(run_dir, observer, params)
    core = make_core(setup)  # a bad model or plant file fails before the bag is read
    rec = load_recording(bag)
    if rec.stamps.size == 0:
        raise InputError(
            f"{bag}: no measurement has both {REQUIRED_TOPICS[0]} and {REQUIRED_TOPICS[2]}"
        )
    steps = replay_recording(rec, setup, core)
    arrays = step_arrays(steps)
    estimates = estimates_from_steps(steps)
    fdi = score(rec, events_from_steps(steps), estimates)
    recorded_fdi = None
    if rec.diagnostics is not None:
        recorded_fdi = score(rec, rec.diagnostics, rec.estimates)
    comparison = None
    if contract.FDI_STATE_ESTIMATE.name in info.topics:
        comparison = compare_with_recorded(arrays, read_fdi_streams(bag))
    tip = tip_errors_of_bag(bag)
    summary: dict[str, Any] = {
        "reanalysis": True,
        **run_identity(run_dir),
        "observer": setup.observer,
        "recorded_observer": recorded_observer or None,
        "parameters": setup.describe(),
        "bag": str(bag),
        "recovery_note": info.recovery_note,
        "truncated": bool(info.truncated),
        "steps": int(rec.stamps.size),
        "duration_s": float(rec.stamps[-1] - rec.stamps[0]) / NS if rec.stamps.size else 0.0,
        "tip_error_mm": error_stats_mm(tip),
        "tip_error_samples": int(tip.size),
        "messages": dict(sorted(info.counts.items())),
        **fdi,
        "recorded_diagnosis": recorded_fdi,
        "recorded_comparison": comparison,
        "estimates": "estimates.npz",
        "replay": (
            "open loop on the recorded measurements and commands; tip errors are the "
            "recorded run's (the controller in the loop used the in-graph observer "
            f"{recorded_observer or 'unknown'})"
        ),
        "wall_time_s": time.monotonic() - started,
    }
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "estimates.npz", **arrays)  # type: ignore[arg-type]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def print_summary(summary: dict[str, Any], out: Path) -> None:
    tip = summary["tip_error_mm"]
    print(
        f"observer {summary['observer']} ({summary['parameters']['source']}), "
        f"{summary['steps']} steps replayed"
    )
    for line in fault_lines(summary):
        print(line)
    print(f"recorded tip error [mm]: {tip_error_text(tip)}")
    comparison = summary["recorded_comparison"]
    if comparison is not None:
        known = [d for d in comparison["max_abs_difference"].values() if d is not None]
        largest = max(known, default=float("nan"))
        recorded = summary["recorded_observer"] or "the in-graph observer"
        if comparison["reproduced"]:
            print(f"reproduces the recorded /fdi/* streams ({recorded}): within {largest:.3g}")
        elif summary["observer"] == summary["recorded_observer"]:
            print(f"differs from the recorded /fdi/* streams ({recorded}) by up to {largest:.3g}")
        else:
            print(f"the in-graph {recorded}'s /fdi/* streams differ by up to {largest:.3g}")
    print(f"wrote {out / 'summary.json'} and {out / 'estimates.npz'}")


def error_line(exc: BaseException) -> str:
    """One line saying what is wrong with the input (the file named where there is one)."""
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
