"""Which state the controller answers, with which setpoint and estimates (pure core).

Lock-step (`LockstepPairer`): the command for stamp t is computed once the state and the
setpoint message stamped t have arrived (and, for oflc / adaptive, both estimates
stamped t: the diagnosis node publishes them right after measurement t, from the command
of t-1, so nothing waits in a circle), and carries stamp t. A setpoint message with the
joint names but no positions and velocities says "the link delivered nothing new this
tick" (EMPTY): that stamp is answered with the last setpoint delivered. Anything older
than an answered stamp is dropped; a message for an answered stamp comes too late.

Deadlines run on the steady (wall) clock, `now_s` in seconds, since /clock stands still
while the plant waits for the command; each is armed by the first message of its kind,
so a slow start of the ring (discovery, imports) is no fault:

- a setpoint message `setpoint_wait_s` late is taken as "nothing delivered" (MISSING);
  a link end that has sent nothing since that fallback is taken as gone and the next
  states are answered at once (one wait, not one per step);
- estimates `estimate_wait_s` late: the stamp is answered without them (the node's FLC
  on the measurement); an observer that has sent nothing since is taken as gone: the
  following states are answered at once, until an estimate arrives again;
- no state `state_wait_s` after a command (before `duration_ns`, the plant's end of the
  run) is a stale state (the node reports it; there is nothing to command).

While an intruder publishes setpoints the stamp is answered without waiting for one
(IGNORED: the node holds anyway). Real time (`LatestEstimates`): each state is answered
at once with the latest estimates, unless they are older than the timeout.

Plain data in (stamps in integer ns, (4,) arrays), `Pair`s out; no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
#: (actuator-fault estimate [motor N*m], encoder-fault estimate [joint units]), (4,) each.
Estimates = tuple[FloatArray, FloatArray]

# How a lock-step stamp's setpoint was resolved.
DELIVERED = "delivered"  # a setpoint came for it
EMPTY = "empty"  # the link delivered nothing new in that tick (names-only message)
MISSING = "missing"  # no message within the setpoint wait (or the link end is gone)
IGNORED = "ignored"  # an intruder publishes: setpoints are not used

ACTUATOR = "actuator"  # /fdi/state_estimate effort
ENCODER = "encoder"  # /fdi/sensor_fault_estimate position


@dataclass(frozen=True)
class Pair:
    """A stamp ready to be answered: its state, its setpoint (how it was resolved, and
    the values when DELIVERED) and its estimates (None: answer without them)."""

    stamp_ns: int
    q: FloatArray
    qd: FloatArray
    setpoint: str
    q_d: FloatArray | None
    qd_d: FloatArray | None
    estimates: Estimates | None


@dataclass(frozen=True)
class Deadlines:
    """What a deadline check found: the stamp whose setpoint message was taken as
    nothing delivered (None: none), the pairs answered, and whether a stale-state
    episode began."""

    missing_setpoint_ns: int | None = None
    pairs: list[Pair] = field(default_factory=list)
    state_went_stale: bool = False


_Setpoint = tuple[str, FloatArray | None, FloatArray | None]


class LockstepPairer:
    """Pairs states, setpoint messages and estimates by stamp (module docstring).

    Each event method returns the pairs it made ready, in the order to answer them;
    `intruded` is whether an intruder publishes setpoints now.
    """

    def __init__(
        self,
        *,
        uses_estimates: bool,
        setpoint_wait_s: float,
        estimate_wait_s: float,
        state_wait_s: float,
        duration_ns: int = 0,
    ) -> None:
        self.uses_estimates = uses_estimates
        self.setpoint_wait_s = setpoint_wait_s
        self.estimate_wait_s = estimate_wait_s
        self.state_wait_s = state_wait_s
        self.duration_ns = duration_ns
        self.states: dict[int, tuple[FloatArray, FloatArray]] = {}
        self.setpoints: dict[int, _Setpoint] = {}
        self.estimates: dict[str, dict[int, FloatArray]] = {ACTUATOR: {}, ENCODER: {}}
        self.answered_ns: int | None = None
        # The stamp whose state and setpoint are here, waiting for its estimates, and the
        # steady time (s) after which it is answered without them; the same for a state
        # waiting for its setpoint message.
        self.estimate_waiting: tuple[int, float] | None = None
        self.setpoint_waiting: tuple[int, float] | None = None
        # The newest stamps any estimate / setpoint message came for (-1: none yet), and
        # whether the last answered stamp had to do without them.
        self.estimate_seen_ns = -1
        self.setpoint_seen_ns = -1
        self.estimates_fell_back = False
        self.setpoint_fell_back = False
        # Steady time since which the next state is owed (after a command).
        self.owed_since: float | None = None
        self.state_stale = False
        self.state_stale_episodes = 0

    def waits(self) -> list[float]:
        """The wall-clock waits in use [s] (the node's deadline timer runs at a fifth of
        the shortest)."""
        waits = [self.setpoint_wait_s, self.state_wait_s]
        if self.uses_estimates:
            waits.append(self.estimate_wait_s)
        return waits

    # --- events ----------------------------------------------------------------------

    def add_state(
        self, t: int, q: FloatArray, qd: FloatArray, now_s: float, intruded: bool
    ) -> list[Pair]:
        """A state stamped t (after `state_came`)."""
        self.states[t] = (q, qd)
        return self._try(t, now_s, intruded)

    def state_came(self) -> bool:
        """A state arrived: True when this ends a stale-state episode."""
        self.owed_since = None
        came_back = self.state_stale
        self.state_stale = False
        return came_back

    def add_setpoint(
        self,
        t: int,
        q_d: FloatArray | None,
        qd_d: FloatArray | None,
        now_s: float,
        intruded: bool,
    ) -> list[Pair]:
        """A setpoint message stamped t (q_d, qd_d None: the "nothing delivered" marker)."""
        self.setpoint_seen_ns = max(self.setpoint_seen_ns, t)
        if self.answered_ns is not None and t <= self.answered_ns:
            return []  # too late: that stamp was answered without it
        if q_d is not None and qd_d is not None:
            self.setpoints[t] = (DELIVERED, q_d, qd_d)
        else:
            self.setpoints[t] = (EMPTY, None, None)
        return self._try(t, now_s, intruded)

    def add_estimate(
        self, which: str, t: int, value: FloatArray, now_s: float, intruded: bool
    ) -> list[Pair]:
        """An estimate stamped t; `which` is ACTUATOR or ENCODER."""
        self.estimate_seen_ns = max(self.estimate_seen_ns, t)
        if self.answered_ns is not None and t <= self.answered_ns:
            return []  # too late: that stamp was answered without it
        self.estimates[which][t] = value
        return self._try(t, now_s, intruded)

    def retry(self, now_s: float, intruded: bool) -> list[Pair]:
        """Try every waiting state again (an intruder appeared: no setpoint is needed)."""
        pairs: list[Pair] = []
        for t in sorted(self.states):
            if t in self.states:
                pairs += self._try(t, now_s, intruded)
        return pairs

    def forget_setpoints(self) -> None:
        """Drop the buffered setpoint messages (they came while an intruder published)."""
        self.setpoints.clear()

    def check(self, now_s: float, intruded: bool) -> Deadlines:
        """The steady timer: answer a stamp whose setpoint message or estimates are
        overdue; see whether a state is overdue."""
        missing: int | None = None
        pairs: list[Pair] = []
        if self.setpoint_waiting is not None and now_s >= self.setpoint_waiting[1]:
            t = self.setpoint_waiting[0]
            self.setpoint_waiting = None
            if t in self.states and t not in self.setpoints:
                missing = t
                self.setpoints[t] = (MISSING, None, None)
                pairs += self._try(t, now_s, intruded)
        if self.estimate_waiting is not None and now_s >= self.estimate_waiting[1]:
            t = self.estimate_waiting[0]
            if t in self.states and t in self.setpoints:
                pairs.append(self._pair(t, None, now_s, intruded))
            else:
                self.estimate_waiting = None
        stale = (
            self.owed_since is not None
            and not self.state_stale
            and now_s - self.owed_since > self.state_wait_s
        )
        if stale:
            self.state_stale = True
            self.state_stale_episodes += 1
        return Deadlines(missing, pairs, stale)

    # --- pairing ---------------------------------------------------------------------

    def _try(self, t: int, now_s: float, intruded: bool) -> list[Pair]:
        """Stamp t's pair if everything it needs is here, else start waiting."""
        if t not in self.states:
            return []
        if t not in self.setpoints:
            if intruded:
                self.setpoints[t] = (IGNORED, None, None)  # holding anyway: no wait
            elif (
                self.setpoint_fell_back
                and self.answered_ns is not None
                and self.setpoint_seen_ns < self.answered_ns
            ):
                self.setpoints[t] = (MISSING, None, None)  # the link's end is gone
            else:
                armed = self.setpoint_seen_ns >= 0
                if armed and (self.setpoint_waiting is None or self.setpoint_waiting[0] != t):
                    self.setpoint_waiting = (t, now_s + self.setpoint_wait_s)
                return []
        estimates = None
        if self.uses_estimates:
            actuator, encoder = self.estimates[ACTUATOR], self.estimates[ENCODER]
            if t not in actuator or t not in encoder:
                silent = self.answered_ns is not None and self.estimate_seen_ns < self.answered_ns
                if self.estimates_fell_back and silent:
                    return [self._pair(t, None, now_s, intruded)]
                armed = self.estimate_seen_ns >= 0
                if armed and (self.estimate_waiting is None or self.estimate_waiting[0] != t):
                    self.estimate_waiting = (t, now_s + self.estimate_wait_s)
                return []
            estimates = (actuator[t], encoder[t])
        return [self._pair(t, estimates, now_s, intruded)]

    def _pair(self, t: int, estimates: Estimates | None, now_s: float, intruded: bool) -> Pair:
        """Take stamp t out as answered (with `estimates`, None: without them)."""
        q, qd = self.states.pop(t)
        kind, q_d, qd_d = self.setpoints.pop(t)
        self.estimate_waiting = None
        if self.setpoint_waiting is not None and self.setpoint_waiting[0] <= t:
            self.setpoint_waiting = None
        self.answered_ns = t
        # Anything older can no longer be answered in lock-step.
        for buffer in (self.states, self.setpoints):
            for old in [k for k in buffer if k < t]:
                del buffer[old]
        for est_buffer in self.estimates.values():
            for old in [k for k in est_buffer if k <= t]:
                del est_buffer[old]
        if kind == DELIVERED and intruded:
            kind = IGNORED
        self.setpoint_fell_back = kind == MISSING
        if self.uses_estimates:
            self.estimates_fell_back = estimates is None
        end = self.duration_ns > 0 and t >= self.duration_ns
        self.owed_since = None if (self.states or end) else now_s
        return Pair(t, q, qd, kind, q_d, qd_d, estimates)


class LatestEstimates:
    """Real time: the latest actuator- and encoder-fault estimates, used while neither is
    older than `timeout_ns` of message time."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.latest: dict[str, tuple[int, FloatArray]] = {}

    def take(self, which: str, t: int, value: FloatArray) -> None:
        self.latest[which] = (t, value)

    def at(self, t: int) -> Estimates | None:
        """The latest (actuator, encoder) estimates for a state stamped t, None when one
        is missing or older than the timeout."""
        actuator, encoder = self.latest.get(ACTUATOR), self.latest.get(ENCODER)
        if actuator is None or encoder is None:
            return None
        oldest = min(actuator[0], encoder[0])
        if t - oldest > self.timeout_s * 1e9:
            return None
        return actuator[1], encoder[1]
