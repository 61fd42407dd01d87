"""What the bridge decides (pure core: no rclpy, no clock of its own).

The bridge node hands each received message here with the time it came (the steady wall
clock for the sender guards, the node's clock for the input gates), and is told what to
relay and publish:

- `sender`: whether a message on /slave/servo_jf or /master/setpoint_js is the expected
  publisher's to relay (safety.SequenceGuard by publication sequence numbers, a new
  publisher only once the graph names it), and while a second publisher is on a stream
  the expected one's are held back too, counted in `withheld` (the plant and the
  controller, watching the same stream, brake and hold meanwhile). Under load a rogue
  publishing on the wall clock can count as many messages as a lock-step publisher, and
  where the two numberings meet no message can be told apart by its number.
- `accept`: the stream's input gate (sinus_common.gates).
- `command`, `measured`: the scenario's actuator and sensor faults (faults.FaultInjector)
  at the message's scenario time: lock-step stamps count from 0; in real time scenario
  time counts from the stamp of the first message accepted.
- `setpoint_lockstep`, `send_real_time`, `due_setpoints`: the master link's faults
  (link.MasterLink through link.LockstepRelay, or link.DelayQueue in real time).
- `truth`, `input_status`: when /fault/truth and `bridge: input` are due (at the first
  message, on a change, and every period of message time).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from sinus_common import contract
from sinus_common.gates import FloatArray, InputGate, PhysicalRange
from sinus_common.reading import NS_PER_S
from sinus_common.safety import PublisherQuery, SequenceGuard, only_expected, status_of_gates
from sinus_robot_sim.faults import FaultInjector, FaultSpec, JointTruth
from sinus_robot_sim.link import DelayQueue, LinkFault, LinkTruth, LockstepRelay, MasterLink
from sinus_robot_sim.params import BridgeConfig

#: The streams a second publisher may not reach the plant or the controller on.
GUARDED_TOPICS = (contract.SERVO_JF.name, contract.MASTER_SETPOINT_JS.name)
#: Each gated stream and the channels the bridge reads from it.
GATED_CHANNELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (contract.SERVO_JF.name, ("effort",)),
    (contract.PLANT_MEASURED_JS.name, ("position", "velocity", "effort")),
    (contract.MASTER_SETPOINT_JS.name, ("position", "velocity")),
)

#: (stamp ns, level, message, values) of a `bridge: input` status to publish.
InputStatus = tuple[int, int, str, dict[str, object]]
#: The per-joint truth and (with link faults) the link's, to publish on /fault/truth.
Truth = tuple[tuple[JointTruth, ...], LinkTruth | None]


class BridgeCore:
    """The bridge's state (module text). `lockstep`: stamps are the plant's steps."""

    def __init__(
        self,
        config: BridgeConfig,
        *,
        lockstep: bool,
        physical: PhysicalRange | None,
        faults: Sequence[FaultSpec] = (),
        link_faults: Sequence[LinkFault] = (),
        adopt_after_ns: int,
        clear_after_ns: int,
    ) -> None:
        self.lockstep = lockstep
        tolerance_ns = round(float(config.input_clock_tolerance_s) * NS_PER_S)
        self.gates = {
            topic: InputGate(topic, channels, physical, clock_tolerance_ns=tolerance_ns)
            for topic, channels in GATED_CHANNELS
        }
        self.withheld: dict[str, int] = dict.fromkeys(GUARDED_TOPICS, 0)
        self.sender_guards = {
            topic: SequenceGuard(topic, adopt_after_ns, clear_after_ns) for topic in GUARDED_TOPICS
        }
        self.injector = FaultInjector(faults, int(config.seed))
        self.link = MasterLink(link_faults, int(config.seed))
        # Scenario time zero: lock-step stamps start at 0; real time at the first message.
        self.origin_ns: int | None = 0 if lockstep else None
        self.relay: LockstepRelay[Any] | None = LockstepRelay(self.link) if lockstep else None
        self.in_flight: DelayQueue[Any] = DelayQueue()
        self.truth_period_ns = round(NS_PER_S * config.truth_period_s)
        self.input_status_period_ns = round(NS_PER_S * config.diagnostics_period_s)
        self.last_truth: tuple[tuple[tuple[int, ...], ...], tuple[int, ...]] | None = None
        self.last_truth_ns: int | None = None
        self.message_ns: int | None = None  # the newest accepted stamp (message time)
        self.input_level: int | None = None
        self.input_status_ns: int | None = None

    # --- who sent it, and is it good --------------------------------------------------------

    def sender(self, topic: str, seq: int | None, now_ns: int, query: PublisherQuery) -> str | None:
        """None for a message to relay; else why not (the node logs it): a second
        publisher's on `topic`, a new publisher's the graph has not named yet, and, while
        a second publisher is on the stream, the expected one's too. `now_ns`: a steady
        wall clock."""
        guard = self.sender_guards[topic]
        expected = contract.EXPECTED_PUBLISHERS[topic]
        accepted = guard.accept(seq, now_ns, lambda: only_expected(query, topic, expected))
        if accepted and not guard.suspicious(now_ns):
            return None
        if accepted:
            self.withheld[topic] += 1
            return f"{guard.message(now_ns)}: not relayed, nor the expected one's meanwhile"
        if guard.suspicious(now_ns):
            return f"{guard.message(now_ns)}: not relayed"
        return f"new publisher on {topic}: not relayed until the graph names it"

    def accept(self, topic: str, msg: Any, clock_ns: int) -> tuple[int, dict[str, FloatArray]]:
        """The gate's (stamp, channels) of a good message; raises MessageError (counted by
        the gate) for a bad one."""
        t_ns, values = self.gates[topic].accept(msg, clock_ns)
        if self.message_ns is None or t_ns > self.message_ns:
            self.message_ns = t_ns
        return t_ns, values

    # --- faults -----------------------------------------------------------------------------

    def scenario_ns(self, t_ns: int) -> int:
        """The scenario time [ns] of a message stamp."""
        if self.origin_ns is None:
            self.origin_ns = t_ns
        return t_ns - self.origin_ns

    def scenario_time(self, t_ns: int) -> float:
        """The scenario time [s] of a message stamp."""
        return self.scenario_ns(t_ns) / NS_PER_S

    def command(self, t_ns: int, effort: FloatArray) -> FloatArray:
        """The motor torques the drives apply for the commanded `effort` stamped t_ns."""
        return self.injector.apply_actuator(self.scenario_time(t_ns), effort)

    def measured(
        self, t_ns: int, q: FloatArray, v: FloatArray, tau: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The readings the faulty sensors give for the plant's stamped t_ns."""
        return self.injector.apply_sensor(self.scenario_time(t_ns), q, v, tau)

    def setpoint_lockstep(self, t_ns: int, setpoint: Any) -> Any:
        """Lock-step: the setpoint the link delivers at the master tick t_ns (`setpoint`
        itself when on time, an older one, or None when nothing new arrived)."""
        if self.relay is None:
            raise ValueError("setpoint_lockstep: the bridge runs in real time")
        return self.relay.tick(t_ns, setpoint)

    def send_real_time(self, t_ns: int, setpoint: Any, clock_ns: int) -> bool:
        """Real time: True to publish `setpoint` now; False when it is lost on the link or
        held in `in_flight` until its stamp plus its transit time."""
        transit = self.link.transit_ns(self.scenario_ns(t_ns))
        if transit is None:
            return False  # lost on the link
        if transit == 0:
            return True
        due_ns = t_ns + transit
        if due_ns <= clock_ns:
            return True
        self.in_flight.push(due_ns, setpoint)
        return False

    def due_setpoints(self, clock_ns: int) -> list[Any]:
        """Real time: the setpoints in flight whose delivery time has come, in due order."""
        return self.in_flight.pop_due(clock_ns)

    # --- what is due on /fault/truth and /diagnostics ---------------------------------------

    def truth(self, t_ns: int) -> Truth | None:
        """The truth to publish at t_ns: when the active set changed or the period has
        passed. Only stamps at or after the last published one are considered, so the
        truth stream never goes back in time when the input streams interleave."""
        if self.last_truth_ns is not None and t_ns < self.last_truth_ns:
            return None
        joints = self.injector.truth(self.scenario_time(t_ns))
        link = self.link.truth(self.scenario_ns(t_ns)) if self.link.faults else None
        key = (tuple(joint.ids for joint in joints), link.ids if link is not None else ())
        due = self.last_truth_ns is None or t_ns - self.last_truth_ns >= self.truth_period_ns
        if key == self.last_truth and not due:
            return None
        self.last_truth = key
        self.last_truth_ns = t_ns
        return joints, link

    def input_status(self, t_ns: int | None, clock_ns: int) -> InputStatus | None:
        """`bridge: input` on its first evaluation, when its level changes and every
        diagnostics_period_s of message time; t_ns None (after a rejection): stamped
        with the newest accepted stamp, else the node's clock `clock_ns`."""
        level, message, values = status_of_gates(self.gates.values())
        if t_ns is None:
            now = self.message_ns if self.message_ns is not None else clock_ns
            due = False
        else:
            now = t_ns
            due = (
                self.input_status_ns is None
                or now - self.input_status_ns >= self.input_status_period_ns
            )
        if level == self.input_level and not due:
            return None
        self.input_level = level
        self.input_status_ns = now
        return now, level, message, values


def ready_text(
    scenario_file: str | os.PathLike[str],
    faults: Sequence[FaultSpec],
    link_faults: Sequence[LinkFault],
    seed: int,
    plant_file: str,
) -> str:
    """The bridge's start-up line: the faults it injects, its seed, its input ranges."""
    summary = ", ".join(f"{f.kind} on {f.joint} at {f.onset_s:g} s" for f in faults)
    link_summary = ", ".join(
        f"{f.describe()} from {f.onset_s:g} s" + ("" if f.end_s is None else f" to {f.end_s:g} s")
        for f in link_faults
    )
    return (
        f"bridge ready: {len(faults)} fault(s) from {os.fspath(scenario_file) or '(no scenario)'}"
        + (f": {summary}" if summary else "")
        + f", {len(link_faults)} link fault(s)"
        + (f": {link_summary}" if link_summary else "")
        + f", seed {seed}, input ranges from {plant_file}"
    )
