"""The fault-injecting bridge between the plant and everything that diagnoses or controls.

Commands go /slave/servo_jf -> /slave/plant/servo_jf with the scenario's actuator faults
applied to the effort (motor torque), measurements go /slave/plant/measured_js ->
/slave/measured_js with its sensor faults applied (position encoder, drive velocity,
joint torque sensor). Each relayed message keeps its header and joint names. The time of a
fault is the message's header stamp, so in lock-step the injection is exactly repeatable.
Lock-step stamps count from 0 at the run's first step; in real time (stamps are wall-clock
ROS time) the scenario's times count from the stamp of the first message the bridge
relays, and /fault/truth still carries the messages' own stamps.

/fault/truth (ground truth for scoring, never read by the observer or controller): one
DiagnosticStatus per joint, published on the first message, whenever the set of active
faults changes, and every `truth_period_s` of message time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState

from sinus_robot_sim import graph
from sinus_robot_sim.conversions import (
    NS_PER_S,
    MessageError,
    diagnostic_status,
    joint_vector,
    stamp_ns,
    time_msg,
)
from sinus_robot_sim.faults import (
    FaultInjector,
    FaultScenarioError,
    FaultSpec,
    JointTruth,
    load_scenario_faults,
)
from sinus_robot_sim.joints import JOINT_NAMES
from sinus_robot_sim.node_support import GraphNode, StartupError, run


def truth_array(t_ns: int, truth: tuple[JointTruth, ...]) -> DiagnosticArray:
    """The /fault/truth message: one status per joint, ERROR while a fault is active."""
    array = DiagnosticArray()
    array.header.stamp = time_msg(t_ns)
    for joint in truth:
        level = DiagnosticStatus.ERROR[0] if joint.faulty else DiagnosticStatus.OK[0]
        array.status.append(
            diagnostic_status(
                f"fault truth: {joint.joint}", joint.joint, level, joint.message, joint.values()
            )
        )
    return array


def _order(msg: JointState) -> list[int]:
    """Index into JOINT_NAMES of each of the message's joints (joint_vector checked them)."""
    return [JOINT_NAMES.index(n) for n in msg.name]


def _in_message_order(values: np.ndarray, order: list[int]) -> list[float]:
    return [float(values[i]) for i in order]


class BridgeNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bridge", **kwargs)
        scenario_file = self.declare(
            "scenario_file",
            "",
            "Scenario YAML whose `faults` list is injected (empty: no faults, pass-through).",
        )
        seed = self.declare(
            "seed", 0, "Seed of the injected noise (noise fault kinds).", low=0, high=2**31 - 1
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
        faults: tuple[FaultSpec, ...] = ()
        if scenario_file:
            try:
                faults = load_scenario_faults(scenario_file)
            except FaultScenarioError as exc:
                raise StartupError(str(exc)) from exc
        self.injector = FaultInjector(faults, int(seed))
        # Scenario time zero: lock-step stamps start at 0; real time starts at the first message.
        self.origin_ns: int | None = 0 if self.lockstep() else None
        self.last_truth: tuple[tuple[int, ...], ...] | None = None
        self.last_truth_ns: int | None = None

        self.pub_command = self.counted_publisher(graph.PLANT_SERVO_JF, JointState)
        self.pub_measured = self.counted_publisher(graph.MEASURED_JS, JointState)
        self.pub_truth = self.counted_publisher(graph.FAULT_TRUTH, DiagnosticArray)
        self.create_subscription(
            JointState, graph.SERVO_JF.name, self.on_command, graph.SERVO_JF.qos
        )
        self.create_subscription(
            JointState,
            graph.PLANT_MEASURED_JS.name,
            self.on_measured,
            graph.PLANT_MEASURED_JS.qos,
        )
        summary = ", ".join(f"{f.kind} on {f.joint} at {f.onset_s:g} s" for f in faults)
        self.get_logger().info(
            f"bridge ready: {len(faults)} fault(s) from {scenario_file or '(no scenario)'}"
            + (f": {summary}" if summary else "")
            + f", seed {seed}"
        )

    def on_command(self, msg: JointState) -> None:
        topic = graph.SERVO_JF.name
        try:
            u = joint_vector(msg, "effort", topic)
        except MessageError as exc:
            self.drop(topic, exc)
            return
        t_ns = stamp_ns(msg.header.stamp)
        applied = self.injector.apply_actuator(self.scenario_time(t_ns), u)
        out = JointState(header=msg.header, name=list(msg.name))
        out.position = list(msg.position)
        out.velocity = list(msg.velocity)
        out.effort = _in_message_order(applied, _order(msg))
        self.pub_command(out)
        self.update_truth(t_ns)

    def on_measured(self, msg: JointState) -> None:
        topic = graph.PLANT_MEASURED_JS.name
        try:
            q = joint_vector(msg, "position", topic)
            v = joint_vector(msg, "velocity", topic)
            tau = joint_vector(msg, "effort", topic)
        except MessageError as exc:
            self.drop(topic, exc)
            return
        t_ns = stamp_ns(msg.header.stamp)
        q_f, v_f, tau_f = self.injector.apply_sensor(self.scenario_time(t_ns), q, v, tau)
        order = _order(msg)
        out = JointState(header=msg.header, name=list(msg.name))
        out.position = _in_message_order(q_f, order)
        out.velocity = _in_message_order(v_f, order)
        out.effort = _in_message_order(tau_f, order)
        self.pub_measured(out)
        self.update_truth(t_ns)

    def scenario_time(self, t_ns: int) -> float:
        """The scenario time [s] of a message stamp."""
        if self.origin_ns is None:
            self.origin_ns = t_ns
        return (t_ns - self.origin_ns) / NS_PER_S

    def drop(self, topic: str, exc: MessageError) -> None:
        self.dropped[topic] += 1
        self.get_logger().warning(str(exc), throttle_duration_sec=1.0)

    def update_truth(self, t_ns: int) -> None:
        """Publish /fault/truth if the active set changed or the period has passed.

        Only stamps at or after the last published one are considered, so the truth
        stream never goes back in time when the two input streams interleave.
        """
        if self.last_truth_ns is not None and t_ns < self.last_truth_ns:
            return
        truth = self.injector.truth(self.scenario_time(t_ns))
        key = tuple(joint.ids for joint in truth)
        due = self.last_truth_ns is None or t_ns - self.last_truth_ns >= self.truth_period_ns
        if key == self.last_truth and not due:
            return
        self.last_truth = key
        self.last_truth_ns = t_ns
        self.pub_truth(truth_array(t_ns, truth))


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(BridgeNode, args))


if __name__ == "__main__":
    main()
