"""Why the controller holds, and what its law tracks meanwhile (pure core).

When in doubt the slave holds still and the node says why. `HoldSupervisor` decides, for
each command, the reference the law is given:

- Hold (`controller_core.HoldReference`): the reference freezes at the position the law
  tracks (the measurement, less the encoder-fault estimate where one is used) with zero
  velocity, tracked with the configured law; when every cause cleared, it goes back to
  the live setpoint over `recover_s` (smoothstep, no jump), stretched so that it moves no
  faster than the master console's velocity limit (`recover_velocity`).
- Causes (`causes`): an intruder publishing setpoints; no setpoint delivered yet; none
  delivered for more than `setpoint_timeout_s` (lock-step: of stamps; real time: of the
  node clock, checked at each state and on a timer); and in real time no state for
  `state_timeout_periods` control periods (`tick`: a timer then commands, each period,
  the law's torque at the last state with reference = its position, zero velocity).
- Fallback: a step of an observer-based law without estimates is answered by the FLC on
  the measurement (counted in `fallbacks`, `estimates_stale` until estimates come).

It also keeps the setpoint stream's record: the latest setpoint delivered, the ignored
(intruder) and missing (lock-step) ones, and the master link (`LinkMonitor`: missing,
late, reordered). Stamps and clocks in integer ns (message time in lock-step, the node
clock in real time); no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS
from sinus_common.safety import Watchdog
from sinus_ftc_controller.controller_core import ControllerCore, HoldReference, LinkMonitor
from sinus_ftc_controller.pairing import DELIVERED, IGNORED, MISSING, Estimates, Pair

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LawInputs:
    """One command's inputs to `ControllerCore.command`, and what changed on the way:
    `fell_back` (answered without estimates), `hold_began` (the causes, when this step
    began a hold), `released` (this step ended one)."""

    stamp_ns: int
    q: FloatArray
    qd: FloatArray
    q_d: FloatArray
    qd_d: FloatArray
    estimates: Estimates | None
    desired_acceleration: FloatArray | None
    fell_back: bool = False
    hold_began: tuple[str, ...] | None = None
    released: bool = False

    def command(self, core: ControllerCore) -> FloatArray:
        """The motor torques (4,) [N*m] the core computes from these inputs."""
        return core.command(
            self.stamp_ns,
            self.q,
            self.qd,
            self.q_d,
            self.qd_d,
            self.estimates,
            desired_acceleration=self.desired_acceleration,
        )


class HoldSupervisor:
    """The hold decisions and the setpoint record (module docstring)."""

    def __init__(
        self,
        hold: HoldReference,
        link: LinkMonitor,
        *,
        setpoint_timeout_ns: int,
        state_timeout_ns: int,
        lockstep: bool,
        uses_estimates: bool,
    ) -> None:
        self.hold = hold
        self.link = link
        self.setpoint_watch = Watchdog("setpoints", setpoint_timeout_ns)
        self.state_watch = Watchdog("states", state_timeout_ns)
        self.lockstep = lockstep
        self.uses_estimates = uses_estimates
        # The last setpoint delivered (stamp, q_d, qd_d): what is tracked.
        self.latest_setpoint: tuple[int, FloatArray, FloatArray] | None = None
        self.last_state: tuple[int, FloatArray, FloatArray] | None = None
        self.first_state_ns: int | None = None  # real time: node clock at the first state
        self.last_estimates: Estimates | None = None
        self.estimates_stale = False
        self.fallbacks = 0
        self.commands = 0
        self.hold_commands = 0
        self.last_command_ns: int | None = None  # the stamp of the last command sent
        self.late_states = 0  # real time: states older than the last command, not answered
        self.ignored_setpoints = 0
        self.setpoint_fallbacks = 0  # lock-step stamps answered with no setpoint message
        self.reordered_setpoints = 0

    # --- setpoints -------------------------------------------------------------------

    def lockstep_setpoint(self, pair: Pair) -> None:
        """Lock-step: the setpoint of a stamp about to be answered, as the pairer
        resolved it."""
        t = pair.stamp_ns
        if pair.setpoint == DELIVERED and pair.q_d is not None and pair.qd_d is not None:
            self.latest_setpoint = (t, pair.q_d, pair.qd_d)
            self.setpoint_watch.feed(t)
            self.link.delivered(t, t)
        elif pair.setpoint == IGNORED:
            self.ignored_setpoints += 1
        else:
            self.setpoint_fallbacks += pair.setpoint == MISSING
            self.link.missed(t)
        self.setpoint_watch.check(t)

    def setpoint(self, t: int, q_d: FloatArray, qd_d: FloatArray, now: int, intruded: bool) -> None:
        """Real time: a setpoint stamped t arrived at `now` (an intruder's: ignored)."""
        if intruded:
            self.ignored_setpoints += 1
            return
        self.latest_setpoint = (t, q_d, qd_d)
        self.setpoint_watch.feed(now)
        self.link.delivered(t, now, age_ns=now - t, count_gaps=True)

    def reordered(self, now: int) -> None:
        """Real time: a setpoint older than one already taken (not used)."""
        self.reordered_setpoints += 1
        self.link.reordered(now)

    # --- states ----------------------------------------------------------------------

    def lockstep_state(self, t: int, q: FloatArray, qd: FloatArray) -> None:
        self.last_state = (t, q, qd)
        self.state_watch.feed(t)

    def state(self, t: int, q: FloatArray, qd: FloatArray, now: int) -> bool:
        """Real time: a state stamped t arrived at `now`; True when the states were
        stale until now."""
        self.last_state = (t, q, qd)
        if self.first_state_ns is None:
            self.first_state_ns = now
        recovered = self.state_watch.feed(now)
        self.setpoint_watch.check(now)
        return recovered

    def tick(self, now: int) -> bool:
        """Real time, every control period: the watchdogs. True when the states are
        stale while commanding: the last state is to be held (`hold_last_state`)."""
        self.setpoint_watch.check(now)
        stale = self.state_watch.check(now)
        return stale and self.last_state is not None and self.latest_setpoint is not None

    # --- decisions -------------------------------------------------------------------

    def causes(self, intruded: bool) -> list[str]:
        """Why the controller holds now (empty: it tracks the setpoints)."""
        causes = []
        if intruded:
            causes.append("intruders")
        if self.latest_setpoint is None:
            causes.append("no setpoint delivered yet")
        elif self.setpoint_watch.tripped:
            causes.append("setpoints stale")
        if not self.lockstep and self.state_watch.tripped:
            causes.append("states stale")
        return causes

    def no_setpoint_yet(self, now: int) -> bool:
        """States came but no setpoint was ever delivered: lock-step holds (once it
        answered), real time does not command (after setpoint_timeout_s of states)."""
        if self.latest_setpoint is not None:
            return False
        if self.lockstep:
            return self.commands > 0
        first = self.first_state_ns
        return first is not None and now - first > self.setpoint_watch.timeout_ns

    def answer(
        self,
        t: int,
        q: FloatArray,
        qd: FloatArray,
        estimates: Estimates | None,
        intruded: bool,
    ) -> LawInputs | None:
        """The command for the state (q, qd) stamped t, with `estimates` (None: none, or
        a fallback step); None when t is not after the last command sent (real time: a
        state older than a hold command is not answered: commands go forward in time)."""
        if self.last_command_ns is not None and t <= self.last_command_ns:
            self.late_states += 1
            return None
        fell_back = False
        if self.uses_estimates:
            self.estimates_stale = estimates is None
            if estimates is None:
                self.fallbacks += 1
                fell_back = True
        causes = self.causes(intruded)
        began = released = False
        if causes:
            tracked = q if estimates is None else q - estimates[1]
            began = self.hold.hold(tracked, t)
        else:
            released = self.hold.release(t)
        live = self.latest_setpoint
        if live is not None and not self.lockstep:
            live = (t, self.setpoint_at(t, live), live[2])
        q_d, qd_d = self.hold.reference(
            t, None if live is None else live[1], None if live is None else live[2]
        )
        accel = np.zeros(N_JOINTS) if self.hold.holding else None
        self.last_estimates = estimates
        self._commanded(t)
        return LawInputs(
            t,
            q,
            qd,
            q_d,
            qd_d,
            estimates,
            accel,
            fell_back=fell_back,
            hold_began=tuple(causes) if began else None,
            released=released,
        )

    def setpoint_at(self, t: int, setpoint: tuple[int, FloatArray, FloatArray]) -> FloatArray:
        """Real time: the setpoint position at the state's stamp `t`, extrapolated from
        the latest setpoint (stamped t_sp) with its own velocity over t - t_sp, at most
        the setpoint timeout either way. The console samples on its own clock, so the
        latest setpoint is up to a period (and the link's delay) older than the state it
        answers; tracking it as it is put the slave that far behind the master (lock-step
        pairs equal stamps: nothing to extrapolate there)."""
        t_sp, q_d, qd_d = setpoint
        limit = self.setpoint_watch.timeout_ns
        dt_ns = min(max(t - t_sp, -limit), limit)
        if dt_ns == 0:
            return q_d
        return q_d + qd_d * (dt_ns * 1e-9)

    def hold_last_state(self, now: int, intruded: bool) -> LawInputs:
        """Real time, no states: the law at the last state with its (tracked) position as
        the reference, zero velocity: the torque that holds the joint where it was last
        seen, stamped `now`."""
        assert self.last_state is not None
        _, q, _ = self.last_state
        estimates = self.last_estimates
        tracked = q if estimates is None else q - estimates[1]
        began = self.hold.hold(tracked, now)
        zeros = np.zeros(N_JOINTS)
        self.hold_commands += 1
        self._commanded(now)
        causes = tuple(self.causes(intruded)) if began else None
        return LawInputs(now, q, zeros, tracked, zeros, estimates, zeros, hold_began=causes)

    def _commanded(self, t: int) -> None:
        self.last_command_ns = t
        self.commands += 1
