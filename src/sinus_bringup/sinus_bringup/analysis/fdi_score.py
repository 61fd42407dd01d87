"""Scoring diagnosis against the injected faults: detection, identification, false alarms.

The ground truth is /fault/truth (which faults are active, from when) and, for the fault
*values*, the bridge's two sides in the bag: /slave/plant/servo_jf - /slave/servo_jf is
the actuator fault, /slave/measured_js - /slave/plant/measured_js the sensor faults. The
diagnosis side comes either from the bag's /diagnostics ("diagnosis: <joint>" statuses)
or from a replay of the diagnosis core on the recorded inputs (the benchmark), in the same
`Verdicts` form, so both are judged by one function.

Rules (docs/architecture.md, "Scoring"):
- a fault is *detected* at the first detection on its joint at or after its onset;
- it is *identified* at the identification on its joint at or after its onset, and
  identified correctly when that joint's final class equals the set of classes of the
  faults injected on it ("actuator", "sensor", or "actuator_sensor" for both);
- identified_joint is its own joint if that was identified, else the first other joint
  identified after the onset (a wrong joint), else null;
- a *false alarm* is a detection on a joint with no fault active or pending: on a joint
  without faults, any detection; on a joint with faults, a detection before the first
  onset.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_bringup.analysis.rundir import StatusArray, Streams, read_streams, status_arrays
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_robot_sim.faults import FAULT_CLASS, NOISE_KINDS, SENSOR_CHANNEL

FloatArray = npt.NDArray[np.float64]
NS = 1_000_000_000
DIAGNOSIS_PREFIX = "diagnosis: "
TRUTH_PREFIX = "fault truth: "


def _parse_stamp(text: str) -> int | None:
    text = text.strip()
    return round(float(text) * NS) if text else None


@dataclass
class TruthFault:
    id: int
    kind: str
    joint: int
    onset_ns: int
    intervals: list[tuple[int, int | None]] = field(default_factory=list)

    @property
    def fault_class(self) -> str:
        return str(FAULT_CLASS[self.kind])

    @property
    def channel(self) -> str:
        return str(SENSOR_CHANNEL[self.kind])


@dataclass
class JointEvents:
    detections: list[int] = field(default_factory=list)  # distinct detection stamps
    identified_ns: int | None = None
    identified_as: str = ""


@dataclass
class Recording:
    """The arrays of one run that scoring needs, by measurement stamp (T,)."""

    stamps: npt.NDArray[np.int64]
    measured: FloatArray  # /slave/measured_js position (T,4)
    measured_velocity: FloatArray
    measured_effort: FloatArray
    plant_position: FloatArray  # /slave/plant/measured_js position
    plant_effort: FloatArray
    commands: dict[int, FloatArray]  # /slave/servo_jf effort by stamp
    plant_commands: dict[int, FloatArray]  # /slave/plant/servo_jf effort by stamp
    truth: list[TruthFault]
    end_ns: int
    diagnostics: list[JointEvents] | None = None
    estimates: dict[str, FloatArray] | None = None  # "actuator", "encoder", "torque_sensor"


def truth_from_messages(messages: Iterable[Any]) -> list[TruthFault]:
    """Fault windows from /fault/truth messages (rclpy's or the bag's), given in stamp
    order."""
    return truth_from_statuses(status_arrays(messages))


def truth_from_statuses(arrays: Iterable[StatusArray]) -> list[TruthFault]:
    """Fault windows from /fault/truth arrays, in stamp order."""
    faults: dict[int, TruthFault] = {}
    active_prev: set[int] = set()
    for array in arrays:
        t = array.stamp_ns
        active_now: set[int] = set()
        for status in array.statuses:
            name = status.name[len(TRUTH_PREFIX) :]
            if not status.name.startswith(TRUTH_PREFIX) or name not in JOINT_NAMES:
                continue  # e.g. "fault truth: master link": not a joint's fault
            joint = JOINT_NAMES.index(name)
            ids = [int(i) for i in status.values.get("ids", "").split(",") if i.strip()]
            kinds = [k for k in status.values.get("active", "").split(",") if k.strip()]
            for fid, kind in zip(ids, kinds, strict=False):
                active_now.add(fid)
                if fid not in faults:
                    faults[fid] = TruthFault(fid, kind, joint, t)
        for fid in active_now - active_prev:
            faults[fid].intervals.append((t, None))
        for fid in active_prev - active_now:
            start, _ = faults[fid].intervals[-1]
            faults[fid].intervals[-1] = (start, t)
        active_prev = active_now
    return [faults[k] for k in sorted(faults)]


def events_from_diagnostics(messages: Iterable[Any]) -> list[JointEvents]:
    """Each joint's detections and identification from /diagnostics messages."""
    return events_from_statuses(status_arrays(messages))


def has_diagnosis(arrays: Iterable[StatusArray]) -> bool:
    """Does /diagnostics hold the diagnosis node's per-joint statuses?"""
    return any(s.name.startswith(DIAGNOSIS_PREFIX) for a in arrays for s in a.statuses)


def events_from_statuses(arrays: Iterable[StatusArray]) -> list[JointEvents]:
    """Each joint's detections and identification from /diagnostics arrays."""
    events = [JointEvents() for _ in JOINT_NAMES]
    for array in arrays:
        for status in array.statuses:
            if not status.name.startswith(DIAGNOSIS_PREFIX):
                continue
            name = status.name[len(DIAGNOSIS_PREFIX) :]
            if name not in JOINT_NAMES:
                continue
            ev = events[JOINT_NAMES.index(name)]
            values = status.values
            detected = _parse_stamp(values.get("detected_stamp", ""))
            if detected is not None and detected not in ev.detections:
                ev.detections.append(detected)
            identified = _parse_stamp(values.get("identified_stamp", ""))
            if identified is not None:
                if ev.identified_ns is None:
                    ev.identified_ns = identified
                ev.identified_as = values.get("identified_as", "")
    for ev in events:
        ev.detections.sort()
    return events


def events_from_steps(steps: Iterable[Any]) -> list[JointEvents]:
    """The same events from a replay's DiagnosisStep list."""
    events = [JointEvents() for _ in JOINT_NAMES]
    for s in steps:
        for j, vd in enumerate(s.verdicts):
            ev = events[j]
            if vd.detected_ns is not None and vd.detected_ns not in ev.detections:
                ev.detections.append(vd.detected_ns)
            if vd.identified_ns is not None:
                if ev.identified_ns is None:
                    ev.identified_ns = vd.identified_ns
                ev.identified_as = vd.identified_as
    return events


def estimates_from_steps(steps: list[Any]) -> dict[str, FloatArray]:
    return {
        "actuator": np.array([s.actuator_fault for s in steps]),
        "encoder": np.array([s.encoder_fault for s in steps]),
        "torque_sensor": np.array([s.torque_sensor_fault for s in steps]),
    }


#: What `load_recording` reads.
RECORDING_TOPICS = (
    contract.MEASURED_JS.name,
    contract.PLANT_MEASURED_JS.name,
    contract.SERVO_JF.name,
    contract.PLANT_SERVO_JF.name,
    contract.FAULT_TRUTH.name,
    contract.DIAGNOSTICS.name,
    contract.FDI_STATE_ESTIMATE.name,
    contract.FDI_SENSOR_FAULT_ESTIMATE.name,
)


def load_recording(bag: Path) -> Recording:
    """Read what scoring and offline replay need from a run's bag."""
    return recording_from_streams(read_streams(bag, RECORDING_TOPICS))


def recording_from_streams(streams: Streams) -> Recording:
    """The Recording of a run's streams (`rundir.read_streams`). A malformed joint message
    (an injected bad input the nodes dropped) is left out."""
    measured = streams.joint(contract.MEASURED_JS.name)
    plant = streams.joint(contract.PLANT_MEASURED_JS.name)
    q_meas = measured.by_stamp("position", need=("velocity", "effort"))
    v_meas = measured.by_stamp("velocity", need=("position", "effort"))
    e_meas = measured.by_stamp("effort", need=("position", "velocity"))
    q_plant = plant.by_stamp("position", need=("effort",))
    e_plant = plant.by_stamp("effort", need=("position",))
    stamps = np.array(sorted(t for t in q_meas if t in q_plant), dtype=np.int64)
    diagnostics = streams.status(contract.DIAGNOSTICS.name)

    def rows(by_stamp: dict[int, FloatArray]) -> FloatArray:
        return np.array([by_stamp[int(t)] for t in stamps]).reshape(-1, N_JOINTS)

    return Recording(
        stamps=stamps,
        measured=rows(q_meas),
        measured_velocity=rows(v_meas),
        measured_effort=rows(e_meas),
        plant_position=rows(q_plant),
        plant_effort=rows(e_plant),
        commands=streams.joint(contract.SERVO_JF.name).by_stamp("effort"),
        plant_commands=streams.joint(contract.PLANT_SERVO_JF.name).by_stamp("effort"),
        truth=truth_from_statuses(streams.status(contract.FAULT_TRUTH.name)),
        end_ns=int(stamps[-1]) if stamps.size else 0,
        diagnostics=events_from_statuses(diagnostics) if has_diagnosis(diagnostics) else None,
        estimates=_recorded_estimates(streams, stamps),
    )


def _recorded_estimates(streams: Streams, stamps: np.ndarray) -> dict[str, FloatArray] | None:
    """The diagnosis node's fault estimates at each stamp (zeros where it published none),
    None when the bag has no /fdi/state_estimate."""
    actuator = streams.joint(contract.FDI_STATE_ESTIMATE.name).by_stamp("effort")
    sensor = streams.joint(contract.FDI_SENSOR_FAULT_ESTIMATE.name)
    encoder = sensor.by_stamp("position", need=("effort",))
    torque = sensor.by_stamp("effort", need=("position",))
    if not actuator:
        return None
    zeros = np.zeros(N_JOINTS)
    return {
        "actuator": np.array([actuator.get(int(t), zeros) for t in stamps]),
        "encoder": np.array([encoder.get(int(t), zeros) for t in stamps]),
        "torque_sensor": np.array([torque.get(int(t), zeros) for t in stamps]),
    }


def true_fault_values(rec: Recording) -> dict[str, FloatArray]:
    """Per stamp (T,4): actuator (applied - commanded torque, for the step that led to the
    measurement), encoder (reading - true position), torque_sensor (reading - true)."""
    zeros = np.zeros(N_JOINTS)
    actuator = np.zeros((rec.stamps.size, N_JOINTS))
    for k in range(1, rec.stamps.size):
        t_prev = int(rec.stamps[k - 1])
        applied = rec.plant_commands.get(t_prev)
        command = rec.commands.get(t_prev)
        if applied is not None and command is not None:
            actuator[k] = applied - command
        else:
            actuator[k] = zeros
    return {
        "actuator": actuator,
        "encoder": rec.measured - rec.plant_position,
        "torque_sensor": rec.measured_effort - rec.plant_effort,
    }


def _estimate_nrmse(
    fault: TruthFault, rec: Recording, truth: dict[str, FloatArray], est: dict[str, FloatArray]
) -> float | None:
    if fault.kind in NOISE_KINDS or fault.channel not in est:
        return None
    mask = rec.stamps >= fault.onset_ns
    real = truth[fault.channel][mask, fault.joint]
    guess = est[fault.channel][mask, fault.joint]
    scale = float(np.sqrt(np.mean(real**2))) if real.size else 0.0
    if scale <= 0.0:
        return None
    return float(np.sqrt(np.mean((guess - real) ** 2)) / scale)


def score(
    rec: Recording,
    events: list[JointEvents],
    estimates: dict[str, FloatArray] | None = None,
) -> dict[str, Any]:
    """`faults` entries and `false_alarms` of one run (see the module docstring)."""
    truth_values = true_fault_values(rec) if estimates is not None else {}
    by_joint: dict[int, list[TruthFault]] = {}
    for f in rec.truth:
        by_joint.setdefault(f.joint, []).append(f)
    faults_out = []
    for f in rec.truth:
        ev = events[f.joint]
        detected = next((t for t in ev.detections if t >= f.onset_ns), None)
        own_identified = ev.identified_ns is not None and ev.identified_ns >= f.onset_ns
        if own_identified:
            identified_joint: str | None = JOINT_NAMES[f.joint]
            identified_ns = ev.identified_ns
            identified_as = ev.identified_as
        else:
            others = [
                (e.identified_ns, j)
                for j, e in enumerate(events)
                if j != f.joint and e.identified_ns is not None and e.identified_ns >= f.onset_ns
            ]
            if others:
                t_other, j_other = min(others)
                identified_joint, identified_ns = JOINT_NAMES[j_other], t_other
                identified_as = events[j_other].identified_as
            else:
                identified_joint, identified_ns, identified_as = None, None, ""
        classes = sorted({g.fault_class for g in by_joint[f.joint]})
        expected = "actuator_sensor" if len(classes) == 2 else classes[0]
        correct = identified_joint == JOINT_NAMES[f.joint] and identified_as == expected
        entry: dict[str, Any] = {
            "id": f.id,
            "kind": f.kind,
            "joint": JOINT_NAMES[f.joint],
            "class": f.fault_class,
            "onset_s": f.onset_ns / NS,
            "detected_s": None if detected is None else detected / NS,
            "identified_s": None if identified_ns is None else identified_ns / NS,
            "identified_as": identified_as or None,
            "identified_joint": identified_joint,
            "expected_as": expected,
            "identified_correctly": bool(correct),
            "detection_delay_ms": None if detected is None else (detected - f.onset_ns) / 1e6,
            "identification_delay_ms": (
                None if identified_ns is None else (identified_ns - f.onset_ns) / 1e6
            ),
        }
        if estimates is not None:
            entry["estimate_nrmse"] = _estimate_nrmse(f, rec, truth_values, estimates)
        faults_out.append(entry)
    false_alarms = []
    for j, ev in enumerate(events):
        first_onset = min((f.onset_ns for f in by_joint.get(j, [])), default=None)
        for t in ev.detections:
            if first_onset is None or t < first_onset:
                false_alarms.append({"joint": JOINT_NAMES[j], "detected_s": t / NS})
    return {
        "faults": faults_out,
        "false_alarms": len(false_alarms),
        "false_alarm_events": false_alarms,
    }


def fault_lines(summary: Mapping[str, Any]) -> list[str]:
    """One line per scored fault of a summary (`faults[]`), then its false alarms: what
    the scenario, batch and reanalyze commands print."""
    lines = []
    for fault in summary["faults"]:
        delay = fault["detection_delay_ms"]
        lines.append(
            f"fault {fault['kind']} on {fault['joint']} at {fault['onset_s']:.3f} s: "
            + ("not detected" if delay is None else f"detected after {delay:.0f} ms")
            + f", identified as {fault['identified_as']} on {fault['identified_joint']}"
            + (" (correct)" if fault["identified_correctly"] else " (wrong)")
        )
    lines.append(f"false alarms: {summary['false_alarms']}")
    return lines
