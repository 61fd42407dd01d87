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

Every subscription has an input gate (`sinus_common.gates.InputGate`; physical ranges
from the plant parameter file's joint limits and torque limits): a bad message is
dropped, counted in `dropped` by topic and never relayed, and the status `bridge: input`
on /diagnostics says so (at the first message, when its level changes, and every
`diagnostics_period_s` of message time; in lock-step the periodic status is published
only from the command callback, when the bridge has seen everything of that stamp, so
its counts repeat). A second publisher's commands or setpoints are not relayed, nor,
while it publishes, the expected one's.

/fault/truth (ground truth for scoring, never read by the observer or controller): one
DiagnosticStatus per joint and, when the scenario has link faults, `fault truth: master
link` (hardware_id `master_link`, ERROR while a link fault is active, values kind,
parameters, ids), published on the first message, whenever the set of active faults
changes, and every `truth_period_s` of message time.

What it decides is `bridge_core.BridgeCore`; the messages it builds, `bridge_messages`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.gates import FloatArray
from sinus_common.joints import ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.reading import MessageError
from sinus_common.safety import publisher_names, sequence_number
from sinus_robot_sim.bridge_core import BridgeCore, ready_text
from sinus_robot_sim.bridge_messages import (
    empty_marker,
    input_status_array,
    restamped,
    truth_array,
    with_effort,
    with_readings,
)
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.faults import FaultScenarioError, FaultSpec, load_scenario_faults
from sinus_robot_sim.link import LinkFault, load_scenario_link
from sinus_robot_sim.params import BridgeConfig
from sinus_robot_sim.ranges import input_range


class BridgeNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bridge", **kwargs)
        config = self.declare_struct(BridgeConfig)
        adopt_after_ns, clear_after_ns = self.declare_sender_timing()
        faults: tuple[FaultSpec, ...] = ()
        link_faults: tuple[LinkFault, ...] = ()
        if config.scenario_file:
            try:
                faults = load_scenario_faults(config.scenario_file)
                link_faults = load_scenario_link(config.scenario_file)
            except FaultScenarioError as exc:
                raise StartupError(str(exc)) from exc
        plant_file = config.plant_file()
        try:
            nominal = load_plant_params(plant_file)
        except (ConfigError, OSError) as exc:
            raise StartupError(str(exc)) from exc
        self.core = BridgeCore(
            config,
            lockstep=self.lockstep(),
            physical=input_range(nominal),
            faults=faults,
            link_faults=link_faults,
            adopt_after_ns=adopt_after_ns,
            clear_after_ns=clear_after_ns,
        )
        # Who publishes (the sender guards' confirmation) and the steady clock they run
        # on: replaceable in tests.
        self.publisher_query = publisher_names(self)
        self.steady_ns: Callable[[], int] = time.monotonic_ns

        self.pub_command = self.counted_publisher(contract.PLANT_SERVO_JF, JointState)
        self.pub_measured = self.counted_publisher(contract.MEASURED_JS, JointState)
        self.pub_setpoint = self.counted_publisher(contract.SLAVE_SETPOINT_JS, JointState)
        self.pub_truth = self.counted_publisher(contract.FAULT_TRUTH, DiagnosticArray)
        self.pub_diagnostics = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.link_timer = None
        if link_faults and not self.lockstep():
            self.link_timer = self.create_timer(
                config.link_timer_s, self.on_link_timer, autostart=False
            )
        self.subscribe_input(
            JointState,
            contract.SERVO_JF.name,
            lambda msg, info: self.on_command(msg, sequence_number(info)),
            contract.SERVO_JF.input_qos(self.lockstep()),
        )
        self.subscribe_input(
            JointState,
            contract.PLANT_MEASURED_JS.name,
            self.on_measured,
            contract.PLANT_MEASURED_JS.input_qos(self.lockstep()),
        )
        self.subscribe_input(
            JointState,
            contract.MASTER_SETPOINT_JS.name,
            lambda msg, info: self.on_setpoint(msg, sequence_number(info)),
            contract.MASTER_SETPOINT_JS.input_qos(self.lockstep()),
        )
        self.get_logger().info(
            ready_text(config.scenario_file, faults, link_faults, config.seed, plant_file)
        )

    @property
    def withheld(self) -> dict[str, int]:
        """Messages of the expected publishers held back while a second one published."""
        return self.core.withheld

    def clock_ns(self) -> int:
        return self.node_clock_ns()

    # --- the three streams ----------------------------------------------------------------

    def on_command(self, msg: JointState, seq: int | None = None) -> None:
        topic = contract.SERVO_JF.name
        accepted = self.accept(topic, msg, seq)
        if accepted is None:
            return
        t_ns, values = accepted
        self.pub_command(with_effort(msg, self.core.command(t_ns, values["effort"])))
        self.update_truth(t_ns)
        # Lock-step: the command of stamp k comes after the bridge relayed the state and
        # the setpoint of stamp k, and before anything of k+1: a repeatable point.
        self.update_input_status(t_ns)

    def on_measured(self, msg: JointState) -> None:
        accepted = self.accept(contract.PLANT_MEASURED_JS.name, msg)
        if accepted is None:
            return
        t_ns, values = accepted
        readings = self.core.measured(
            t_ns, values["position"], values["velocity"], values["effort"]
        )
        self.pub_measured(with_readings(msg, *readings))
        self.update_truth(t_ns)
        if not self.core.lockstep:
            self.update_input_status(t_ns)

    def on_setpoint(self, msg: JointState, seq: int | None = None) -> None:
        accepted = self.accept(contract.MASTER_SETPOINT_JS.name, msg, seq)
        if accepted is None:
            return
        t_ns, _values = accepted
        if self.core.lockstep:
            delivered = self.core.setpoint_lockstep(t_ns, msg)
            if delivered is msg:
                self.pub_setpoint(msg)  # on time: the master's message as it is
            elif delivered is None:
                self.pub_setpoint(empty_marker(msg))
            else:
                self.pub_setpoint(restamped(msg, delivered))
        else:
            self.send_real_time(t_ns, msg)
        self.update_truth(t_ns)
        if not self.core.lockstep:
            self.update_input_status(t_ns)

    def send_real_time(self, t_ns: int, msg: JointState) -> None:
        """Real time: publish now, lose, or hold until the stamp plus the transit time."""
        if self.core.send_real_time(t_ns, msg, self.clock_ns()):
            self.pub_setpoint(msg)
            return
        timer = self.link_timer
        if timer is not None and len(self.core.in_flight) and timer.is_canceled():
            timer.reset()  # one was held back: deliver it when due

    def on_link_timer(self) -> None:
        for msg in self.core.due_setpoints(self.clock_ns()):
            self.pub_setpoint(msg)
        if not len(self.core.in_flight) and self.link_timer is not None:
            self.link_timer.cancel()

    # --- shared -----------------------------------------------------------------------------

    def accept(
        self, topic: str, msg: JointState, seq: int | None = None
    ) -> tuple[int, dict[str, FloatArray]] | None:
        """The gate's (stamp, channels) of a good message from the expected sender; None
        for one not to relay (logged) or a bad one (counted, and `bridge: input`)."""
        if topic in self.core.sender_guards:
            reason = self.core.sender(topic, seq, self.steady_ns(), self.publisher_query)
            if reason is not None:
                self.log_throttled("sender", "error", reason)
                return None
        try:
            return self.core.accept(topic, msg, self.clock_ns())
        except MessageError as exc:
            self.dropped[topic] += 1
            self.log_throttled("input", "warning", str(exc))
            self.update_input_status(None)
            return None

    def update_input_status(self, t_ns: int | None) -> None:
        due = self.core.input_status(t_ns, self.clock_ns())
        if due is not None:
            self.pub_diagnostics(input_status_array(*due))

    def update_truth(self, t_ns: int) -> None:
        due = self.core.truth(t_ns)
        if due is not None:
            self.pub_truth(truth_array(t_ns, *due))


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(BridgeNode, args))


if __name__ == "__main__":
    main()
