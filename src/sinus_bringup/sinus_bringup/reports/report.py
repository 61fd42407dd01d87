"""Figures of recorded runs in the style of the paper's Figs. 8-24, and an index page.

    ./env.sh python -m sinus_bringup.report RUN_DIR [RUN_DIR ...] --out DIR \
        [--observers flo rflo ...] [--horizon 25] [--model FILE]

Each RUN_DIR is a run directory of the orchestration (or its `bag/`, or a bag cut short
when its recorder was killed: what it holds is used and how much is said). Per run, the
figures its recorded topics allow (PNG, matplotlib's Agg backend):

- `model_fit.png` (Figs. 8-9): the measured joint positions against the H-step
  predictions of the identified ARX, ARX-Laguerre and fuzzy ARX-Laguerre models
  (sinus_fdi_observer's config/model.yaml, or --model's) on the recorded
  commands, and their errors, with nrmse_1 / nrmse_h over the run;
  /slave/measured_js, /slave/servo_jf;
- `fault_estimates.png` (Fig. 10): the diagnosis node's actuator, encoder and
  torque-sensor fault estimates against the true faults (the bridge's two sides) and the
  estimation error, on the faulty joints (all joints in a healthy run); /fdi/state_estimate,
  /fdi/sensor_fault_estimate, /slave/measured_js, /slave/plant/measured_js,
  /slave/servo_jf, /slave/plant/servo_jf (+ /fault/truth for the onsets);
- `residuals.png` (Figs. 11-12, 14-17): each joint's residuals (O_u's and O_tau's output
  errors, the torque channel) against their thresholds, fault onsets, detection and
  identification marked; /fdi/residuals, /fdi/thresholds (+ /diagnostics, /fault/truth);
- `tip_path.png` (Figs. 18-23 b): the tip's path in XYZ, desired against actual, and
  each axis over time; `tip_error.png` (Figs. 18-23 a): the tip error and its RMS over
  time; /slave/plant/measured_cp, /master/setpoint_cp;

and over all runs `tip_error_bars.png` (Fig. 24): min / mean / max tip error per run,
labelled with the scenario and controller of its summary.json. `--observers` replays more
observers offline on each run (`sinus_bringup.reanalyze`) and draws their estimates and
residuals beside the recorded ones, as the paper compares FLO, RFLO and T-S fuzzy RFLO.

DIR/index.html (self-contained, relative links) shows the figures with each run's
summary; a figure whose topics a bag lacks is skipped, and the index and stdout say so.
Exit status 0, or 2 with one line on stderr for bad input (not a bag, a bag none of the
figures can be drawn from, an unreadable model file).
"""

from __future__ import annotations

import html
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_bringup.analysis.fdi_score import (
    JointEvents,
    Recording,
    recording_from_streams,
    true_fault_values,
)
from sinus_bringup.analysis.reanalyze import (
    InputError,
    fdi_streams_of,
    open_bag,
    replay_recording,
    resolve_setup,
    step_arrays,
)
from sinus_bringup.analysis.rundir import (
    Streams,
    read_run_summary,
    read_streams,
    recorded_parameter,
    run_directory,
)
from sinus_bringup.analysis.summary import error_stats_mm, paired
from sinus_bringup.record.bag_io import BagInfo
from sinus_bringup.reports.cells import cell
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_fdi_observer.identification import Segment, evaluate_all, evaluation_segments
from sinus_fdi_observer.model import (
    DEFAULT_HORIZON,
    MODEL_KINDS,
    IdentifiedModel,
    default_model_path,
    load_model,
)

FloatArray = npt.NDArray[np.float64]
NS = 1_000_000_000
POSITION_UNITS = ("m", "rad", "rad", "rad")
MODEL_LABELS = {
    "arx": "ARX",
    "arx_laguerre": "ARX-Laguerre",
    "fuzzy_arx_laguerre": "fuzzy ARX-Laguerre",
}
OBSERVER_LABELS = {
    "flo": "FLO",
    "rflo": "RFLO",
    "ts_rflo": "T-S fuzzy RFLO",
    "gmo": "momentum (GMO)",
}
# (channel of true_fault_values / estimates, label)
FAULT_CHANNELS = (
    ("actuator", "actuator fault"),
    ("encoder", "encoder fault"),
    ("torque_sensor", "torque-sensor fault"),
)
# (DiagnosisStep residual field, threshold field, label)
RESIDUAL_CHANNELS = (
    ("residual_position", "threshold_position", "position residual (O_u output error)"),
    ("residual_sensor", "threshold_sensor", "sensor residual (O_tau output error)"),
    ("residual_torque", "threshold_torque", "torque residual (torque sensor - command)"),
)
RMS_WINDOW_S = 0.1

#: Which topics each per-run figure needs; the optional ones only add marks.
FIGURES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "model_fit": ((contract.MEASURED_JS.name, contract.SERVO_JF.name), ()),
    "fault_estimates": (
        (
            contract.FDI_STATE_ESTIMATE.name,
            contract.FDI_SENSOR_FAULT_ESTIMATE.name,
            contract.MEASURED_JS.name,
            contract.PLANT_MEASURED_JS.name,
            contract.SERVO_JF.name,
            contract.PLANT_SERVO_JF.name,
        ),
        (contract.FAULT_TRUTH.name,),
    ),
    "residuals": (
        (contract.FDI_RESIDUALS.name, contract.FDI_THRESHOLDS.name),
        (contract.DIAGNOSTICS.name, contract.FAULT_TRUTH.name),
    ),
    "tip_path": ((contract.PLANT_MEASURED_CP.name, contract.MASTER_SETPOINT_CP.name), ()),
    "tip_error": ((contract.PLANT_MEASURED_CP.name, contract.MASTER_SETPOINT_CP.name), ()),
}
FIGURE_TITLES = {
    "model_fit": "Measured and estimated joint positions: ARX, ARX-Laguerre, fuzzy ARX-Laguerre",
    "fault_estimates": "Fault estimates against the true faults",
    "residuals": "Residuals against thresholds, detection and identification",
    "tip_path": "End-effector path in XYZ, desired and actual",
    "tip_error": "End-effector position error and its RMS",
    "tip_error_bars": "Tip position error min / mean / max per run",
}


def plan_figures(topics: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """The per-run figures a bag with `topics` allows, and why each other one is skipped."""
    have = set(topics)
    possible, skipped = [], {}
    for name, (needed, _optional) in FIGURES.items():
        missing = [t for t in needed if t not in have]
        if missing:
            skipped[name] = "the bag has no " + ", ".join(missing)
        else:
            possible.append(name)
    return possible, skipped


def paper_figure(name: str, condition: str, controller: str) -> str:
    """The paper's figure(s) a figure of a run in `condition` under `controller` echoes."""
    if name == "model_fit":
        return "Fig. 8" if condition == "normal" else "Fig. 9"
    if name == "fault_estimates":
        return "Fig. 10"
    if name == "residuals":
        return {
            "normal": "Fig. 14",
            "actuator": "Figs. 12, 15",
            "sensor": "Fig. 16",
            "actuator_sensor": "Figs. 11, 17",
        }[condition]
    if name in ("tip_path", "tip_error"):
        if condition != "normal" and controller in ("oflc", "adaptive"):
            return "Figs. 22-23"
        return {"normal": "Fig. 18", "actuator": "Fig. 19", "sensor": "Fig. 20"}.get(
            condition, "Fig. 21"
        )
    return "Fig. 24"


def condition_of(rec: Recording | None) -> str:
    """normal, actuator, sensor or actuator_sensor: the classes of the run's injected faults."""
    classes = sorted({f.fault_class for f in rec.truth}) if rec is not None else []
    if not classes:
        return "normal"
    return "actuator_sensor" if len(classes) == 2 else classes[0]


def moving_rms(values: FloatArray, window: int) -> FloatArray:
    """RMS over the last `window` samples (fewer at the start), same length as `values`."""
    if values.size == 0:
        return np.zeros(0)
    w = max(1, int(window))
    csum = np.concatenate([[0.0], np.cumsum(values.astype(float) ** 2)])
    k = np.arange(1, values.size + 1)
    lo = np.maximum(0, k - w)
    out: FloatArray = np.sqrt((csum[k] - csum[lo]) / (k - lo))
    return out


def cumulative_rms(values: FloatArray) -> FloatArray:
    """RMS of the samples up to each one (the run's RMS so far)."""
    if values.size == 0:
        return np.zeros(0)
    out: FloatArray = np.sqrt(np.cumsum(values.astype(float) ** 2) / np.arange(1, values.size + 1))
    return out


# --- the data of one run --------------------------------------------------------------------


@dataclass
class Overlay:
    """One observer's per-step streams drawn on a run's figures (recorded or replayed)."""

    label: str
    stamps: npt.NDArray[np.int64]
    arrays: dict[str, FloatArray]


@dataclass
class RunData:
    """What the figures of one run are drawn from."""

    run_dir: Path
    bag: Path
    info: BagInfo
    summary: dict[str, Any]
    recording: Recording | None = None
    overlays: list[Overlay] = field(default_factory=list)
    tip_stamps: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    tip_actual: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    tip_desired: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    # The models' inputs: measurement stamps, positions (T, 4), commands by stamp.
    input_stamps: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    input_positions: FloatArray = field(default_factory=lambda: np.zeros((0, N_JOINTS)))
    input_commands: dict[int, FloatArray] = field(default_factory=dict)

    @property
    def condition(self) -> str:
        return condition_of(self.recording)

    @property
    def controller(self) -> str:
        return str(self.summary.get("controller") or _recorded_param(self.run_dir, "controller"))

    @property
    def scenario(self) -> str:
        if self.summary.get("scenario"):
            return str(self.summary["scenario"])
        scenario_file = _recorded_param(self.run_dir, "scenario_file", node="bridge")
        return Path(scenario_file).stem if scenario_file else self.run_dir.name

    def label(self) -> str:
        seed = self.summary.get("seed")
        parts = [self.scenario] + ([self.controller] if self.controller else [])
        if self.summary.get("observer"):
            parts.append(str(self.summary["observer"]))
        return " / ".join(parts) + ("" if seed is None else f", seed {seed}")


def _recorded_param(run_dir: Path, key: str, node: str = "controller") -> str:
    return recorded_parameter(run_dir, node, key)


def read_tip(streams: Streams) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
    """Stamps, actual tip (/slave/plant/measured_cp) and desired tip (/master/setpoint_cp)
    [m] of a run, paired as the summaries pair them (`summary.paired`)."""
    actual = streams.pose(contract.PLANT_MEASURED_CP.name).by_stamp()
    desired = streams.pose(contract.MASTER_SETPOINT_CP.name).by_stamp()
    if not actual or not desired:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
    a, w = paired(actual, desired)
    t_actual = np.array(sorted(actual), dtype=np.int64)
    stamps = t_actual[t_actual >= min(desired)]
    return stamps, a.reshape(-1, 3), w.reshape(-1, 3)


def open_run(path: Path) -> tuple[Path, BagInfo]:
    """The bag of a run and its BagInfo; InputError when no figure can be drawn from it."""
    bag, info = open_bag(path, (), "the report")
    possible, _ = plan_figures(list(info.topics))
    if not possible:
        needed = sorted({t for need, _ in FIGURES.values() for t in need})
        raise InputError(
            f"{bag}: none of the figures can be drawn: the bag has "
            f"{', '.join(sorted(info.topics)) or 'no topics'}; they need some of "
            + ", ".join(needed)
        )
    return bag, info


def read_positions(streams: Streams) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """Stamps and measured joint positions (T, 4) of /slave/measured_js, in stamp order."""
    by_stamp = streams.joint(contract.MEASURED_JS.name).by_stamp("position")
    stamps = np.array(sorted(by_stamp), dtype=np.int64)
    return stamps, np.array([by_stamp[int(t)] for t in stamps]).reshape(-1, N_JOINTS)


def load_run(path: Path, observers: Sequence[str]) -> RunData:
    """Read one run (bag and run files, the bag in one pass) and replay `observers` on it."""
    bag, info = open_run(path)
    run_dir = run_directory(bag)
    data = RunData(run_dir, bag, info, read_run_summary(run_dir))
    streams = read_streams(bag)
    if contract.MEASURED_JS.name in info.topics:
        data.recording = recording_from_streams(streams)
        rec = data.recording
        if contract.PLANT_MEASURED_JS.name in info.topics:
            data.input_stamps, data.input_positions = rec.stamps, rec.measured
        else:  # load_recording keeps the steps the plant reported too: none here
            data.input_stamps, data.input_positions = read_positions(streams)
        data.input_commands = rec.commands
    observer = str(
        data.summary.get("observer") or _recorded_param(run_dir, "observer", "diagnosis")
    )
    if (
        contract.FDI_RESIDUALS.name in info.topics
        or contract.FDI_STATE_ESTIMATE.name in info.topics
    ):
        data.overlays.append(recorded_overlay(fdi_streams_of(streams), observer))
    if data.recording is not None and data.recording.stamps.size and observers:
        for name in observers:
            if name == observer and data.overlays:
                continue  # the recorded streams are this observer's
            setup, _ = resolve_setup(run_dir, name, None)
            arrays = step_arrays(replay_recording(data.recording, setup))
            stamps = arrays.pop("stamps")
            label = f"{OBSERVER_LABELS.get(name, name)} (replayed)"
            data.overlays.append(Overlay(label, stamps, arrays))
    if contract.PLANT_MEASURED_CP.name in info.topics:
        data.tip_stamps, data.tip_actual, data.tip_desired = read_tip(streams)
    return data


def recorded_overlay(streams: dict[str, dict[int, FloatArray]], observer: str) -> Overlay:
    """The recorded /fdi/* streams (`reanalyze.fdi_streams_of`) as one overlay, on the union
    of their stamps (NaN where a stream has none)."""
    stamps = np.array(sorted(set().union(*(set(v) for v in streams.values()))), dtype=np.int64)
    nan = np.full(N_JOINTS, np.nan)
    arrays = {
        name: np.array([by.get(int(t), nan) for t in stamps]).reshape(-1, N_JOINTS)
        for name, by in streams.items()
    }
    label = f"{OBSERVER_LABELS.get(observer, observer or 'diagnosis node')} (recorded)"
    return Overlay(label, stamps, arrays)


# --- figures (plain arrays in, a PNG out) -----------------------------------------------------


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path, title: str = "", bottom: float = 0.0) -> None:
    """Lay out (leaving room for the title above), write the PNG and free the figure."""
    top = 1.0
    if title:
        fig.suptitle(title)
        top = 1.0 - 0.45 / fig.get_figheight()
    fig.tight_layout(rect=(0.0, bottom, 1.0, top))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _seconds(stamps: npt.NDArray[np.int64]) -> FloatArray:
    return np.asarray(stamps, dtype=float) / NS


def _mark_events(
    ax: Any,
    onsets_s: Sequence[float],
    detected_s: Sequence[float] = (),
    identified: Sequence[tuple[float, str]] = (),
) -> None:
    for t in onsets_s:
        ax.axvline(t, color="0.4", linestyle=":", linewidth=1.0)
    for t in detected_s:
        ax.axvline(t, color="tab:orange", linestyle="--", linewidth=1.0)
    for t, what in identified:
        ax.axvline(t, color="tab:red", linewidth=1.0)
        ax.annotate(
            what.replace("_", "+"),
            (t, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -10),
            textcoords="offset points",
            fontsize=7,
            color="tab:red",
        )


def figure_model_fit(
    path: Path,
    stamps: npt.NDArray[np.int64],
    measured: FloatArray,
    predictions: dict[str, FloatArray],
    fits: dict[str, tuple[FloatArray, FloatArray]],
    horizon: int,
    title: str,
) -> None:
    """Figs. 8-9: (a) measured and estimated position per joint, (b) estimation error.

    predictions[kind] (T, 4) are the models' H-step predictions (NaN where none);
    fits[kind] = (nrmse_1 (4,), nrmse_h (4,)).
    """
    plt = _pyplot()
    t = _seconds(stamps)
    fig, axes = plt.subplots(N_JOINTS, 2, figsize=(12, 2.3 * N_JOINTS), sharex=True, squeeze=False)
    colors = {"arx": "tab:blue", "arx_laguerre": "tab:green", "fuzzy_arx_laguerre": "tab:red"}
    for j, name in enumerate(JOINT_NAMES):
        ax, err = axes[j]
        ax.plot(t, measured[:, j], color="black", linewidth=1.4, label="measured")
        for kind, pred in predictions.items():
            n1, nh = fits.get(kind, (np.full(N_JOINTS, np.nan), np.full(N_JOINTS, np.nan)))
            label = f"{MODEL_LABELS.get(kind, kind)} (nrmse_1 {n1[j]:.3f}, nrmse_h {nh[j]:.3f})"
            style = "--" if kind == "fuzzy_arx_laguerre" else "-"
            ax.plot(t, pred[:, j], style, color=colors.get(kind), linewidth=0.9, label=label)
            err.plot(t, measured[:, j] - pred[:, j], style, color=colors.get(kind), linewidth=0.8)
        ax.set_ylabel(f"{name} [{POSITION_UNITS[j]}]")
        err.set_ylabel(f"error [{POSITION_UNITS[j]}]")
        ax.legend(fontsize=6, loc="best")
        ax.grid(alpha=0.3)
        err.grid(alpha=0.3)
    axes[0][0].set_title(f"(a) measured and estimated position ({horizon}-step prediction)")
    axes[0][1].set_title("(b) error of estimated position")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    _save(plt, fig, path, title)


def figure_fault_estimates(
    path: Path,
    stamps: npt.NDArray[np.int64],
    truth: dict[str, FloatArray],
    overlays: Sequence[Overlay],
    joints: Sequence[int],
    onsets_s: dict[int, list[float]],
    title: str,
) -> None:
    """Fig. 10: per joint and channel, (a) fault estimates against the true fault, (b) the
    estimation error. truth[channel] (T, 4) by `stamps`; each overlay's arrays hold
    actuator_fault, encoder_fault, torque_sensor_fault by its own stamps; onsets_s by joint."""
    plt = _pyplot()
    t = _seconds(stamps)
    rows = 2 * max(1, len(joints))
    fig, axes = plt.subplots(
        rows, len(FAULT_CHANNELS), figsize=(14, 2.1 * rows + 1), sharex=True, squeeze=False
    )
    for r, j in enumerate(joints):
        for c, (channel, label) in enumerate(FAULT_CHANNELS):
            unit = POSITION_UNITS[j] if channel == "encoder" else "N·m"
            ax, err = axes[2 * r][c], axes[2 * r + 1][c]
            ax.plot(t, truth[channel][:, j], color="black", linewidth=1.6, label="true fault")
            for k, ov in enumerate(overlays):
                est_name = f"{channel}_fault"
                if est_name not in ov.arrays:
                    continue
                t_ov = _seconds(ov.stamps)
                est = ov.arrays[est_name][:, j]
                ax.plot(t_ov, est, linewidth=0.9, label=ov.label, zorder=3 if k == 0 else 2)
                err.plot(t_ov, est - np.interp(t_ov, t, truth[channel][:, j]), linewidth=0.8)
            _mark_events(ax, onsets_s.get(j, []))
            _mark_events(err, onsets_s.get(j, []))
            ax.set_ylabel(f"{JOINT_NAMES[j]} [{unit}]", fontsize=8)
            err.set_ylabel(f"error [{unit}]", fontsize=8)
            ax.grid(alpha=0.3)
            err.grid(alpha=0.3)
            if r == 0:
                ax.set_title(f"{label}: (a) estimate and true fault, (b) error", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    _save(plt, fig, path, title)


def figure_residuals(
    path: Path,
    overlays: Sequence[Overlay],
    events: list[JointEvents] | None,
    onsets_s: dict[int, list[float]],
    title: str,
) -> None:
    """Figs. 11-12, 14-17: per joint (columns) and channel (rows) the residual and its
    threshold (±), fault onsets (grey dotted), detection (orange dashed) and
    identification (red, with the class) from the recorded /diagnostics."""
    plt = _pyplot()
    fig, axes = plt.subplots(
        len(RESIDUAL_CHANNELS), N_JOINTS, figsize=(16, 8.5), sharex=True, squeeze=False
    )
    colors = ["tab:blue", "tab:green", "tab:purple", "tab:brown"]
    for r, (residual, threshold, label) in enumerate(RESIDUAL_CHANNELS):
        for j, name in enumerate(JOINT_NAMES):
            ax = axes[r][j]
            for k, ov in enumerate(overlays):
                if residual not in ov.arrays:
                    continue
                t = _seconds(ov.stamps)
                color = colors[k % len(colors)]
                z = 3 if k == 0 else 2  # the first overlay (the recorded one) on top
                ax.plot(
                    t,
                    ov.arrays[residual][:, j],
                    color=color,
                    linewidth=0.8,
                    label=ov.label,
                    zorder=z,
                )
                if threshold in ov.arrays:
                    th = ov.arrays[threshold][:, j]
                    ax.plot(t, th, "--", color=color, linewidth=0.8, alpha=0.8)
                    ax.plot(t, -th, "--", color=color, linewidth=0.8, alpha=0.8)
            ev = events[j] if events is not None else None
            _mark_events(
                ax,
                onsets_s.get(j, []),
                [d / NS for d in ev.detections] if ev is not None else [],
                (
                    [(ev.identified_ns / NS, ev.identified_as)]
                    if ev is not None and ev.identified_ns is not None
                    else []
                ),
            )
            unit = "N·m" if residual == "residual_torque" else POSITION_UNITS[j]
            ax.set_ylabel(f"[{unit}]", fontsize=8)
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(name)
            if j == 0:
                ax.set_ylabel(f"{label}\n[{unit}]", fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(
            [*handles, plt.Line2D([], [], color="0.3", linestyle="--")],
            [*labels, "± threshold"],
            loc="lower center",
            ncol=len(labels) + 1,
            fontsize=8,
        )
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    _save(plt, fig, path, title, bottom=0.04)


def figure_tip_path(
    path: Path,
    stamps: npt.NDArray[np.int64],
    actual: FloatArray,
    desired: FloatArray,
    title: str,
) -> None:
    """Figs. 18-23 (b): the tip path in XYZ [mm], desired and actual, and each axis."""
    plt = _pyplot()
    t = _seconds(stamps)
    a, d = 1000.0 * actual, 1000.0 * desired
    fig = plt.figure(figsize=(13, 6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.plot(d[:, 0], d[:, 1], d[:, 2], color="black", linewidth=1.4, label="desired")
    ax3.plot(a[:, 0], a[:, 1], a[:, 2], "--", color="tab:red", linewidth=1.0, label="actual")
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.legend(fontsize=8)
    ax3.set_title("end-effector path")
    for i, axis in enumerate("xyz"):
        ax = fig.add_subplot(3, 2, 2 * (i + 1))
        ax.plot(t, d[:, i], color="black", linewidth=1.2, label="desired")
        ax.plot(t, a[:, i], "--", color="tab:red", linewidth=0.9, label="actual")
        ax.set_ylabel(f"{axis} [mm]")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7, loc="best")
        if i == 2:
            ax.set_xlabel("time [s]")
    _save(plt, fig, path, title)


def figure_tip_error(
    path: Path,
    stamps: npt.NDArray[np.int64],
    error_m: FloatArray,
    onsets_s: Sequence[float],
    title: str,
) -> None:
    """Figs. 18-23 (a): tip position error [mm], its moving RMS (RMS_WINDOW_S) and the
    RMS of the run so far, fault onsets marked."""
    plt = _pyplot()
    t = _seconds(stamps)
    mm = 1000.0 * np.asarray(error_m, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.002
    window = max(1, round(RMS_WINDOW_S / dt)) if dt > 0 else 1
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(t, mm, color="0.6", linewidth=0.7, label="error")
    ax.plot(
        t,
        moving_rms(mm, window),
        color="tab:blue",
        linewidth=1.2,
        label=f"RMS over {RMS_WINDOW_S:g} s",
    )
    ax.plot(t, cumulative_rms(mm), color="tab:red", linewidth=1.2, label="RMS so far")
    _mark_events(ax, onsets_s)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip position error [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    _save(plt, fig, path)


def figure_tip_error_bars(path: Path, rows: Sequence[tuple[str, str, dict[str, float]]]) -> None:
    """Fig. 24: per run (label, controller, tip_error_mm), the mean as a bar, min and max
    as whiskers, coloured by controller."""
    plt = _pyplot()
    colors = {"flc": "tab:red", "oflc": "tab:orange", "adaptive": "tab:green"}
    means = [r[2]["mean"] for r in rows]
    lows = [max(0.0, r[2]["mean"] - r[2]["min"]) for r in rows]
    highs = [max(0.0, r[2]["max"] - r[2]["mean"]) for r in rows]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.4 * len(rows) + 2), 4.5))
    ax.bar(
        range(len(rows)),
        means,
        yerr=[lows, highs],
        capsize=4,
        color=[colors.get(r[1], "tab:gray") for r in rows],
    )
    for i, r in enumerate(rows):
        ax.annotate(
            f"{r[2]['min']:.2f} / {r[2]['mean']:.2f} / {r[2]['max']:.2f}",
            (i, r[2]["max"]),
            xytext=(0, 4),
            textcoords="offset points",
            ha="center",
            fontsize=7,
        )
    ax.set_xticks(range(len(rows)), [r[0].replace(" / ", "\n", 1) for r in rows], fontsize=7)
    present = sorted({r[1] for r in rows}, key=lambda c: (c not in colors, c))
    ax.legend(
        handles=[plt.Rectangle((0, 0), 1, 1, color=colors.get(c, "tab:gray")) for c in present],
        labels=present,
        fontsize=8,
        title="controller",
        title_fontsize=8,
    )
    ax.set_ylabel("tip position error [mm]\n(bar: mean; whiskers: min, max)")
    ax.set_title("Tip position error per run (cf. the paper's Fig. 24)")
    ax.grid(axis="y", alpha=0.3)
    _save(plt, fig, path)


# --- per-run computations ---------------------------------------------------------------------


def contiguous_pieces(
    stamps: npt.NDArray[np.int64], commands: dict[int, FloatArray]
) -> list[npt.NDArray[np.intp]]:
    """Row indices of `stamps` with a command of the same stamp, cut where a step is
    missing (as `identification.segments_from_streams` cuts)."""
    rows = np.array([k for k, t in enumerate(stamps) if int(t) in commands], dtype=np.intp)
    if rows.size < 2:
        return [rows] if rows.size else []
    kept = stamps[rows]
    dt = int(np.median(np.diff(kept)))
    breaks = np.flatnonzero(np.diff(kept) != dt) + 1
    return [p for p in np.split(rows, breaks) if p.size >= 2]


def model_predictions(
    model: IdentifiedModel, y: FloatArray, u: FloatArray, horizon: int
) -> dict[str, FloatArray]:
    """The three models' H-step predictions (T, 4) on measured y and commands u."""
    return {
        "arx": model.arx.predict_ahead(y, u, horizon),
        "arx_laguerre": model.arx_laguerre.predict_ahead(y, u, horizon),
        "fuzzy_arx_laguerre": model.fuzzy.predict_ahead(model.arx_laguerre, y, u, horizon),
    }


def model_fits(
    model: IdentifiedModel, segments: Sequence[Segment], horizon: int, warmup: int
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """nrmse_1 and nrmse_h (4,) of each model over whole segments after `warmup` steps."""
    splits = evaluation_segments(segments, 0, warmup)
    if not splits:
        nan = np.full(N_JOINTS, np.nan)
        return {kind: (nan, nan) for kind in MODEL_KINDS}
    fits = evaluate_all(model, splits, horizon)
    return {kind: (f.nrmse_1, f.nrmse_h) for kind, f in fits.items()}


def _onsets(rec: Recording | None) -> list[float]:
    return sorted({f.onset_ns / NS for f in rec.truth}) if rec is not None else []


def _onsets_by_joint(rec: Recording | None) -> dict[int, list[float]]:
    out: dict[int, list[float]] = {}
    for f in rec.truth if rec is not None else []:
        out.setdefault(f.joint, []).append(f.onset_ns / NS)
    return {j: sorted(set(v)) for j, v in out.items()}


@dataclass
class RunReport:
    """What the index says about one run."""

    data: RunData
    directory: str
    figures: dict[str, str] = field(default_factory=dict)  # name -> relative path
    papers: dict[str, str] = field(default_factory=dict)  # name -> the paper's figure(s)
    skipped: dict[str, str] = field(default_factory=dict)  # name -> why
    tip_error_mm: dict[str, float] | None = None


def draw_model_fit(
    data: RunData, path: Path, model: IdentifiedModel, horizon: int, title: str
) -> str:
    """model_fit.png of a run, on its longest piece of consecutive steps with both a
    measurement and a command; "" when drawn, else why not."""
    t_in, y_in, u_in = data.input_stamps, data.input_positions, data.input_commands
    pieces = contiguous_pieces(t_in, u_in)
    if not pieces or max(p.size for p in pieces) <= horizon + 1:
        return f"fewer than {horizon + 2} consecutive steps with both a measurement and a command"
    segments = [Segment(y_in[p], np.array([u_in[int(t_in[k])] for k in p])) for p in pieces]
    longest = int(np.argmax([p.size for p in pieces]))
    seg = segments[longest]
    warmup = min(round(0.2 / model.dt), max(0, len(seg) // 4))
    predictions = model_predictions(model, seg.y, seg.u, horizon)
    fits = model_fits(model, segments, horizon, warmup)
    figure_model_fit(path, t_in[pieces[longest]], seg.y, predictions, fits, horizon, title)
    return ""


def draw_run(
    data: RunData, out: Path, directory: str, model: IdentifiedModel, horizon: int
) -> RunReport:
    """Every figure the run's topics allow, into out/directory; what was drawn and skipped."""
    report = RunReport(data, directory)
    possible, report.skipped = plan_figures(list(data.info.topics))
    target = out / directory
    target.mkdir(parents=True, exist_ok=True)
    rec = data.recording
    condition = data.condition
    onsets = _onsets(rec)
    heading = f"{data.label()} ({condition.replace('_', '+')} condition)"

    def titled(name: str) -> str:
        return f"{heading}, cf. the paper's {paper_figure(name, condition, data.controller)}"

    def done(name: str) -> None:
        report.figures[name] = f"{directory}/{name}.png"
        report.papers[name] = paper_figure(name, condition, data.controller)

    if "model_fit" in possible:
        why = draw_model_fit(data, target / "model_fit.png", model, horizon, titled("model_fit"))
        if why:
            report.skipped["model_fit"] = why
        else:
            done("model_fit")
    if "fault_estimates" in possible and rec is not None:
        estimates = [o for o in data.overlays if "actuator_fault" in o.arrays]
        if rec.stamps.size == 0 or not estimates:
            report.skipped["fault_estimates"] = "no step has both a measurement and an estimate"
        else:
            faulty = sorted({f.joint for f in rec.truth})
            figure_fault_estimates(
                target / "fault_estimates.png",
                rec.stamps,
                true_fault_values(rec),
                estimates,
                faulty or list(range(N_JOINTS)),
                _onsets_by_joint(rec),
                titled("fault_estimates"),
            )
            done("fault_estimates")
    if "residuals" in possible:
        figure_residuals(
            target / "residuals.png",
            [o for o in data.overlays if "residual_position" in o.arrays],
            rec.diagnostics if rec is not None else None,
            _onsets_by_joint(rec),
            titled("residuals"),
        )
        done("residuals")
        if rec is None or rec.diagnostics is None:
            report.skipped["residuals: detection marks"] = "the bag has no diagnosis /diagnostics"
    if data.tip_stamps.size:
        errors = np.linalg.norm(data.tip_actual - data.tip_desired, axis=1)
        report.tip_error_mm = error_stats_mm(errors)
        if "tip_path" in possible:
            figure_tip_path(
                target / "tip_path.png",
                data.tip_stamps,
                data.tip_actual,
                data.tip_desired,
                titled("tip_path"),
            )
            done("tip_path")
        if "tip_error" in possible:
            figure_tip_error(
                target / "tip_error.png", data.tip_stamps, errors, onsets, titled("tip_error")
            )
            done("tip_error")
    else:
        for name in ("tip_path", "tip_error"):
            if name in possible:
                report.skipped[name] = "no tip pose has a setpoint stamped at or before it"
    return report


# --- the index ------------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 3) -> str:
    return cell(value, digits, nonfinite="-")


def summary_rows(summary: dict[str, Any], report: RunReport) -> list[tuple[str, str]]:
    """The headline figures of a run's summary.json (and the bag's own tip error when the
    run has no summary), as (name, value) rows of the index's table."""
    rows: list[tuple[str, str]] = []
    for key in ("scenario", "controller", "observer", "mode", "seed"):
        if key in summary:
            rows.append((key, _fmt(summary[key])))
    if not summary:
        data = report.data
        observer = _recorded_param(data.run_dir, "observer", "diagnosis")
        for key, value in (
            ("scenario", data.scenario),
            ("controller", data.controller),
            ("observer", observer),
        ):
            if value:
                rows.append((f"{key} (params.yaml)", value))
    if "duration_s" in summary:
        steps = summary.get("steps")
        rate = summary.get("rate_hz")
        rows.append(
            (
                "simulated time [s]",
                f"{_fmt(float(summary['duration_s']), 2)}"
                + (f" ({steps} steps at {rate:g} Hz)" if steps and rate else ""),
            )
        )
    tip = summary.get("tip_error_mm") or report.tip_error_mm
    if tip:
        source = "" if summary.get("tip_error_mm") else " (from the bag)"
        rows.append(
            (
                f"tip error min / mean / max [mm]{source}",
                " / ".join(_fmt(tip.get(k)) for k in ("min", "mean", "max")),
            )
        )
        rows.append((f"tip error RMS [mm]{source}", _fmt(tip.get("rms"))))
    if "messages" in summary:
        rows.append(("messages recorded", str(sum(summary["messages"].values()))))
    else:
        rows.append(("messages in the bag", str(report.data.info.message_count)))
    if "lost" in summary:
        rows.append(("messages lost", str(summary["lost"])))
    if "false_alarms" in summary:
        rows.append(("false alarms", str(summary["false_alarms"])))
    if "wall_time_s" in summary:
        rows.append(("wall time [s]", _fmt(float(summary["wall_time_s"]), 1)))
    return rows


def _fault_table(faults: Sequence[dict[str, Any]]) -> str:
    if not faults:
        return "<p>No injected faults.</p>"
    head = (
        "<tr><th>fault</th><th>joint</th><th>onset [s]</th><th>detected [s]</th>"
        "<th>delay [ms]</th><th>identified as</th><th>on</th><th>correct</th></tr>"
    )
    body = []
    for f in faults:
        cells = [
            f.get("kind"),
            f.get("joint"),
            _fmt(f.get("onset_s")),
            _fmt(f.get("detected_s")),
            _fmt(f.get("detection_delay_ms"), 0),
            f.get("identified_as") or "-",
            f.get("identified_joint") or "-",
            _fmt(bool(f.get("identified_correctly"))),
        ]
        body.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    return f"<table class='faults'>{head}{''.join(body)}</table>"


CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1400px; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; border-top: 1px solid #ccc;
padding-top: .8em; } h3 { font-size: 1em; }
table { border-collapse: collapse; margin: .5em 0; font-size: .9em; }
td, th { border: 1px solid #ccc; padding: .2em .6em; text-align: left; }
img { max-width: 100%; border: 1px solid #ddd; margin: .3em 0 1em; }
.note { color: #8a4b00; } .skipped { color: #777; font-size: .9em; }
"""


def index_html(
    reports: Sequence[RunReport],
    overview: dict[str, str],
    overview_skipped: dict[str, str],
) -> str:
    """The index page: the overview figures, then per run its summary table, its faults,
    its figures (relative links) and what was skipped and why."""
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        "<title>Sinus teleoperation: run report</title>",
        f"<style>{CSS}</style></head><body>",
        "<h1>Fault-tolerant teleoperation of the sinus-surgery robot: run report</h1>",
        f"<p>{len(reports)} run(s). Figures follow the paper's Figs. 8-24.</p>",
    ]
    for name, rel in overview.items():
        parts.append(f"<h2>{html.escape(FIGURE_TITLES[name])} (cf. the paper's Fig. 24)</h2>")
        parts.append(
            f"<a href='{html.escape(rel)}'><img src='{html.escape(rel)}' alt='{name}'></a>"
        )
    for name, why in overview_skipped.items():
        parts.append(f"<p class='skipped'>Skipped {html.escape(name)}: {html.escape(why)}.</p>")
    for k, rep in enumerate(reports, start=1):
        data = rep.data
        parts.append(f"<h2 id='run{k}'>{k}. {html.escape(data.label())}</h2>")
        parts.append(
            f"<p>Run directory <code>{html.escape(str(data.run_dir))}</code>, "
            f"bag <code>{html.escape(str(data.bag))}</code>.</p>"
        )
        note = data.info.recovery_note
        if note:
            parts.append(f"<p class='note'>{html.escape(note)}</p>")
        if not data.summary:
            parts.append(
                "<p class='note'>No summary.json beside the bag (the run did not finish); "
                "the figures below are from the bag alone.</p>"
            )
        rows = summary_rows(data.summary, rep)
        parts.append(
            "<table class='summary'>"
            + "".join(
                f"<tr><th>{html.escape(a)}</th><td>{html.escape(b)}</td></tr>" for a, b in rows
            )
            + "</table>"
        )
        if "faults" in data.summary:
            parts.append(_fault_table(data.summary["faults"]))
        for name, rel in rep.figures.items():
            paper = rep.papers.get(name, "")
            caption = FIGURE_TITLES[name] + (f" (cf. the paper's {paper})" if paper else "")
            parts.append(f"<h3>{html.escape(caption)}</h3>")
            parts.append(
                f"<a href='{html.escape(rel)}'><img src='{html.escape(rel)}' alt='{name}'></a>"
            )
        for name, why in rep.skipped.items():
            parts.append(f"<p class='skipped'>Skipped {html.escape(name)}: {html.escape(why)}.</p>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def _directory_name(k: int, run_dir: Path) -> str:
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", run_dir.name) or "run"
    return f"run{k:02d}_{safe}"


def build_report(
    paths: Sequence[Path],
    out: Path,
    observers: Sequence[str] = (),
    horizon: int = DEFAULT_HORIZON,
    model_file: Path | None = None,
    say: Any = print,
) -> Path:
    """Draw every run's figures and the overview into `out`; the path of index.html."""
    started = time.monotonic()
    for path in paths:  # fail on a bad input before drawing anything
        open_run(path)
    model = load_model(model_file or default_model_path())
    out.mkdir(parents=True, exist_ok=True)
    reports = []
    for k, path in enumerate(paths, start=1):
        data = load_run(path, observers)
        if data.info.recovery_note:
            say(f"[report] {data.bag}: {data.info.recovery_note}")
        rep = draw_run(data, out, _directory_name(k, data.run_dir), model, horizon)
        reports.append(rep)
        skipped = "; ".join(f"skipped {n} ({w})" for n, w in rep.skipped.items())
        say(
            f"[report] {k}/{len(paths)} {data.label()}: {len(rep.figures)} "
            + ("figure" if len(rep.figures) == 1 else "figures")
            + (f"; {skipped}" if skipped else "")
            + f" ({time.monotonic() - started:.0f} s)"
        )
    overview: dict[str, str] = {}
    overview_skipped: dict[str, str] = {}
    rows = [
        (r.data.label(), r.data.controller, r.tip_error_mm)
        for r in reports
        if r.tip_error_mm is not None
    ]
    without = [r.data.label() for r in reports if r.tip_error_mm is None]
    if rows:
        figure_tip_error_bars(out / "tip_error_bars.png", [(a, b, c) for a, b, c in rows if c])
        overview["tip_error_bars"] = "tip_error_bars.png"
        if without:
            overview_skipped["runs in tip_error_bars"] = "no tip poses in " + ", ".join(without)
    else:
        overview_skipped["tip_error_bars"] = (
            "no run has both /slave/plant/measured_cp and /master/setpoint_cp"
        )
    for name, why in overview_skipped.items():
        say(f"[report] skipped {name}: {why}")
    index = out / "index.html"
    index.write_text(index_html(reports, overview, overview_skipped))
    return index
