"""The plant's stepping and braking machine (pure core: no rclpy, no clock of its own).

The plant node feeds it what happens (a command message, a timer, the graph) with the
time it happened (`Now`: the steady wall clock and, in real time, the node's clock, in
integer ns) and carries out the actions it returns, in order: `Step` (the plant
integrates one period under a torque, or braked), `PublishState`, `PublishDiagnostics`,
`Pace` (start or stop the lock-step brake pace timer), `Dropped` and `Log`.

Lock-step (the plant owns /clock): step k is taken only on the command stamped k (the
stamp of the state published last), `start` publishes step 0. Real time: `on_timer`
steps with the latest good command, braked while none came for `command_timeout_s` (and
until the first one).

Fail safe:

- Every command passes an `InputGate` (four finite efforts within twice the nominal
  torque limit, stamp in order and near the plant's clock). A bad one is dropped,
  counted and never applied (`plant: input`). Lock-step: a bad message stamped with the
  step the plant waits on is that step's command, so the step is braked at once. The
  gate's order check never looks past the awaited step, so no message, however stamped,
  can make the plant refuse the real command for its step.
- Command watchdog (`plant: commands` STALE "no commands for N ms (limit L ms):
  braking", OK again by itself). Real time: brake while no good command came for
  `command_timeout_s`. Lock-step, from the first command on (the wait is armed by it,
  not by `start`: how long the ring takes to carry step 0 round depends on discovery
  and load): when the command for the awaited step has not come
  `lockstep_command_wait_s` of WALL time after the state went out (`check_commands`,
  a steady-clock timer), that step is braked, and the plant goes on braking one step per
  `lockstep_brake_period_s` of wall time (`on_pace`; 10 ms: a fifth of real time at
  500 Hz), so /clock advances, the graph is not flooded, and a restarted controller
  catches up. A command for the current step is applied at once and ends it; any other
  good command (a late one, from a controller catching up) shows its sender alive: the
  braking stops and the plant waits for the current step's command again.
- Intruders (safety.IntruderMonitor over /slave/plant/servo_jf and /slave/servo_jf): by
  each message's publication sequence number and by the ROS graph (`poll_intruders`). A
  message of the intruder's on /slave/plant/servo_jf is refused, never applied. While an
  intruder publishes every command is ignored and the plant brakes (lock-step: each
  awaited step is braked when its command arrives, so the pace stays); `plant: commands`
  is ERROR naming the node, with `detected_wall_time` and `named_wall_time`.

Diagnostics: `plant: commands` and `plant: input` (and in real time `plant: timing`:
achieved rate, late fraction, command latency; `sinus_common.timing`), at once on a
change of level and
every `diagnostics_period_s` of the plant's time, stamped with it (lock-step: the stamp
of the last step taken, published before the next state). Their values depend on the
wall clock only when they are not OK, so a healthy lock-step run publishes the same
statuses every time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from sinus_common import contract, safety
from sinus_common.gates import InputGate, PhysicalRange, counts
from sinus_common.joints import N_JOINTS
from sinus_common.reading import MessageError, stamp_ns
from sinus_common.timing import LoopTiming
from sinus_robot_sim.params import PlantConfig

FloatArray = npt.NDArray[np.float64]

#: The command streams that reach the plant and who alone may publish on them.
WATCHED_TOPICS = (contract.PLANT_SERVO_JF.name, contract.SERVO_JF.name)
COMMANDS_STATUS = "plant: commands"
INPUT_STATUS = "plant: input"
TIMING_STATUS = "plant: timing"
#: Real time: a late timer integrates at most this many periods at once (100 ms at 500 Hz).
MAX_CATCH_UP_PERIODS = 50

#: (name, level, message, values) of one diagnostic status.
Status = tuple[str, int, str, dict[str, object]]


class Now(NamedTuple):
    """When something happened: the steady wall clock [ns] and, in real time, the node's
    clock [ns] (None in lock-step, where the plant's time is its step)."""

    wall_ns: int
    clock_ns: int | None = None


@dataclass(frozen=True)
class Step:
    """Integrate one period under `tau` [N*m], or braked with no motor torque (None)."""

    tau: FloatArray | None


@dataclass(frozen=True)
class PublishState:
    """Publish the measured state (and lock-step /clock) stamped `t_ns`, after step
    `step_index` (the backbone goes out every `backbone_every` steps)."""

    t_ns: int
    step_index: int


@dataclass(frozen=True)
class PublishDiagnostics:
    stamp_ns: int
    statuses: tuple[Status, ...]


@dataclass(frozen=True)
class Pace:
    """Lock-step: start (True) or stop the wall-clock timer of the braked steps."""

    on: bool


@dataclass(frozen=True)
class Dropped:
    """A bad command was dropped (count it on `topic`, warn with `text`, throttled)."""

    topic: str
    text: str


@dataclass(frozen=True)
class Log:
    """A line for the node's log; `throttled` (warnings only): at most once a second."""

    level: str  # "info", "warning" or "error"
    text: str
    throttled: bool = False


Action = Step | PublishState | PublishDiagnostics | Pace | Dropped | Log


def readable_stamp(msg: Any) -> int | None:
    """The message's header stamp [ns], None when it has none readable."""
    try:
        return stamp_ns(msg.header.stamp)
    except (AttributeError, TypeError, ValueError, OverflowError):
        return None


class PlantStepper:
    """The plant's decisions (module text). `lockstep`: the plant owns /clock; `physical`:
    what a command may hold; `adopt_after_ns`, `clear_after_ns`: the sequence guards'
    timing; `epoch` (s since the epoch) dates intruder detections."""

    def __init__(
        self,
        config: PlantConfig,
        *,
        lockstep: bool,
        physical: PhysicalRange | None,
        adopt_after_ns: int,
        clear_after_ns: int,
        epoch: Callable[[], float],
        step_period_ns: int,
    ) -> None:
        self.lockstep = lockstep
        self.dt_ns = step_period_ns
        self.duration_ns = round(config.duration_s * 1e9) if config.duration_s > 0.0 else None
        timeout_s = config.lockstep_command_wait_s if lockstep else config.command_timeout_s
        self.watchdog = safety.Watchdog("commands", round(timeout_s * 1e9))
        self.gate = InputGate(contract.PLANT_SERVO_JF.name, ("effort",), physical)
        self.intruders = safety.IntruderMonitor(
            {topic: contract.EXPECTED_PUBLISHERS[topic] for topic in WATCHED_TOPICS},
            adopt_after_ns=adopt_after_ns,
            clear_after_ns=clear_after_ns,
            epoch=epoch,
        )
        self.step_index = 0
        self.started = False
        self.done = False
        # Real time: where the integration has got to [ns of the node clock], and the
        # periods a late timer integrated at once or had to drop.
        self.stepped_until_ns: int | None = None
        self.caught_up_periods = 0
        self.dropped_periods = 0
        # Real time: the latest good command, and whether one came (since an intruder).
        self.command: FloatArray = np.zeros(N_JOINTS)
        self.got_command = False
        self.pacing = False  # lock-step: braking one step per lockstep_brake_period_s
        self.braked_steps = 0
        self.ignored_commands = 0  # good commands ignored while an intruder publishes
        self.diag_period_ns = round(config.diagnostics_period_s * 1e9)
        # Real time: the achieved rate and the commands that came too late for the step
        # after the state they answer (`plant: timing`); lock-step has no deadlines.
        self.timing = None if lockstep else LoopTiming(step_period_ns)
        self.next_diagnostics_ns = 0
        self.last_diagnostics_key: tuple[object, ...] | None = None

    @property
    def t_ns(self) -> int:
        """The plant's time: the stamp of the state published last (lock-step)."""
        return self.step_index * self.dt_ns

    @property
    def intruded(self) -> bool:
        return self.intruders.intruded

    def stepping(self) -> bool:
        """Lock-step: the plant waits for a command (started and not done)."""
        return self.started and not self.done

    def start(self, now: Now) -> list[Action]:
        """/slave/plant/start: lock-step, publish step 0; real time, arm the watchdog (the
        node starts its step timer). Nothing the second time."""
        out: list[Action] = []
        if self.started:
            return out
        self.started = True
        if self.lockstep:
            # Before the first command the slave has not moved, and lock-step time
            # stands still until it comes: the watchdog is armed by that command.
            out.append(PublishState(self.t_ns, self.step_index))
            self._diagnostics(None, now, out)
        else:
            clock_ns = _clock(now)
            self.watchdog.feed(clock_ns)
            self._diagnostics(clock_ns, now, out)
        return out

    # --- commands -------------------------------------------------------------------------

    def on_command(
        self, msg: Any, seq: int | None, now: Now, query: safety.PublisherQuery
    ) -> list[Action]:
        """A message on /slave/plant/servo_jf with its publication sequence number."""
        out: list[Action] = []
        if not self._watched(self.gate.topic, seq, now, query, out):
            return out  # an intruder's: never applied, nor checked against the gate's order
        stamp = readable_stamp(msg)
        gate_now: int | None
        if self.lockstep:
            # Step k waits for the command stamped k: the order check starts after the
            # step before it, whatever was accepted so far (a message stamped ahead, sent
            # by an intruder or a broken node, must not make the real command look old).
            before = self.t_ns - self.dt_ns
            if self.gate.last_ns is not None and self.gate.last_ns > before:
                self.gate.last_ns = before if before >= 0 else None
            # A command stamped before the awaited step is never applied, so its age does
            # not matter: a controller catching up after braking (or a restart) is late,
            # not wrong. Stamps from the awaited step on are checked against the clock.
            gate_now = self.t_ns if stamp is None or stamp >= self.t_ns else None
        else:
            gate_now = _clock(now)
        try:
            t, values = self.gate.accept(msg, gate_now)
        except MessageError as exc:
            out.append(Dropped(self.gate.topic, f"{exc}: dropped"))
            if self.lockstep and self.stepping() and stamp == self.t_ns:
                self._advance(None, now, out)  # the command for this step is bad: brake it
            else:
                self._diagnostics(gate_now if not self.lockstep else None, now, out)
            return out
        if self.lockstep:
            self._lockstep_command(t, values["effort"], now, out)
        elif self.intruded:
            self.ignored_commands += 1
        else:
            self.command = values["effort"]
            self.got_command = True
            if self.timing is not None:
                self.timing.answer(t, _clock(now))
            if self.watchdog.feed(_clock(now)):
                out.append(Log("info", "commands are back"))
        return out

    def _lockstep_command(self, t: int, tau: FloatArray, now: Now, out: list[Action]) -> None:
        if not self.stepping():
            return
        if t != self.t_ns:
            # Not the command for the step the plant waits on. A late one still shows its
            # sender alive (catching up): stop braking and wait for the current step's as
            # long as commands keep coming; lock-step time stands still meanwhile.
            if not self.intruded:
                self._stop_pacing(out)
                if self.watchdog.feed(now.wall_ns):
                    out.append(
                        Log("info", "commands are back (late): waiting for the current step")
                    )
                    self._diagnostics(None, now, out)
            return
        if self.intruded:
            self.ignored_commands += 1
            self._advance(None, now, out)
        else:
            self._advance(tau, now, out)

    def _advance(
        self, tau: FloatArray | None, now: Now, out: list[Action], *, paced: bool = False
    ) -> None:
        """Lock-step: one step under `tau`, or braked (None); then the next state.

        `paced`: a braking step of the wall-clock pace (commands silent), which does not
        restart the wait for a command.
        """
        out.append(Step(tau))
        if tau is None:
            self.braked_steps += 1
        self.step_index += 1
        if self.duration_ns is not None and self.t_ns >= self.duration_ns:
            self.done = True
        if not paced or self.done:
            self._stop_pacing(out)
        if not paced and self.watchdog.feed(now.wall_ns):
            out.append(Log("info", "commands are back"))  # the wait restarts from here
        # The statuses of the step just taken go out before the next state, so nothing
        # another node stamps earlier can follow them on /diagnostics.
        self._diagnostics(None, now, out)
        out.append(PublishState(self.t_ns, self.step_index))

    def check_commands(self, now: Now) -> list[Action]:
        """Lock-step, steady-clock timer: brake a step whose command is overdue."""
        out: list[Action] = []
        if not self.stepping() or self.pacing:
            return out
        if self.watchdog.check(now.wall_ns):
            text = f"{self.watchdog.message(now.wall_ns)}: braking"
            out.append(Log("warning", text, throttled=True))
            self.pacing = True
            out.append(Pace(True))
            self._advance(None, now, out, paced=True)
        return out

    def on_pace(self, now: Now) -> list[Action]:
        """Lock-step, one period of wall time while commands are silent: brake a step."""
        out: list[Action] = []
        if not self.pacing or not self.stepping():
            self._stop_pacing(out)
        else:
            self._advance(None, now, out, paced=True)
        return out

    def _stop_pacing(self, out: list[Action]) -> None:
        if self.pacing:
            self.pacing = False
            out.append(Pace(False))

    def on_timer(self, now: Now) -> list[Action]:
        """Real time: the periods since the last step with the latest command, braked
        without a fresh one, then the state.

        Physics does not wait for the software: a timer that fires late (a loaded
        machine) integrates every period that has passed since the last step (at most
        MAX_CATCH_UP_PERIODS; beyond, the rest is dropped and counted), so the slave's time
        stays the wall clock's and a lagging loop shows as late commands, not as a slave
        that moves in slow motion."""
        clock_ns = _clock(now)
        stale = self.watchdog.check(clock_ns) or not self.got_command
        out: list[Action] = []
        if self.stepped_until_ns is None:
            periods = 1
            self.stepped_until_ns = clock_ns
        else:
            periods = max(1, (clock_ns - self.stepped_until_ns) // self.dt_ns)
            if periods > MAX_CATCH_UP_PERIODS:
                self.dropped_periods += periods - MAX_CATCH_UP_PERIODS
                self.stepped_until_ns = clock_ns - MAX_CATCH_UP_PERIODS * self.dt_ns
                periods = MAX_CATCH_UP_PERIODS
            self.stepped_until_ns += periods * self.dt_ns
        self.caught_up_periods += periods - 1
        for _ in range(periods):
            if stale or self.intruded:
                out.append(Step(None))
                self.braked_steps += 1
            else:
                out.append(Step(self.command))
        self.step_index += 1
        if self.timing is not None:
            self.timing.step(clock_ns, clock_ns)
        out.append(PublishState(clock_ns, self.step_index))
        self._diagnostics(clock_ns, now, out)
        return out

    # --- intruders ------------------------------------------------------------------------

    def on_watched(
        self, topic: str, seq: int | None, now: Now, query: safety.PublisherQuery
    ) -> list[Action]:
        """A message on a watched stream that only matters for who sent it."""
        out: list[Action] = []
        self._watched(topic, seq, now, query, out)
        return out

    def _watched(
        self,
        topic: str,
        seq: int | None,
        now: Now,
        query: safety.PublisherQuery,
        out: list[Action],
    ) -> bool:
        """True when the expected node sent the message."""
        accepted = self.intruders.on_message(topic, seq, now.wall_ns, query)
        if not accepted or self.intruded:
            self._check_intruders(now, out)
        return accepted

    def poll_intruders(self, now: Now, query: safety.PublisherQuery) -> list[Action]:
        """Steady-clock timer: who else publishes on the command streams?"""
        self.intruders.poll(query, now.wall_ns)
        out: list[Action] = []
        self._check_intruders(now, out)
        return out

    def _check_intruders(self, now: Now, out: list[Action]) -> None:
        """Act on an episode's start or end, and on the graph naming the intruder."""
        named_before = self.intruders.named_wall_time
        stamp = None if self.lockstep else _clock(now)
        if not self.intruders.update(now.wall_ns):
            if self.intruded and self.intruders.named_wall_time != named_before:
                out.append(Log("error", "; ".join(self.intruders.describe(now.wall_ns))))
                self._diagnostics(stamp, now, out)
            return
        if self.intruded:
            self.got_command = False  # real time: afterwards, only a fresh command moves
            for line in self.intruders.describe(now.wall_ns):
                out.append(Log("error", f"{line}: ignoring all commands, braking"))
        else:
            out.append(Log("warning", "intruders gone: commands accepted again"))
        self._diagnostics(stamp, now, out)

    # --- diagnostics ----------------------------------------------------------------------

    def commands_level(self) -> int:
        if self.intruded:
            return safety.ERROR
        return safety.STALE if self.watchdog.tripped else safety.OK

    def commands_status(self, wall_ns: int, now_ns: int) -> tuple[int, str, dict[str, object]]:
        """`plant: commands`: ERROR (intruder) before STALE (silence, up to `now_ns`)
        before OK."""
        values: dict[str, object] = {
            "mode": "lockstep" if self.lockstep else "realtime",
            "timeout_ms": self.watchdog.timeout_ns * 1e-6,
            "trips": self.watchdog.trips,
            "braked_steps": self.braked_steps,
            "ignored_commands": self.ignored_commands,
            **self.intruders.values(wall_ns),
        }
        if self.intruded:
            text = "; ".join(self.intruders.describe(wall_ns))
            return safety.ERROR, f"{text}: commands ignored, braking", values
        if self.watchdog.tripped:
            _, text, watchdog_values = safety.status_of_watchdog(self.watchdog, now_ns)
            values.update(watchdog_values)
            return safety.STALE, f"{text}: braking", values
        return safety.OK, "applying commands", values

    def _diagnostics(self, t_ns: int | None, now: Now, out: list[Action]) -> None:
        """The statuses on a change of level, or when the period is due, stamped with the
        plant's time: lock-step (t_ns None), the stamp of the last step taken (0 before
        the first), which every other node has reached already, so /diagnostics stays in
        stamp order; real time, the node's clock t_ns."""
        if not self.started:
            return
        t = max(0, self.t_ns - self.dt_ns) if t_ns is None else t_ns
        key = (
            self.commands_level(),
            safety.WARN if self.gate.dropped else safety.OK,
            tuple(self.intruders.names()),
            None if self.timing is None else self.timing.level(),
        )
        if key == self.last_diagnostics_key and t < self.next_diagnostics_ns:
            return
        self.last_diagnostics_key = key
        self.next_diagnostics_ns = t + self.diag_period_ns
        silence_now = now.wall_ns if self.lockstep else t
        commands = (COMMANDS_STATUS, *self.commands_status(now.wall_ns, silence_now))
        gate = (INPUT_STATUS, *safety.status_of_gates([self.gate]))
        statuses: tuple[Status, ...] = (commands, gate)
        if self.timing is not None:
            level, text, values = self.timing.status()
            values["caught_up_periods"] = self.caught_up_periods
            values["dropped_periods"] = self.dropped_periods
            statuses = (*statuses, (TIMING_STATUS, level, text, values))
        out.append(PublishDiagnostics(t, statuses))

    def stats(self) -> dict[str, object]:
        """The safety counts the node adds to its run statistics."""
        return {
            "rejected": {self.gate.topic: counts([self.gate])},
            "braked_steps": self.braked_steps,
            "ignored_commands": self.ignored_commands,
            "watchdog_trips": self.watchdog.trips,
            "caught_up_periods": self.caught_up_periods,
            "dropped_periods": self.dropped_periods,
            "intruders_seen": [n for w in self.intruders.watches.values() for n in w.history],
            "intruder_messages_refused": sum(g.foreign for g in self.intruders.guards.values()),
        }


def _clock(now: Now) -> int:
    if now.clock_ns is None:
        raise ValueError("real time needs the node's clock (Now.clock_ns)")
    return now.clock_ns
