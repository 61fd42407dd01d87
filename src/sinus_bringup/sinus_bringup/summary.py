"""Run metrics from a recorded bag: tip error, joint tracking error, message counts.

The tip error is the distance between the true tip (/slave/plant/measured_cp) and the
tip pose the setpoint asks for (/master/setpoint_cp), paired by header stamp: in
lock-step both carry the stamp of the same step.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from sinus_bringup.bag_io import read_messages
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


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
    tip: dict[int, np.ndarray] = {}
    tip_set: dict[int, np.ndarray] = {}
    topics = [contract.PLANT_MEASURED_CP.name, contract.MASTER_SETPOINT_CP.name]
    for topic, _t, msg in read_messages(bag, topics=topics):
        p = msg.pose.position
        target = tip if topic == contract.PLANT_MEASURED_CP.name else tip_set
        target[_stamp(msg)] = np.array([p.x, p.y, p.z])
    return tip_errors(tip, tip_set)


def bag_metrics(bag: Path) -> dict[str, Any]:
    """tip_error_mm, joint_rms_error and messages (count per topic) of one bag."""
    tip: dict[int, np.ndarray] = {}
    tip_set: dict[int, np.ndarray] = {}
    q_meas: dict[int, np.ndarray] = {}
    q_set: dict[int, np.ndarray] = {}
    counts: Counter[str] = Counter()
    for topic, _t, msg in read_messages(bag):
        counts[topic] += 1
        if topic == contract.PLANT_MEASURED_CP.name:
            p = msg.pose.position
            tip[_stamp(msg)] = np.array([p.x, p.y, p.z])
        elif topic == contract.MASTER_SETPOINT_CP.name:
            p = msg.pose.position
            tip_set[_stamp(msg)] = np.array([p.x, p.y, p.z])
        elif topic in (contract.PLANT_MEASURED_JS.name, contract.MASTER_SETPOINT_JS.name):
            q = np.asarray(msg.position, dtype=float)
            if q.shape != (len(JOINT_NAMES),):
                continue  # an injected malformed message (the nodes dropped it)
            (q_meas if topic == contract.PLANT_MEASURED_JS.name else q_set)[_stamp(msg)] = q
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
        "joint_rms_error_units": {
            "translation": "m",
            "rotation": "rad",
            "deflection": "rad",
            "gripper": "rad",
        },
        "messages": dict(sorted(counts.items())),
    }


def lost_messages(published: dict[str, int], recorded: dict[str, int]) -> dict[str, int]:
    """Per topic, what the nodes published minus what the recorder recorded (>= 0)."""
    return {topic: max(0, n - recorded.get(topic, 0)) for topic, n in sorted(published.items())}
