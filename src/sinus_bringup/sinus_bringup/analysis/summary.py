"""Run metrics from a recorded bag: tip error, joint tracking error, message counts.

The tip error is the distance between the true tip (/slave/plant/measured_cp) and the
tip pose the setpoint asks for (/master/setpoint_cp), paired by header stamp: in
lock-step both carry the stamp of the same step.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sinus_bringup.analysis.rundir import Streams, read_streams
from sinus_bringup.record.bag_io import BagInfo
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES


def error_stats_mm(errors_m: np.ndarray) -> dict[str, float]:
    """min / mean / max / RMS of a series of distances [m], in millimetres."""
    if errors_m.size == 0:
        return {"min": float("nan"), "mean": float("nan"), "max": float("nan"), "rms": float("nan")}
    mm = errors_m * 1000.0
    return {
        "min": float(mm.min()),
        "mean": float(mm.mean()),
        "max": float(mm.max()),
        "rms": float(np.sqrt(np.mean(mm**2))),
    }


def tip_error_text(tip: Mapping[str, float]) -> str:
    """A summary's tip error [mm] as the run and the reanalysis print it."""
    return (
        f"min {tip['min']:.3f}  mean {tip['mean']:.3f}  max {tip['max']:.3f}  rms {tip['rms']:.3f}"
    )


def paired(
    actual: dict[int, np.ndarray], wanted: dict[int, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Each `actual` sample with the latest `wanted` sample stamped at or before it.

    In lock-step both series carry the same stamps, so this pairs equal stamps; in real
    time it pairs each measurement with the setpoint in force when it was taken.
    """
    if not actual or not wanted:
        return np.zeros((0, 0)), np.zeros((0, 0))
    t_wanted = np.array(sorted(wanted))
    t_actual = np.array(sorted(actual))
    index = np.searchsorted(t_wanted, t_actual, side="right") - 1
    keep = index >= 0
    a = np.array([actual[int(t)] for t in t_actual[keep]])
    w = np.array([wanted[int(t_wanted[i])] for i in index[keep]])
    return a, w


def tip_errors(tip: dict[int, np.ndarray], tip_set: dict[int, np.ndarray]) -> np.ndarray:
    """Per-sample distance [m] of each true tip from the setpoint's tip (`paired`)."""
    actual, wanted = paired(tip, tip_set)
    return np.linalg.norm(actual - wanted, axis=1) if actual.size else np.zeros(0)


def tip_errors_of_bag(bag: Path) -> np.ndarray:
    """The per-step tip error [m] of a recorded run."""
    streams = read_streams(bag, [contract.PLANT_MEASURED_CP.name, contract.MASTER_SETPOINT_CP.name])
    return tip_errors(
        streams.pose(contract.PLANT_MEASURED_CP.name).by_stamp(),
        streams.pose(contract.MASTER_SETPOINT_CP.name).by_stamp(),
    )


JOINT_RMS_UNITS = {"translation": "m", "rotation": "rad", "deflection": "rad", "gripper": "rad"}


def tracking_metrics(
    tip: dict[int, np.ndarray],
    tip_set: dict[int, np.ndarray],
    q_meas: dict[int, np.ndarray],
    q_set: dict[int, np.ndarray],
) -> dict[str, Any]:
    """tip_error_mm, tip_error_samples, joint_rms_error (and its units) of one run, from
    the true and wanted tip positions and joint positions by stamp (`paired`): the part of
    a run summary the graph's runs and the batch engine's compute alike."""
    errors = tip_errors(tip, tip_set)
    measured, desired = paired(q_meas, q_set)
    if measured.size:
        joint_rms = np.sqrt(np.mean((measured - desired) ** 2, axis=0))
    else:
        joint_rms = np.full(len(JOINT_NAMES), np.nan)
    return {
        "tip_error_mm": error_stats_mm(errors),
        "tip_error_samples": int(errors.size),
        "joint_rms_error": {n: float(v) for n, v in zip(JOINT_NAMES, joint_rms, strict=True)},
        "joint_rms_error_units": dict(JOINT_RMS_UNITS),
    }


def bag_metrics(bag: Path) -> dict[str, Any]:
    """`tracking_metrics` and messages (count per topic) of one bag."""
    return stream_metrics(read_streams(bag))


def stream_metrics(streams: Streams) -> dict[str, Any]:
    """`bag_metrics` of a bag's streams (`rundir.read_streams` of every topic)."""
    metrics = tracking_metrics(
        streams.pose(contract.PLANT_MEASURED_CP.name).by_stamp(),
        streams.pose(contract.MASTER_SETPOINT_CP.name).by_stamp(),
        # an injected malformed message (the nodes dropped it) is left out
        streams.joint(contract.PLANT_MEASURED_JS.name).by_stamp("position"),
        streams.joint(contract.MASTER_SETPOINT_JS.name).by_stamp("position"),
    )
    return {**metrics, "messages": streams.counts}


@dataclass(frozen=True)
class RunIdentity:
    """What a run was: the first fields of every run summary, graph or batch engine."""

    scenario: str
    controller: str
    observer: str
    mode: str
    seed: int
    rate_hz: float
    duration_s: float
    steps: int


def run_summary(
    identity: RunIdentity,
    *,
    wall_time_s: float,
    metrics: Mapping[str, Any],
    fdi: Mapping[str, Any],
    engine: str | None = None,
    context: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A run's summary.json, in the key order both engines write: [engine,] the identity,
    wall_time_s, the run's `context` (e.g. ros_domain_id), `metrics` (`tracking_metrics`,
    for a graph run with the message counts), the FDI score (`fdi_score.score`), then
    `extra` (what only one engine knows: the graph, losses, parameters...)."""
    return {
        **({"engine": engine} if engine is not None else {}),
        **asdict(identity),
        "wall_time_s": wall_time_s,
        **(context or {}),
        **metrics,
        **fdi,
        **(extra or {}),
    }


def lost_messages(published: dict[str, int], recorded: dict[str, int]) -> dict[str, int]:
    """Per topic, what the nodes published minus what the recorder recorded (>= 0)."""
    return {topic: max(0, n - recorded.get(topic, 0)) for topic, n in sorted(published.items())}


# Streams with one message per step in lock-step (the recovery check counts them).
PER_STEP_TOPICS = (
    contract.CLOCK.name,
    contract.PLANT_MEASURED_JS.name,
    contract.MEASURED_JS.name,
    contract.PLANT_MEASURED_CP.name,
)


def recovered_record(bag: Path, info: BagInfo, rate_hz: float) -> dict[str, Any]:
    """What a killed recorder's bag still holds: messages, the time it reaches, and the
    steps missing before that time on the per-step streams (lost *outside* the last,
    unfinished chunk: must be 0; everything after `recovered_until_s` was in that chunk or
    never reached the recorder)."""
    dt_ns = round(1e9 / rate_hz)
    streams = read_streams(bag, PER_STEP_TOPICS)
    stamps: dict[str, set[int]] = {
        contract.CLOCK.name: {round(int(t) / dt_ns) for t in streams.clock_ns},
        contract.PLANT_MEASURED_JS.name: _steps(streams.joint(PER_STEP_TOPICS[1]).stamps, dt_ns),
        contract.MEASURED_JS.name: _steps(streams.joint(PER_STEP_TOPICS[2]).stamps, dt_ns),
        contract.PLANT_MEASURED_CP.name: _steps(streams.pose(PER_STEP_TOPICS[3]).stamps, dt_ns),
    }
    last = min((max(v) for v in stamps.values() if v), default=-1)
    missing = {
        topic: sum(1 for k in range(last + 1) if k not in steps) for topic, steps in stamps.items()
    }
    return {
        "truncated": info.truncated,
        "recovered_messages": info.message_count,
        "recovered_until_s": last * dt_ns * 1e-9 if last >= 0 else None,
        "missing_before_until": missing,
        "lost_outside_last_chunk": int(sum(missing.values())),
        "note": info.recovery_note,
    }


def _steps(stamps: np.ndarray, dt_ns: int) -> set[int]:
    return {round(int(t) / dt_ns) for t in stamps}
