"""The diagnosis node: the residual bank on what a real robot gives, published every step.

Subscribes /slave/measured_js (encoder, velocity, joint torque sensor) and /slave/servo_jf
(the commands), never /fault/truth or /slave/plant/*. Each step publishes
/fdi/state_estimate (position, velocity, effort = actuator-fault estimate),
/fdi/sensor_fault_estimate (position = encoder-fault estimate, effort = torque-sensor-fault
estimate), /fdi/residuals and /fdi/thresholds (position = command-driven observer's output
error, velocity = torque-sensor-driven observer's output error, effort = torque channel),
and /diagnostics: one status per joint, "diagnosis: <joint>", at a steady period of message
time and at once when a status changes, and "diagnosis: input", what its input gates dropped.
When measurements stop, every joint goes STALE (real time: after stale_after_s of the
node's clock; lock-step, where /clock then stands still: after lockstep_stale_after_s of
wall time, unless the run reached duration_s), again every second while it lasts.

Every message received passes an `InputGate` first (sinus_common.gates): the
four joints by name, finite values within the slave's physical range (`input_range`), a
stamp later than the last accepted one and not far from the node's clock
(`clock_reference`). A bad one is dropped and counted (stats json `dropped`, the input
status) and never reaches the observer or the step pairing: the real message of the same
stamp still passes (only accepted stamps advance a gate), and a bad stamp cannot make the
pairing wait for a command that will not come.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import diagnostic_status, joint_state, time_msg
from sinus_common.joints import ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.plugins import PluginError, declare_parameters
from sinus_common.reading import MessageError, stamp_ns
from sinus_fdi_observer.builder import build_diagnosis_core, input_gates, nominal_plant
from sinus_fdi_observer.diagnosis import DiagnosisStep
from sinus_fdi_observer.model import ModelError
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.pipeline import Measurement, StepPairer
from sinus_fdi_observer.plugins import is_builtin, observer_plugin
from sinus_fdi_observer.settings import SettingsError
from sinus_fdi_observer.status import (
    DiagnosticsThrottle,
    InputStatus,
    StaleWatch,
    Status,
    joint_statuses,
    stale_statuses,
)


class DiagnosisNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("diagnosis", **kwargs)
        self.config = config = self.declare_struct(DiagnosisNodeConfig)
        try:
            # A plug-in observer's own parameters: declared as <name>.<parameter>.
            plugin_params = None
            if not is_builtin(config.observer):
                plugin = observer_plugin(config.observer)
                plugin_params = declare_parameters(self.declare, plugin, self.get_name())
            nominal = nominal_plant(config)
            self.core = build_diagnosis_core(config, nominal, observer_params=plugin_params)
        except (ModelError, SettingsError, ConfigError, OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        # A plug-in observer that failed at run time (PluginError's line): no estimates
        # from then on, every joint STALE, as for an observer that stopped.
        self.observer_failed: str | None = None
        self.gates = input_gates(config, nominal)
        self.inputs = InputStatus(self.gates, self.get_name())
        self.observer = config.observer
        self.sim_time = self.lockstep()
        self.pairer = StepPairer(wait=self.sim_time)
        self.throttle = DiagnosticsThrottle(config.diagnostics_period_ns)
        self.watch = StaleWatch(
            stale_after_s=config.stale_after_s,
            lockstep_stale_after_s=config.lockstep_stale_after_s,
            duration_ns=config.duration_ns,
            last_data_ns=self._clock_ns(),
            last_data_steady_ns=time.monotonic_ns(),
        )
        if not self.sim_time:
            # A silent sensor is itself news (diagnostic_updater's STALE).
            self.create_timer(config.stale_after_s / 2.0, self.check_stale)
        else:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(
                min(0.25, config.lockstep_stale_after_s / 2.0),
                self.check_stale_lockstep,
                clock=steady,
            )

        self.pub_estimate = self.counted_publisher(contract.FDI_STATE_ESTIMATE, JointState)
        self.pub_sensor = self.counted_publisher(contract.FDI_SENSOR_FAULT_ESTIMATE, JointState)
        self.pub_residuals = self.counted_publisher(contract.FDI_RESIDUALS, JointState)
        self.pub_thresholds = self.counted_publisher(contract.FDI_THRESHOLDS, JointState)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.subscribe_input(
            JointState,
            contract.MEASURED_JS.name,
            self.on_measured,
            self._input_qos(contract.MEASURED_JS),
        )
        self.subscribe_input(
            JointState, contract.SERVO_JF.name, self.on_command, self._input_qos(contract.SERVO_JF)
        )

    def _input_qos(self, topic: contract.Topic) -> QoSProfile:
        """The graph's QoS, but in lock-step keeping every sample until it is taken.

        In lock-step each measurement waits for the command stamped at the one before, so
        one sample lost is every later step stalled. A KEEP_LAST reader drops its oldest
        samples once the node falls `depth` behind, as it does when a bag is played
        faster than it steps (play --rate 3); KEEP_ALL keeps them until taken (Fast DDS:
        up to 5000 a topic, then it stops acknowledging and the player waits for it).
        """
        if not self.lockstep():
            return topic.qos
        return QoSProfile(
            history=HistoryPolicy.KEEP_ALL,
            reliability=topic.qos.reliability,
            durability=topic.qos.durability,
        )

    def clock_reference(self, msg: Any) -> int | None:
        """The node's clock to check msg's stamp against (None: no clock check).

        Real time: the node's clock, either way (a message older than the tolerance is
        stale, one ahead of it comes from another clock). Lock-step (use_sim_time): /clock
        is the plant's or a player's newest time, and this node may fall any distance
        behind it with its inputs queued (KEEP_ALL, `_input_qos`): nothing waits for it
        unless the controller needs its estimates, and a bag played at 3x into it leaves
        it further behind with every step. A stamp behind /clock then says nothing about
        the message (the order check still drops anything not after what was accepted);
        only a stamp ahead of /clock by more than the tolerance is dropped (another time
        base, e.g. a wall-clock stamp in a simulated run). Nothing is checked before the
        first /clock (the clock reads 0).
        """
        now = self._clock_ns()
        if not self.sim_time:
            return now
        if now == 0:
            return None
        try:
            t_ns = stamp_ns(msg.header.stamp)
        except (AttributeError, TypeError, ValueError, OverflowError):
            return now  # the gate says what is wrong with it
        return now if t_ns > now else None

    def gate(self, topic: str, msg: Any) -> tuple[int, dict[str, Any]] | None:
        """(stamp, channels) of a message that passes topic's gate, else None (dropped,
        counted, logged, and the input status published when its level changed)."""
        try:
            t_ns, values = self.gates[topic].accept(msg, self.clock_reference(msg))
        except MessageError as exc:
            self.dropped[topic] += 1
            self.log_throttled("input", "warning", str(exc))
            self.publish_input_status()
            return None
        self.inputs.accepted(topic, t_ns)
        return t_ns, values

    def on_command(self, msg: JointState) -> None:
        accepted = self.gate(contract.SERVO_JF.name, msg)
        if accepted is None:
            return
        t_ns, values = accepted
        self.pairer.add_command(t_ns, values["effort"])
        self.process()

    def on_measured(self, msg: JointState) -> None:
        accepted = self.gate(contract.MEASURED_JS.name, msg)
        if accepted is None:
            return
        t_ns, v = accepted
        self.pairer.add_measurement(Measurement(t_ns, v["position"], v["velocity"], v["effort"]))
        self.process()

    def _clock_ns(self) -> int:
        return self.node_clock_ns()

    def _diagnostic_array(self, header_ns: int, statuses: Iterable[Status]) -> DiagnosticArray:
        array = DiagnosticArray()
        array.header.stamp = time_msg(header_ns)
        for status in statuses:
            array.status.append(diagnostic_status(*status))
        return array

    def publish_input_status(self) -> None:
        """After a drop: the input status alone, when `InputStatus.due_alone` says so."""
        now = self._clock_ns()
        if self.inputs.due_alone(now):
            self.pub_diag(self._diagnostic_array(max(0, now), [self.inputs.status(now)]))

    def process(self) -> None:
        for m, u in self.pairer.ready():
            if self.observer_failed is None:
                try:
                    step = self.core.step(m.t_ns, m.position, m.velocity, m.effort, u)
                except PluginError as exc:
                    self.observer_failed = f"observer failed at {m.t_ns * 1e-9:.3f} s: {exc}"
                    self.get_logger().error(self.observer_failed)
            if self.observer_failed is not None:
                # taken, not stepped: STALE with the reason, at the status period
                self.watch.stepped(m.t_ns, self._clock_ns(), time.monotonic_ns())
                if self.throttle.due(m.t_ns, False) or self.throttle_first_failure():
                    self.publish_stale(m.t_ns, self.observer_failed)
                continue
            self.watch.stepped(step.t_ns, self._clock_ns(), time.monotonic_ns())
            self.publish(step)

    def throttle_first_failure(self) -> bool:
        """True once: the failure's first STALE goes out at once."""
        first = not getattr(self, "_failure_reported", False)
        self._failure_reported = True
        return first

    def check_stale(self) -> None:
        """Real time: every joint STALE once no measurement was stepped for stale_after_s,
        again every second while it lasts (the input status with it says whether
        measurements come and are dropped)."""
        now = self._clock_ns()
        message = self.watch.real_time(now)
        if message is not None:
            self.publish_stale(now, message)

    def check_stale_lockstep(self) -> None:
        """Lock-step, steady-clock timer: every joint STALE once no measurement was
        stepped for lockstep_stale_after_s of wall time (`StaleWatch.lockstep`)."""
        message = self.watch.lockstep(time.monotonic_ns())
        if message is not None:
            self.publish_stale(self._clock_ns(), message)

    def publish_stale(self, header_ns: int, message: str) -> None:
        """The STALE array: every joint, and the input status."""
        statuses = stale_statuses(message, self.observer)
        statuses.append(self.inputs.status(self._clock_ns()))
        self.pub_diag(self._diagnostic_array(max(0, header_ns), statuses))

    def publish(self, s: DiagnosisStep) -> None:
        t = s.t_ns
        self.pub_estimate(joint_state(t, s.position, s.velocity, s.actuator_fault))
        self.pub_sensor(joint_state(t, s.encoder_fault, None, s.torque_sensor_fault))
        self.pub_residuals(
            joint_state(t, s.residual_position, s.residual_sensor, s.residual_torque)
        )
        self.pub_thresholds(
            joint_state(t, s.threshold_position, s.threshold_sensor, s.threshold_torque)
        )
        if self.throttle.due(t, s.changed):
            self.pub_diag(self.diagnostics(s))

    def diagnostics(self, s: DiagnosisStep) -> DiagnosticArray:
        statuses = joint_statuses(s, self.observer)
        statuses.append(self.inputs.status(self._clock_ns(), s.t_ns))
        return self._diagnostic_array(s.t_ns, statuses)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(DiagnosisNode, args))


if __name__ == "__main__":
    main()
