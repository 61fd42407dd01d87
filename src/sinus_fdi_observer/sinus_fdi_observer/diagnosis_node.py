"""The diagnosis node: the residual bank on what a real robot gives, published every step.

Subscribes /slave/measured_js (encoder, velocity, joint torque sensor) and /slave/servo_jf
(the commands), never /fault/truth or /slave/plant/*. Each step publishes
/fdi/state_estimate (position, velocity, effort = actuator-fault estimate),
/fdi/sensor_fault_estimate (position = encoder-fault estimate, effort = torque-sensor-fault
estimate), /fdi/residuals and /fdi/thresholds (position = command-driven observer's output
error, velocity = torque-sensor-driven observer's output error, effort = torque channel),
and /diagnostics: one status per joint, "diagnosis: <joint>", at a steady period of message
time and at once when a status changes.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import JointState
from sinus_robot_sim.conversions import (
    MessageError,
    diagnostic_status,
    joint_state,
    joint_vector,
    stamp_ns,
    time_msg,
)
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.joints import JOINT_NAMES, ConfigError
from sinus_robot_sim.node_support import GraphNode, StartupError, run
from sinus_robot_sim.plant_node import default_plant_file

from sinus_fdi_observer.diagnosis import STALE, DiagnosisStep
from sinus_fdi_observer.model import ModelError, default_model_path
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.pipeline import MODELS, Measurement, StepPairer, build_core
from sinus_fdi_observer.settings import SettingsError, default_settings_path
from sinus_robot_sim import graph


def _stamp_text(t_ns: int | None) -> str:
    return "" if t_ns is None else f"{t_ns * 1e-9:.3f}"


class DiagnosisNode(GraphNode):
    def __init__(self) -> None:
        super().__init__("diagnosis")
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
            "Nominal plant parameter YAML for the momentum observer (empty: sinus_robot_sim's).",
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
        try:
            self.core = build_core(
                observer,
                settings_file or default_settings_path(),
                model_file or default_model_path(),
                load_plant_params(params_file or default_plant_file()),
                variant,
            )
        except (ModelError, SettingsError, ConfigError, OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.stale_after_s = self.declare(
            "stale_after_s",
            0.5,
            "Real time: report every joint STALE when no measurement came for this long [s].",
            low=0.01,
            high=60.0,
        )
        self.observer = observer
        self.pairer = StepPairer(wait=self.lockstep())
        self.last_diagnostics_ns: int | None = None
        self.last_step: DiagnosisStep | None = None
        self.last_data_ns = self.get_clock().now().nanoseconds
        self.stale = False
        if not self.lockstep():
            # In lock-step data stops only when the run does; in real time a silent sensor
            # is itself news (diagnostic_updater's STALE).
            self.create_timer(self.stale_after_s / 2.0, self.check_stale)

        self.pub_estimate = self.counted_publisher(graph.FDI_STATE_ESTIMATE, JointState)
        self.pub_sensor = self.counted_publisher(graph.FDI_SENSOR_FAULT_ESTIMATE, JointState)
        self.pub_residuals = self.counted_publisher(graph.FDI_RESIDUALS, JointState)
        self.pub_thresholds = self.counted_publisher(graph.FDI_THRESHOLDS, JointState)
        self.pub_diag = self.counted_publisher(graph.DIAGNOSTICS, DiagnosticArray)
        self.create_subscription(
            JointState, graph.MEASURED_JS.name, self.on_measured, self._input_qos(graph.MEASURED_JS)
        )
        self.create_subscription(
            JointState, graph.SERVO_JF.name, self.on_command, self._input_qos(graph.SERVO_JF)
        )

    def _input_qos(self, topic: graph.Topic) -> QoSProfile:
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

    def on_command(self, msg: JointState) -> None:
        try:
            effort = joint_vector(msg, "effort", graph.SERVO_JF.name)
        except MessageError as exc:
            self.dropped[graph.SERVO_JF.name] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)
            return
        self.pairer.add_command(stamp_ns(msg.header.stamp), effort)
        self.process()

    def on_measured(self, msg: JointState) -> None:
        topic = graph.MEASURED_JS.name
        try:
            m = Measurement(
                stamp_ns(msg.header.stamp),
                joint_vector(msg, "position", topic),
                joint_vector(msg, "velocity", topic),
                joint_vector(msg, "effort", topic),
            )
        except MessageError as exc:
            self.dropped[topic] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)
            return
        self.pairer.add_measurement(m)
        self.process()

    def process(self) -> None:
        for m, u in self.pairer.ready():
            step = self.core.step(m.t_ns, m.position, m.velocity, m.effort, u)
            self.last_step = step
            self.last_data_ns = self.get_clock().now().nanoseconds
            self.stale = False
            self.publish(step)

    def check_stale(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.stale or now - self.last_data_ns < self.stale_after_s * 1e9:
            return
        self.stale = True
        array = DiagnosticArray()
        array.header.stamp = time_msg(now)
        for name in JOINT_NAMES:
            array.status.append(
                diagnostic_status(
                    f"diagnosis: {name}",
                    name,
                    STALE,
                    f"no measurement for {self.stale_after_s:g} s",
                    {"observer": self.observer},
                )
            )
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
        return array


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(DiagnosisNode, args))


if __name__ == "__main__":
    main()
