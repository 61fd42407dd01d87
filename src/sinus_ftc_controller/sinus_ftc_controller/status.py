"""The controller's /diagnostics: levels, messages and key/values (pure core).

One status per thing diagnosed, with stable names: `controller: <joint>` (saturation;
the gain scale under adaptive), `controller: estimates` (oflc / adaptive: "observer
estimates stale: FLC on the measurement" WARN while steps fall back), `controller:
setpoints`, `controller: state`, `controller: intruders`, `controller: master link`,
`controller: law` (a plug-in law only: ERROR once it failed and the FLC took over)
(missing, late and reordered setpoints) and `controller: input` (the input gates). Each
is a plain (level, message, values) tuple; the node makes DiagnosticStatus of them
(`sinus_common.conversions.diagnostic_status`) and publishes them on every change of
level and every `diagnostics_every` commands (`DiagnosticsSchedule`).

`now` is the time the time-dependent statuses are judged at: stamps in lock-step, the
node clock in real time; `steady_ns` the steady wall clock of the intruder guard.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sinus_common import contract
from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES
from sinus_common.safety import (
    ERROR,
    OK,
    STALE,
    WARN,
    IntruderMonitor,
    status_of_gates,
    status_of_watchdog,
)
from sinus_ftc_controller.controller_core import ControllerCore
from sinus_ftc_controller.oflc import AdaptiveFuzzyOflc
from sinus_ftc_controller.pairing import LockstepPairer
from sinus_ftc_controller.supervisor import HoldSupervisor

STALE_MESSAGE = "observer estimates stale: FLC on the measurement"

#: (level, message, key/values) of one status.
Status = tuple[int, str, dict[str, object]]
#: (name, hardware_id, status).
NamedStatus = tuple[str, str, Status]


@dataclass
class ControllerStatus:
    """The statuses of a controller made of these pure pieces (`pairer`: lock-step
    only, None in real time)."""

    kind: str
    core: ControllerCore
    supervisor: HoldSupervisor
    pairer: LockstepPairer | None
    intruders: IntruderMonitor
    gates: Sequence[InputGate]
    estimate_timeout_s: float

    @property
    def uses_estimates(self) -> bool:
        return self.supervisor.uses_estimates

    def lockstep_stamp(self) -> int:
        """Lock-step: the stamp statuses outside a command are published with (the last
        answered one, else the last state's)."""
        if self.pairer is not None and self.pairer.answered_ns is not None:
            return self.pairer.answered_ns
        last = self.supervisor.last_state
        return 0 if last is None else last[0]

    # --- levels ----------------------------------------------------------------------

    def setpoints_level(self, now: int) -> int:
        sup = self.supervisor
        if sup.setpoint_watch.tripped or sup.no_setpoint_yet(now):
            return STALE
        return OK

    def state_level(self) -> int:
        if self.pairer is not None:
            stale = self.pairer.state_stale
        else:
            stale = self.supervisor.state_watch.tripped
        return STALE if stale else OK

    def levels(self, now: int) -> tuple[int, ...]:
        """Every status's level, in `statuses` order but the estimates' always present:
        a change of any is a reason to publish."""
        joints = tuple(WARN if s else OK for s in self.core.saturated)
        return (
            *joints,
            *((ERROR if self.core.law_failure else OK,) if self.core.plugin else ()),
            WARN if self.supervisor.estimates_stale else OK,
            self.setpoints_level(now),
            self.state_level(),
            ERROR if self.intruders.intruded else OK,
            WARN if self.supervisor.link.faulty(now) else OK,
            WARN if any(g.dropped for g in self.gates) else OK,
        )

    # --- statuses --------------------------------------------------------------------

    def statuses(self, now: int, steady_ns: int) -> list[NamedStatus]:
        out: list[NamedStatus] = [
            (f"controller: {name}", name, self.joint(j)) for j, name in enumerate(JOINT_NAMES)
        ]
        if self.core.plugin is not None:
            out.append(("controller: law", "controller", self.law()))
        if self.uses_estimates:
            out.append(("controller: estimates", "controller", self.estimates()))
        out.append(("controller: setpoints", "controller", self.setpoints(now)))
        out.append(("controller: state", "controller", self.state(now)))
        out.append(("controller: intruders", "controller", self.intruders_status(steady_ns)))
        out.append(("controller: master link", "controller", self.master_link(now)))
        out.append(("controller: input", "controller", self.input()))
        return out

    def joint(self, j: int) -> Status:
        sat = bool(self.core.saturated[j])
        values: dict[str, object] = {"controller": self.kind, "saturated": sat}
        if isinstance(self.core.law, AdaptiveFuzzyOflc):
            values["gain_scale"] = float(self.core.gain_scale[j])
        return (
            WARN if sat else OK,
            "torque saturated" if sat else f"{self.kind} tracking",
            values,
        )

    def law(self) -> Status:
        """A plug-in law: OK while it runs, ERROR once it failed (the FLC took over)."""
        failure = self.core.law_failure
        values: dict[str, object] = {"controller": self.kind, "plugin": self.core.plugin}
        if failure is None:
            return OK, f"control law plug-in {self.kind} in use", values
        return ERROR, f"{failure}; the FLC on the measurement", values

    def estimates(self) -> Status:
        stale = self.supervisor.estimates_stale
        return (
            WARN if stale else OK,
            STALE_MESSAGE if stale else "observer estimates in use",
            {
                "controller": self.kind,
                "estimate_timeout_s": self.estimate_timeout_s,
                "fallback_steps": self.supervisor.fallbacks,
            },
        )

    def setpoints(self, now: int) -> Status:
        sup = self.supervisor
        hold = sup.hold
        _, message, values = status_of_watchdog(sup.setpoint_watch, now)
        level = self.setpoints_level(now)
        phase = hold.phase(now)
        if sup.setpoint_watch.tripped:
            message += ": holding"
        elif level == STALE and sup.lockstep:
            message = "no setpoint delivered yet: holding"
        elif level == STALE:
            message = "no setpoint delivered yet: no commands (the plant brakes)"
        elif sup.latest_setpoint is None:
            message = "waiting for the first setpoint"
        elif phase == "recovering":
            message += f" (back from a hold over {hold.recover_ns * 1e-9:g} s)"
        values.update(
            {
                "topic": contract.SLAVE_SETPOINT_JS.name,
                "reference": phase,
                "holding_for": ", ".join(sup.causes(self.intruders.intruded)),
                "holds": hold.holds,
                "recover_s": hold.recover_ns * 1e-9,
                "lockstep_fallback_steps": sup.setpoint_fallbacks,
            }
        )
        return level, message, values

    def lockstep_state_message(self) -> str:
        assert self.pairer is not None
        return (
            f"no state for more than {self.pairer.state_wait_s:g} s of wall time after "
            f"the command of {self.lockstep_stamp() * 1e-9:.3f} s: /clock stands still "
            "(the plant or the bridge stopped?)"
        )

    def state(self, now: int) -> Status:
        values: dict[str, object]
        if self.pairer is not None:
            stale = self.pairer.state_stale
            message = self.lockstep_state_message() if stale else "states arriving"
            values = {
                "lockstep_state_wait_s": self.pairer.state_wait_s,
                "stale_episodes": self.pairer.state_stale_episodes,
            }
        else:
            watch = self.supervisor.state_watch
            _, message, values = status_of_watchdog(watch, now)
            if watch.tripped:
                message += ": holding the last measured position"
            values["hold_commands"] = self.supervisor.hold_commands
        values["topic"] = contract.MEASURED_JS.name
        return self.state_level(), message, values

    def intruders_status(self, steady_ns: int) -> Status:
        monitor = self.intruders
        if monitor.intruded:
            message = (
                "; ".join(monitor.describe(steady_ns)) + ": its setpoints are ignored, holding"
            )
        else:
            message = (
                "only "
                + ", ".join(f"{'/'.join(w.expected)} on {t}" for t, w in monitor.watches.items())
                + " publishing setpoints"
            )
        values: dict[str, object] = {
            **monitor.values(steady_ns),
            "ignored_setpoints": self.supervisor.ignored_setpoints,
        }
        return ERROR if monitor.intruded else OK, message, values

    def master_link(self, now: int) -> Status:
        link = self.supervisor.link
        return (
            WARN if link.faulty(now) else OK,
            link.message(now),
            {**link.values(), "topic": contract.SLAVE_SETPOINT_JS.name},
        )

    def input(self) -> Status:
        level, message, values = status_of_gates(self.gates)
        for gate in self.gates:
            values[f"dropped {gate.topic}"] = gate.dropped
        values["reordered_setpoints"] = self.supervisor.reordered_setpoints
        return level, message, values


class DiagnosticsSchedule:
    """When to publish: on a change of level and every `every` commands (a command); on a
    change of level only (`event`: a wall-clock event; `poll`: the real-time timer, not
    before something happened)."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.last_levels: tuple[int, ...] | None = None

    def due(
        self, levels: tuple[int, ...], commands: int, *, event: bool = False, poll: bool = False
    ) -> bool:
        """True when a publication is due now (and then taken as done)."""
        if poll:
            if levels == self.last_levels:
                return False
            if self.last_levels is None and all(level == OK for level in levels):
                return False
        elif event:
            if levels == self.last_levels:
                return False
        elif levels == self.last_levels and commands % self.every != 1:
            return False
        self.last_levels = levels
        return True
