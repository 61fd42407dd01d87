"""What the diagnosis node says on /diagnostics, and when (pure: no rclpy, no messages).

The node turns each `Status` into a diagnostic_msgs/DiagnosticStatus
(`conversions.diagnostic_status(*status)`) and publishes the arrays; everything it
decides is here, on plain data and times passed in:

- `joint_statuses`: one `diagnosis: <joint>` per joint for a step (the verdict, its
  stamps, the residuals, thresholds and fault estimates), `stale_statuses` when no
  measurement comes;
- `InputStatus`: `diagnosis: input`, what the input gates dropped, counting for a step
  only what was accepted stamped before it, and whether a drop alone makes it go out;
- `DiagnosticsThrottle`: a step's array goes out when a status changed, or once
  diagnostics_period_s of message time passed;
- `StaleWatch`: when every joint goes STALE (real time: the node's clock; lock-step: wall
  time, /clock standing still) and again every second while it lasts.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES
from sinus_common.safety import status_of_gates
from sinus_fdi_observer.diagnosis import STALE, DiagnosisStep

INPUT_STATUS = "diagnosis: input"
#: The input status goes out at least this often [ns of the node's clock] while only bad
#: messages come (with the per-joint statuses otherwise, every diagnostics_period_s), and
#: the STALE array again this often while no measurement comes [ns of the clock watched].
REPEAT_NS = 1_000_000_000
#: Accepted stamps remembered per input for the input status (far more than can be ahead).
RECENT_STAMPS = 256


class Status(NamedTuple):
    """A diagnostic_updater-style status: `diagnostic_status(*status)` is its message."""

    name: str
    hardware_id: str
    level: int
    message: str
    values: dict[str, object]


def joint_status_name(joint: str) -> str:
    return f"diagnosis: {joint}"


def _stamp_text(t_ns: int | None) -> str:
    return "" if t_ns is None else f"{t_ns * 1e-9:.3f}"


def joint_statuses(s: DiagnosisStep, observer: str) -> list[Status]:
    """`diagnosis: <joint>` of every joint for step `s` of `observer`."""
    out = []
    for j, name in enumerate(JOINT_NAMES):
        vd = s.verdicts[j]
        values: dict[str, object] = {
            "observer": observer,
            "detected_stamp": _stamp_text(vd.detected_ns),
            "identified_stamp": _stamp_text(vd.identified_ns),
            "identified_as": vd.identified_as,
            "sensor_channel": vd.sensor_channel,
            "flags": int(s.flags[j]),
            "residual_position": f"{s.residual_position[j]:.6g}",
            "threshold_position": f"{s.threshold_position[j]:.6g}",
            "residual_sensor": f"{s.residual_sensor[j]:.6g}",
            "threshold_sensor": f"{s.threshold_sensor[j]:.6g}",
            "residual_torque": f"{s.residual_torque[j]:.6g}",
            "threshold_torque": f"{s.threshold_torque[j]:.6g}",
            "threshold_fault": f"{s.threshold_fault[j]:.6g}",
            "actuator_fault_estimate": f"{s.actuator_fault[j]:.6g}",
            "encoder_fault_estimate": f"{s.encoder_fault[j]:.6g}",
            "torque_sensor_fault_estimate": f"{s.torque_sensor_fault[j]:.6g}",
        }
        out.append(Status(joint_status_name(name), name, vd.level, vd.message, values))
    return out


def stale_statuses(message: str, observer: str) -> list[Status]:
    """Every joint STALE, saying why (`message`)."""
    return [
        Status(joint_status_name(name), name, STALE, message, {"observer": observer})
        for name in JOINT_NAMES
    ]


class InputStatus:
    """`diagnosis: input` over the node's gates (`status_of_gates`).

    The node calls `accepted` for every message a gate let through. `status(now, before)`
    counts as accepted only what is stamped before `before` (a step's stamp): what else
    has arrived when a step is published depends on the machine's speed (a lagging node
    has the next measurement and command queued already), so a lock-step run's
    /diagnostics stay the same on any machine.
    """

    def __init__(self, gates: Mapping[str, InputGate], hardware_id: str) -> None:
        self.gates = dict(gates)
        self.hardware_id = hardware_id
        # The latest stamps accepted per topic.
        self.recent: dict[str, deque[int]] = {
            topic: deque(maxlen=RECENT_STAMPS) for topic in self.gates
        }
        self.level_sent: int | None = None
        self.sent_ns: int | None = None  # the node's clock when the status went out

    def accepted(self, topic: str, t_ns: int) -> None:
        self.recent[topic].append(t_ns)

    def status(self, now_ns: int, before_ns: int | None = None) -> Status:
        """The status going out at `now_ns` (the node's clock); `before_ns`: count only
        the messages stamped before it (None: all so far)."""
        gates = []
        for topic, gate in self.gates.items():
            if before_ns is None:
                gates.append(gate)
                continue
            ahead = 0
            for t_ns in reversed(self.recent[topic]):
                if t_ns < before_ns:
                    break
                ahead += 1
            view = copy.copy(gate)
            view.accepted = gate.accepted - ahead
            gates.append(view)
        level, message, values = status_of_gates(gates)
        self.level_sent = level
        self.sent_ns = now_ns
        return Status(INPUT_STATUS, self.hardware_id, level, message, values)

    def due_alone(self, now_ns: int) -> bool:
        """After a drop: whether the input status goes out alone now, because its level
        changed or REPEAT_NS of the node's clock passed since it last went out (the
        per-joint statuses go out with the steps; while only bad messages come there
        are none)."""
        level = status_of_gates(self.gates.values())[0]
        due = self.sent_ns is None or now_ns - self.sent_ns >= REPEAT_NS
        return level != self.level_sent or due


class DiagnosticsThrottle:
    """A step's /diagnostics go out when a status changed, or when `period_ns` of message
    time passed since the last that went out (the first at once)."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.last_ns: int | None = None

    def due(self, t_ns: int, changed: bool) -> bool:
        """Whether the step stamped `t_ns` publishes them (then it is the last)."""
        due = self.last_ns is None or t_ns - self.last_ns >= self.period_ns
        if changed or due:
            self.last_ns = t_ns
            return True
        return False


@dataclass
class StaleWatch:
    """When no measurement is stepped, every joint goes STALE, again every REPEAT_NS.

    Real time (`real_time`, the node's clock): once none came for `stale_after_s`.
    Lock-step (`lockstep`, wall time: /clock stands still once the plant is gone): once
    none came for `lockstep_stale_after_s`, but not before the first measurement (nothing
    is owed yet) nor after the one stamped at or after `duration_ns` (the run is over;
    0: unknown). Each returns the STALE message when the array goes out now, else None.
    """

    stale_after_s: float
    lockstep_stale_after_s: float
    duration_ns: int
    #: When the last measurement was stepped: the node's clock and the steady clock.
    last_data_ns: int
    last_data_steady_ns: int
    last_step_ns: int | None = None  # the stamp of the last step
    stale: bool = False
    stale_sent_ns: int = 0  # of the clock real_time / lockstep reads

    def stepped(self, t_ns: int, now_ns: int, steady_ns: int) -> None:
        """A measurement stamped `t_ns` was stepped at `now_ns` (node) / `steady_ns`."""
        self.last_step_ns = t_ns
        self.last_data_ns = now_ns
        self.last_data_steady_ns = steady_ns
        self.stale = False

    def real_time(self, now_ns: int) -> str | None:
        if now_ns - self.last_data_ns < self.stale_after_s * 1e9:
            return None
        return self._report(now_ns, f"no measurement for {self.stale_after_s:g} s")

    def lockstep(self, steady_ns: int) -> str | None:
        if self.last_step_ns is None:
            return None
        if self.duration_ns > 0 and self.last_step_ns >= self.duration_ns:
            return None
        if steady_ns - self.last_data_steady_ns < self.lockstep_stale_after_s * 1e9:
            return None
        return self._report(
            steady_ns,
            f"no measurement for {self.lockstep_stale_after_s:g} s of wall time "
            "(/clock stands still)",
        )

    def _report(self, now_ns: int, message: str) -> str | None:
        """`message`, unless the STALE array went out less than REPEAT_NS ago."""
        if self.stale and now_ns - self.stale_sent_ns < REPEAT_NS:
            return None
        self.stale = True
        self.stale_sent_ns = now_ns
        return message
