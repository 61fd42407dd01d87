"""The batch engine against a recorded lock-step graph run: `compare_with_bag`.

The batch engine computes what the lock-step graph computes, bit for bit
(test/test_batch_matches_ros.py); this measures it stream by stream on a graph run's bag
(the bag is read through `bag_io`, imported only when comparing).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sinus_bringup.analysis.fdi_score import JointEvents, load_recording
from sinus_bringup.engine.batch import BatchResult
from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import NS_PER_S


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
    bag = Path(bag_path)
    a = result.arrays
    if not a:
        raise ValueError("compare_with_bag needs the run's arrays (keep_arrays=True)")
    index = {int(t): k for k, t in enumerate(a["stamps"])}
    recorded, fallbacks = _recorded(bag)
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
        max_diff[key], identical[key] = _difference(ours, theirs)
    for topic, name in _POSES.items():
        msgs = recorded[topic]
        common = sorted(t for t in msgs if t in index)
        key = f"{topic}.position"
        if not common:
            max_diff[key], identical[key] = float("nan"), False
            continue
        ours = a[name][[index[t] for t in common], :3, 3]
        theirs = np.array([_position(msgs[t]) for t in common])
        max_diff[key], identical[key] = _difference(ours, theirs)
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
        "diagnosis": _diagnoses(result, bag),
    }


def _recorded(bag: Path) -> tuple[dict[str, dict[int, Any]], int]:
    """The compared topics' messages by stamp, and the graph controller's fallback steps."""
    from sinus_bringup.record.bag_io import read_messages

    topics = sorted({topic for topic, _ in COMPARED} | set(_POSES) | {"/diagnostics"})
    recorded: dict[str, dict[int, Any]] = {topic: {} for topic in topics}
    fallbacks = 0
    for topic, _t, msg in read_messages(bag, topics=topics):
        if topic == "/diagnostics":
            fallbacks = max(fallbacks, _fallback_steps(msg))
            continue
        recorded[topic][_stamp(msg)] = msg
    return recorded, fallbacks


def _position(msg: Any) -> list[float]:
    p = msg.pose.position
    return [p.x, p.y, p.z]


def _difference(ours: np.ndarray, theirs: np.ndarray) -> tuple[float, bool]:  # type: ignore[type-arg]
    """(max abs difference, bit-identical) of two streams; (inf, False) if shapes differ."""
    if theirs.shape != ours.shape:
        return float("inf"), False
    return float(np.max(np.abs(ours - theirs))), bool(np.array_equal(ours, theirs))


def _diagnoses(result: BatchResult, bag: Path) -> dict[str, Any]:
    """The run's diagnoses (per joint: detections, identification) against the bag's."""
    rec = load_recording(bag)
    bag_events = rec.diagnostics or [JointEvents() for _ in JOINT_NAMES]
    ours_ev, theirs_ev = _events_dict(result.events), _events_dict(bag_events)
    return {"equal": ours_ev == theirs_ev, "batch": ours_ev, "bag": theirs_ev}
