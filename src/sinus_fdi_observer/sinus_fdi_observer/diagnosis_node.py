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

import copy
import time
from collections import deque
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import (
    MessageError,
    diagnostic_status,
    joint_state,
    stamp_ns,
    time_msg,
)
from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES, ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.safety import status_of_gates
from sinus_fdi_observer.diagnosis import STALE, DiagnosisStep
from sinus_fdi_observer.model import ModelError, default_model_path
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.pipeline import MODELS, Measurement, StepPairer, build_core
from sinus_fdi_observer.settings import SettingsError, default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.ranges import input_range
from sinus_robot_sim.slave import default_plant_file

#: What the node reads of each input.
MEASURED_CHANNELS = ("position", "velocity", "effort")
COMMAND_CHANNELS = ("effort",)
INPUT_STATUS = "diagnosis: input"
#: The input status goes out at least this often [ns of the node's clock] while only bad
#: messages come (with the per-joint statuses otherwise, every diagnostics_period_s).
INPUT_STATUS_PERIOD_NS = 1_000_000_000
#: Accepted stamps remembered per input for input_status (far more than can be ahead).
RECENT_STAMPS = 256


def _stamp_text(t_ns: int | None) -> str:
    return "" if t_ns is None else f"{t_ns * 1e-9:.3f}"


class DiagnosisNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("diagnosis", **kwargs)
        observer = self.declare("observer", "ts_rflo", f"Fault observer: one of {OBSERVERS}.")
        variant = self.declare(
            "model", "fuzzy_arx_laguerre", f"Identified model the observer runs on: {MODELS}."
        )
        model_file = self.declare(
            "model_file", "", "Identified model YAML (empty: the installed config/model.yaml)."
        )
        settings_file = self.declare(
            "settings_file",
            "",
            "Observer and threshold settings YAML (empty: the installed config/diagnosis.yaml).",
        )
        params_file = self.declare(
            "params_file",
            "",
            "Nominal plant parameter YAML for the momentum observer and the input gates' "
            "physical range (empty: sinus_robot_sim's).",
        )
        self.diagnostics_period_ns = round(
            1e9
            * self.declare(
                "diagnostics_period_s",
                0.1,
                "Publish /diagnostics at least this often [s of message time].",
                low=0.001,
                high=60.0,
            )
        )
        if observer not in OBSERVERS:
            raise StartupError(f"parameter observer: '{observer}' is not one of {OBSERVERS}")
        if variant not in MODELS:
            raise StartupError(f"parameter model: '{variant}' is not one of {MODELS}")
        clock_tolerance_s = self.declare(
            "clock_tolerance_s",
            0.5,
            "Drop a message stamped further than this from the node's clock [s]; in "
            "lock-step only a stamp ahead of /clock is checked (see clock_reference).",
            low=0.001,
            high=1.0e6,
        )
        try:
            nominal = load_plant_params(params_file or default_plant_file())
            self.core = build_core(
                observer,
                settings_file or default_settings_path(),
                model_file or default_model_path(),
                nominal,
                variant,
            )
        except (ModelError, SettingsError, ConfigError, OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        physical = input_range(nominal)
        tolerance_ns = round(clock_tolerance_s * 1e9)
        self.gates = {
            topic: InputGate(topic, channels, physical, clock_tolerance_ns=tolerance_ns)
            for topic, channels in (
                (contract.MEASURED_JS.name, MEASURED_CHANNELS),
                (contract.SERVO_JF.name, COMMAND_CHANNELS),
            )
        }
        # The latest stamps accepted per topic: the status of a step counts only what was
        # accepted stamped before it (see input_status).
        self.recent: dict[str, deque[int]] = {
            topic: deque(maxlen=RECENT_STAMPS) for topic in self.gates
        }
        self.input_level_sent: int | None = None
        self.input_sent_ns: int | None = None  # node's clock when the input status went out
        self.stale_after_s = self.declare(
            "stale_after_s",
            0.5,
            "Real time: report every joint STALE when no measurement came for this long [s].",
            low=0.01,
            high=60.0,
        )
        self.lockstep_stale_after_s = self.declare(
            "lockstep_stale_after_s",
            3.0,
            "Lock-step: report every joint STALE when no measurement came for this long of "
            "wall time before the run's end (/clock stands still: the plant is gone) [s].",
            low=0.01,
            high=600.0,
        )
        self.duration_ns = round(
            1e9
            * self.declare(
                "duration_s",
                0.0,
                "Lock-step: the plant's duration_s (0: unknown); no measurement is expected "
                "after the one stamped at or after it, so none coming then is no fault [s].",
                low=0.0,
                high=1e6,
            )
        )
        self.observer = observer
        self.sim_time = self.lockstep()
        self.pairer = StepPairer(wait=self.sim_time)
        self.last_diagnostics_ns: int | None = None
        self.last_step: DiagnosisStep | None = None
        # When the last measurement was stepped: the node's clock (real time) and the
        # steady clock (lock-step, where /clock stands still once the plant is gone).
        self.last_data_ns = self.get_clock().now().nanoseconds
        self.last_data_steady_ns = time.monotonic_ns()
        self.stale = False
        self.stale_sent_ns = 0  # of the clock check_stale / check_stale_lockstep reads
        if not self.sim_time:
            # A silent sensor is itself news (diagnostic_updater's STALE).
            self.create_timer(self.stale_after_s / 2.0, self.check_stale)
        else:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(
                min(0.25, self.lockstep_stale_after_s / 2.0),
                self.check_stale_lockstep,
                clock=steady,
            )

        self.pub_estimate = self.counted_publisher(contract.FDI_STATE_ESTIMATE, JointState)
        self.pub_sensor = self.counted_publisher(contract.FDI_SENSOR_FAULT_ESTIMATE, JointState)
        self.pub_residuals = self.counted_publisher(contract.FDI_RESIDUALS, JointState)
        self.pub_thresholds = self.counted_publisher(contract.FDI_THRESHOLDS, JointState)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.create_subscription(
            JointState,
            contract.MEASURED_JS.name,
            self.on_measured,
            self._input_qos(contract.MEASURED_JS),
        )
        self.create_subscription(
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
        now = int(self.get_clock().now().nanoseconds)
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
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)
            self.publish_input_status()
            return None
        self.recent[topic].append(t_ns)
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

    def input_status(self, before_ns: int | None = None) -> DiagnosticStatus:
        """`diagnosis: input` (status_of_gates over both gates).

        `before_ns` (a step's stamp): count as accepted only the messages stamped before
        it. What else has arrived when a step is published depends on the machine's speed
        (a lagging node has the next measurement and command queued already), so a
        lock-step run's /diagnostics stay the same on any machine. None: all so far.
        """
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
        self.input_level_sent = level
        self.input_sent_ns = int(self.get_clock().now().nanoseconds)
        return diagnostic_status(INPUT_STATUS, self.get_name(), level, message, values)

    def publish_input_status(self) -> None:
        """After a drop: the input status alone, when its level changed or once every
        INPUT_STATUS_PERIOD_NS of the node's clock (the per-joint statuses go out with
        the steps; while only bad messages come there are none)."""
        level = status_of_gates(self.gates.values())[0]
        now = int(self.get_clock().now().nanoseconds)
        due = self.input_sent_ns is None or now - self.input_sent_ns >= INPUT_STATUS_PERIOD_NS
        if level == self.input_level_sent and not due:
            return
        array = DiagnosticArray()
        array.header.stamp = time_msg(max(0, now))
        array.status.append(self.input_status())
        self.pub_diag(array)

    def process(self) -> None:
        for m, u in self.pairer.ready():
            step = self.core.step(m.t_ns, m.position, m.velocity, m.effort, u)
            self.last_step = step
            self.last_data_ns = self.get_clock().now().nanoseconds
            self.last_data_steady_ns = time.monotonic_ns()
            self.stale = False
            self.publish(step)

    def check_stale(self) -> None:
        """Real time: every joint STALE once no measurement was stepped for stale_after_s,
        again every second while it lasts (the input status with it says whether
        measurements come and are dropped)."""
        now = self.get_clock().now().nanoseconds
        if now - self.last_data_ns < self.stale_after_s * 1e9:
            return
        self.publish_stale(now, now, f"no measurement for {self.stale_after_s:g} s")

    def check_stale_lockstep(self) -> None:
        """Lock-step, steady-clock timer: every joint STALE once no measurement was
        stepped for lockstep_stale_after_s of wall time, again every second while it
        lasts. Not before the first measurement (nothing is owed yet), nor after the one
        stamped at or after duration_s (the run is over)."""
        if self.last_step is None:
            return
        if self.duration_ns > 0 and self.last_step.t_ns >= self.duration_ns:
            return
        now = time.monotonic_ns()
        if now - self.last_data_steady_ns < self.lockstep_stale_after_s * 1e9:
            return
        self.publish_stale(
            now,
            self.get_clock().now().nanoseconds,
            f"no measurement for {self.lockstep_stale_after_s:g} s of wall time "
            "(/clock stands still)",
        )

    def publish_stale(self, now_ns: int, header_ns: int, message: str) -> None:
        """The STALE array (every joint, and the input status), unless one went out less
        than a second ago by `now_ns` (the clock the caller watches)."""
        if self.stale and now_ns - self.stale_sent_ns < INPUT_STATUS_PERIOD_NS:
            return
        self.stale = True
        self.stale_sent_ns = now_ns
        array = DiagnosticArray()
        array.header.stamp = time_msg(max(0, header_ns))
        for name in JOINT_NAMES:
            array.status.append(
                diagnostic_status(
                    f"diagnosis: {name}", name, STALE, message, {"observer": self.observer}
                )
            )
        array.status.append(self.input_status())
        self.pub_diag(array)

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
        due = (
            self.last_diagnostics_ns is None
            or t - self.last_diagnostics_ns >= self.diagnostics_period_ns
        )
        if s.changed or due:
            self.last_diagnostics_ns = t
            self.pub_diag(self.diagnostics(s))

    def diagnostics(self, s: DiagnosisStep) -> DiagnosticArray:
        array = DiagnosticArray()
        array.header.stamp = time_msg(s.t_ns)
        for j, name in enumerate(JOINT_NAMES):
            vd = s.verdicts[j]
            array.status.append(
                diagnostic_status(
                    f"diagnosis: {name}",
                    name,
                    vd.level,
                    vd.message,
                    {
                        "observer": self.observer,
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
                    },
                )
            )
        array.status.append(self.input_status(s.t_ns))
        return array


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(DiagnosisNode, args))


if __name__ == "__main__":
    main()
