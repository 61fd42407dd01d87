"""The fault-injecting bridge between the plant, the master and everything that controls.

Commands go /slave/servo_jf -> /slave/plant/servo_jf with the scenario's actuator faults
applied to the effort (motor torque), measurements go /slave/plant/measured_js ->
/slave/measured_js with its sensor faults applied (position encoder, drive velocity,
joint torque sensor), and the master's setpoints go /master/setpoint_js ->
/slave/setpoint_js over the master link with its communication faults (the scenario's
`link` list, `sinus_robot_sim.link`: delay, jitter, drops). Each relayed message keeps
its header and joint names. The time of a fault is the message's header stamp, so in
lock-step the injection is exactly repeatable. Lock-step stamps count from 0 at the run's
first step; in real time (stamps are wall-clock ROS time) the scenario's times count from
the stamp of the first message the bridge relays, and /fault/truth still carries the
messages' own stamps.

/slave/setpoint_js. Lock-step: one message per master tick, stamped with the tick: the
newest setpoint the link delivered by that tick (its position and velocity), or the joint
names alone when the link delivered nothing new. Real time: every setpoint the link does
not lose, with its own header, when its delivery time (stamp + transit) comes (checked
every `link_timer_s` while some are in flight). Without link faults both are the master's
messages as they are.

Every subscription has an input gate (`input_checks.InputGate`; physical ranges from the
plant parameter file's joint limits and torque limits): a bad message is dropped, counted
in `dropped` by topic and never relayed, and the status `bridge: input` on /diagnostics
says so (at the first message, when its level changes, and every `input_status_period_s`
of message time; in lock-step the periodic status is published only from the command
callback, when the bridge has seen everything of that stamp, so its counts repeat).

/fault/truth (ground truth for scoring, never read by the observer or controller): one
DiagnosticStatus per joint and, when the scenario has link faults, `fault truth: master
link` (hardware_id `master_link`, ERROR while a link fault is active, values kind,
parameters, ids), published on the first message, whenever the set of active faults
changes, and every `truth_period_s` of message time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import diagnostic_status, time_msg
from sinus_common.gates import FloatArray, InputGate
from sinus_common.joints import JOINT_NAMES, ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.reading import NS_PER_S, MessageError
from sinus_common.safety import (
    SequenceGuard,
    only_expected,
    publisher_names,
    sequence_number,
    status_of_gates,
)
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.faults import (
    FaultInjector,
    FaultScenarioError,
    FaultSpec,
    JointTruth,
    load_scenario_faults,
)
from sinus_robot_sim.link import (
    DelayQueue,
    LinkFault,
    LinkTruth,
    LockstepRelay,
    MasterLink,
    load_scenario_link,
)
from sinus_robot_sim.ranges import input_range
from sinus_robot_sim.slave import default_plant_path

LINK_TRUTH_NAME = "fault truth: master link"
LINK_HARDWARE_ID = "master_link"
INPUT_STATUS_NAME = "bridge: input"


def truth_array(
    t_ns: int, truth: tuple[JointTruth, ...], link: LinkTruth | None = None
) -> DiagnosticArray:
    """The /fault/truth message: one status per joint, ERROR while a fault is active, and
    the master link's status when the scenario has link faults."""
    array = DiagnosticArray()
    array.header.stamp = time_msg(t_ns)
    for joint in truth:
        level = DiagnosticStatus.ERROR[0] if joint.faulty else DiagnosticStatus.OK[0]
        array.status.append(
            diagnostic_status(
                f"fault truth: {joint.joint}", joint.joint, level, joint.message, joint.values()
            )
        )
    if link is not None:
        level = DiagnosticStatus.ERROR[0] if link.faulty else DiagnosticStatus.OK[0]
        array.status.append(
            diagnostic_status(
                LINK_TRUTH_NAME, LINK_HARDWARE_ID, level, link.message, dict(link.values())
            )
        )
    return array


def _order(msg: JointState) -> list[int]:
    """Index into JOINT_NAMES of each of the message's joints (the gate checked them)."""
    return [JOINT_NAMES.index(n) for n in msg.name]


def _in_message_order(values: np.ndarray, order: list[int]) -> list[float]:
    return [float(values[i]) for i in order]


def _restamped(tick: JointState, setpoint: JointState) -> JointState:
    """Lock-step: an older setpoint delivered at this tick, under the tick's header."""
    out = JointState(header=tick.header, name=list(setpoint.name))
    out.position = list(setpoint.position)
    out.velocity = list(setpoint.velocity)
    out.effort = list(setpoint.effort)
    return out


def _empty_marker(tick: JointState) -> JointState:
    """Lock-step: nothing new delivered at this tick (joint names, no values)."""
    return JointState(header=tick.header, name=list(tick.name))


class BridgeNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bridge", **kwargs)
        scenario_file = self.declare(
            "scenario_file",
            "",
            "Scenario YAML whose `faults` and `link` lists are injected "
            "(empty: no faults, pass-through).",
        )
        seed = self.declare(
            "seed",
            0,
            "Seed of the injected noise (noise fault kinds) and of the link's draws "
            "(jitter, drops).",
            low=0,
            high=2**31 - 1,
        )
        self.truth_period_ns = round(
            NS_PER_S
            * self.declare(
                "truth_period_s",
                0.1,
                "Publish /fault/truth at least every this much message time [s] "
                "(and at once when the active faults change).",
                low=0.001,
                high=3600.0,
            )
        )
        params_file = self.declare(
            "params_file",
            "",
            "Plant parameter YAML whose joint limits and torque limits bound what the "
            "input gates accept (empty: the installed config/plant.yaml).",
        )
        clock_tolerance_s = self.declare(
            "input_clock_tolerance_s",
            0.5,
            "Drop a received message stamped further than this from the node's clock [s].",
            low=0.001,
            high=1e9,
        )
        self.input_status_period_ns = round(
            NS_PER_S
            * self.declare(
                "input_status_period_s",
                1.0,
                "Publish the `bridge: input` status at least every this much message "
                "time [s] (and at once when its level changes).",
                low=0.001,
                high=3600.0,
            )
        )
        link_timer_s = self.declare(
            "link_timer_s",
            0.001,
            "Real time with link faults: check the delayed setpoints for delivery this "
            "often while some are in flight [s].",
            low=0.0001,
            high=0.1,
        )
        adopt_after_ns, clear_after_ns = self.declare_sender_timing(
            "/slave/servo_jf and /master/setpoint_js (an intruder's messages are not relayed)"
        )
        faults: tuple[FaultSpec, ...] = ()
        link_faults: tuple[LinkFault, ...] = ()
        if scenario_file:
            try:
                faults = load_scenario_faults(scenario_file)
                link_faults = load_scenario_link(scenario_file)
            except FaultScenarioError as exc:
                raise StartupError(str(exc)) from exc
        plant_file = params_file or str(default_plant_path())
        try:
            nominal = load_plant_params(plant_file)
        except (ConfigError, OSError) as exc:
            raise StartupError(str(exc)) from exc
        physical = input_range(nominal)
        tolerance_ns = round(float(clock_tolerance_s) * NS_PER_S)
        self.gates = {
            topic.name: InputGate(topic.name, channels, physical, clock_tolerance_ns=tolerance_ns)
            for topic, channels in (
                (contract.SERVO_JF, ("effort",)),
                (contract.PLANT_MEASURED_JS, ("position", "velocity", "effort")),
                (contract.MASTER_SETPOINT_JS, ("position", "velocity")),
            )
        }
        # Relay only the expected publisher's messages: an intruder's (told apart by their
        # publication sequence numbers) never reach the plant or the controller.
        self.publisher_query = publisher_names(self)
        self.steady_ns: Callable[[], int] = time.monotonic_ns  # replaceable in tests
        self.withheld: dict[str, int] = {
            contract.SERVO_JF.name: 0,
            contract.MASTER_SETPOINT_JS.name: 0,
        }
        self.sender_guards = {
            topic: SequenceGuard(topic, adopt_after_ns, clear_after_ns)
            for topic in (contract.SERVO_JF.name, contract.MASTER_SETPOINT_JS.name)
        }
        self.injector = FaultInjector(faults, int(seed))
        self.link = MasterLink(link_faults, int(seed))
        # Scenario time zero: lock-step stamps start at 0; real time starts at the first message.
        self.origin_ns: int | None = 0 if self.lockstep() else None
        self.relay: LockstepRelay[JointState] | None = (
            LockstepRelay(self.link) if self.lockstep() else None
        )
        self.in_flight: DelayQueue[JointState] = DelayQueue()
        self.last_truth: tuple[tuple[tuple[int, ...], ...], tuple[int, ...]] | None = None
        self.last_truth_ns: int | None = None
        self.message_ns: int | None = None  # the newest accepted stamp (message time)
        self.input_level: int | None = None
        self.input_status_ns: int | None = None

        self.pub_command = self.counted_publisher(contract.PLANT_SERVO_JF, JointState)
        self.pub_measured = self.counted_publisher(contract.MEASURED_JS, JointState)
        self.pub_setpoint = self.counted_publisher(contract.SLAVE_SETPOINT_JS, JointState)
        self.pub_truth = self.counted_publisher(contract.FAULT_TRUTH, DiagnosticArray)
        self.pub_diagnostics = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.link_timer = None
        if link_faults and not self.lockstep():
            self.link_timer = self.create_timer(
                float(link_timer_s), self.on_link_timer, autostart=False
            )
        self.create_subscription(
            JointState,
            contract.SERVO_JF.name,
            lambda msg, info: self.on_command(msg, sequence_number(info)),
            contract.SERVO_JF.qos,
        )
        self.create_subscription(
            JointState,
            contract.PLANT_MEASURED_JS.name,
            self.on_measured,
            contract.PLANT_MEASURED_JS.qos,
        )
        self.create_subscription(
            JointState,
            contract.MASTER_SETPOINT_JS.name,
            lambda msg, info: self.on_setpoint(msg, sequence_number(info)),
            contract.MASTER_SETPOINT_JS.qos,
        )
        summary = ", ".join(f"{f.kind} on {f.joint} at {f.onset_s:g} s" for f in faults)
        link_summary = ", ".join(
            f"{f.describe()} from {f.onset_s:g} s"
            + ("" if f.end_s is None else f" to {f.end_s:g} s")
            for f in link_faults
        )
        self.get_logger().info(
            f"bridge ready: {len(faults)} fault(s) from {scenario_file or '(no scenario)'}"
            + (f": {summary}" if summary else "")
            + f", {len(link_faults)} link fault(s)"
            + (f": {link_summary}" if link_summary else "")
            + f", seed {seed}, input ranges from {plant_file}"
        )

    # --- the three streams ----------------------------------------------------------------

    def on_command(self, msg: JointState, seq: int | None = None) -> None:
        topic = contract.SERVO_JF.name
        if not self.expected_sender(topic, seq):
            return
        accepted = self.accept(topic, msg)
        if accepted is None:
            return
        t_ns, values = accepted
        applied = self.injector.apply_actuator(self.scenario_time(t_ns), values["effort"])
        out = JointState(header=msg.header, name=list(msg.name))
        out.position = list(msg.position)
        out.velocity = list(msg.velocity)
        out.effort = _in_message_order(applied, _order(msg))
        self.pub_command(out)
        self.update_truth(t_ns)
        # Lock-step: the command of stamp k comes after the bridge relayed the state and
        # the setpoint of stamp k, and before anything of k+1: a repeatable point.
        self.update_input_status(t_ns)

    def on_measured(self, msg: JointState) -> None:
        topic = contract.PLANT_MEASURED_JS.name
        accepted = self.accept(topic, msg)
        if accepted is None:
            return
        t_ns, values = accepted
        q_f, v_f, tau_f = self.injector.apply_sensor(
            self.scenario_time(t_ns), values["position"], values["velocity"], values["effort"]
        )
        order = _order(msg)
        out = JointState(header=msg.header, name=list(msg.name))
        out.position = _in_message_order(q_f, order)
        out.velocity = _in_message_order(v_f, order)
        out.effort = _in_message_order(tau_f, order)
        self.pub_measured(out)
        self.update_truth(t_ns)
        if not self.lockstep():
            self.update_input_status(t_ns)

    def on_setpoint(self, msg: JointState, seq: int | None = None) -> None:
        topic = contract.MASTER_SETPOINT_JS.name
        if not self.expected_sender(topic, seq):
            return
        accepted = self.accept(topic, msg)
        if accepted is None:
            return
        t_ns, _values = accepted
        if self.relay is not None:
            delivered = self.relay.tick(t_ns, msg)
            if delivered is msg:
                self.pub_setpoint(msg)  # on time: the master's message as it is
            elif delivered is None:
                self.pub_setpoint(_empty_marker(msg))
            else:
                self.pub_setpoint(_restamped(msg, delivered))
        else:
            self.send_real_time(t_ns, msg)
        self.update_truth(t_ns)
        if not self.lockstep():
            self.update_input_status(t_ns)

    def send_real_time(self, t_ns: int, msg: JointState) -> None:
        """Real time: publish now, lose, or hold until the stamp plus the transit time."""
        transit = self.link.transit_ns(self.scenario_ns(t_ns))
        if transit is None:
            return  # lost on the link
        if transit == 0 or self.link_timer is None:
            self.pub_setpoint(msg)
            return
        due_ns = t_ns + transit
        if due_ns <= self.get_clock().now().nanoseconds:
            self.pub_setpoint(msg)
            return
        self.in_flight.push(due_ns, msg)
        if self.link_timer.is_canceled():
            self.link_timer.reset()

    def on_link_timer(self) -> None:
        for msg in self.in_flight.pop_due(self.get_clock().now().nanoseconds):
            self.pub_setpoint(msg)
        if not len(self.in_flight) and self.link_timer is not None:
            self.link_timer.cancel()

    # --- shared -----------------------------------------------------------------------------

    def expected_sender(self, topic: str, seq: int | None) -> bool:
        """False for a message not to relay: a second publisher's on `topic`, a new
        publisher's the graph has not named yet, and, while a second publisher is on the
        stream, the expected one's too (the plant and the controller, watching the same
        stream, brake and hold meanwhile). Under load a rogue publishing on the wall clock
        can count as many messages as a lock-step publisher, and where the two numberings
        meet no message can be told apart by its number."""
        guard = self.sender_guards[topic]
        expected = contract.EXPECTED_PUBLISHERS[topic]
        now = self.steady_ns()
        accepted = guard.accept(
            seq, now, lambda: only_expected(self.publisher_query, topic, expected)
        )
        if accepted and not guard.suspicious(now):
            return True
        if accepted:
            self.withheld[topic] += 1
            reason = f"{guard.message(now)}: not relayed, nor the expected one's meanwhile"
        elif guard.suspicious(now):
            reason = f"{guard.message(now)}: not relayed"
        else:
            reason = f"new publisher on {topic}: not relayed until the graph names it"
        self.get_logger().error(reason, throttle_duration_sec=1.0)
        return False

    def accept(self, topic: str, msg: JointState) -> tuple[int, dict[str, FloatArray]] | None:
        """The gate's (stamp, channels) of a good message; None (counted) for a bad one."""
        try:
            t_ns, values = self.gates[topic].accept(msg, self.get_clock().now().nanoseconds)
        except MessageError as exc:
            self.drop(topic, exc)
            self.update_input_status(None)
            return None
        if self.message_ns is None or t_ns > self.message_ns:
            self.message_ns = t_ns
        return t_ns, values

    def scenario_ns(self, t_ns: int) -> int:
        """The scenario time [ns] of a message stamp."""
        if self.origin_ns is None:
            self.origin_ns = t_ns
        return t_ns - self.origin_ns

    def scenario_time(self, t_ns: int) -> float:
        """The scenario time [s] of a message stamp."""
        return self.scenario_ns(t_ns) / NS_PER_S

    def drop(self, topic: str, exc: MessageError) -> None:
        self.dropped[topic] += 1
        self.get_logger().warning(str(exc), throttle_duration_sec=1.0)

    def update_input_status(self, t_ns: int | None) -> None:
        """Publish `bridge: input` on its first evaluation, when its level changes and every
        input_status_period_s of message time (t_ns None: after a rejection, stamped
        with the newest accepted stamp, else the node's clock)."""
        level, message, values = status_of_gates(self.gates.values())
        if t_ns is None:
            now = (
                self.message_ns
                if self.message_ns is not None
                else self.get_clock().now().nanoseconds
            )
            due = False
        else:
            now = t_ns
            due = (
                self.input_status_ns is None
                or now - self.input_status_ns >= self.input_status_period_ns
            )
        if level == self.input_level and not due:
            return
        self.input_level = level
        self.input_status_ns = now
        array = DiagnosticArray()
        array.header.stamp = time_msg(now)
        array.status.append(diagnostic_status(INPUT_STATUS_NAME, "bridge", level, message, values))
        self.pub_diagnostics(array)

    def update_truth(self, t_ns: int) -> None:
        """Publish /fault/truth if the active set changed or the period has passed.

        Only stamps at or after the last published one are considered, so the truth
        stream never goes back in time when the input streams interleave.
        """
        if self.last_truth_ns is not None and t_ns < self.last_truth_ns:
            return
        truth = self.injector.truth(self.scenario_time(t_ns))
        link = self.link.truth(self.scenario_ns(t_ns)) if self.link.faults else None
        key = (tuple(joint.ids for joint in truth), link.ids if link is not None else ())
        due = self.last_truth_ns is None or t_ns - self.last_truth_ns >= self.truth_period_ns
        if key == self.last_truth and not due:
            return
        self.last_truth = key
        self.last_truth_ns = t_ns
        self.pub_truth(truth_array(t_ns, truth, link))


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(BridgeNode, args))


if __name__ == "__main__":
    main()
