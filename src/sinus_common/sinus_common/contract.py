"""The node graph's contract: topic names, message types, QoS and the expected publishers.

Every node of the workspace takes its topic names and QoS from here, so the recorder, the
player and the tests agree with the nodes by construction (DESIGN.md section 3). Plain
data, no rclpy: the batch engine, the scoring and the analysis read it without ROS; a
node gets a topic's rclpy `QoSProfile` from `Topic.qos` (rclpy is imported then).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache
from typing import Any


@dataclass(frozen=True)
class QosSpec:
    """A topic's QoS as plain data: KEEP_LAST `depth`, reliable or best effort,
    transient-local or volatile."""

    depth: int
    reliable: bool = True
    transient_local: bool = True


# Streams of the control loop. Reliable, so lock-step never loses a step; transient-local
# with a deep history, so a subscriber that matches a moment after the first sample (DDS
# discovery is not symmetric in time) still receives it: start-up cannot drop step 0.
STREAM_DEPTH = 1000
STREAM = QosSpec(depth=STREAM_DEPTH)
# Real time: what the loop's nodes keep of their inputs (Topic.input_qos).
LATEST_DEPTH = 1
# /clock: what rclpy's time source subscribes with is volatile, reliable is compatible.
CLOCK_SPEC = QosSpec(depth=STREAM_DEPTH)
# /fault/truth: the injected faults (ground truth for scoring). Published on changes and at
# a slow steady rate; transient-local and deep, so a late subscriber still gets all of it.
FAULT_TRUTH_SPEC = QosSpec(depth=STREAM_DEPTH)
# /diagnostics: reliable like diagnostic_updater's, but transient-local with a short
# history so the recorder, matching a moment late, still gets the first statuses.
# Volatile subscribers (rqt_robot_monitor, aggregators) are compatible.
DIAGNOSTICS_SPEC = QosSpec(depth=20)


@cache
def qos_profile(spec: QosSpec) -> Any:
    """The rclpy `QoSProfile` of `spec` (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE
        ),
    )


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: its name, message type (ros2 "pkg/msg/Type") and QoS."""

    name: str
    msgtype: str
    qos_spec: QosSpec

    @property
    def qos(self) -> Any:
        """The rclpy `QoSProfile` of this topic (imports rclpy)."""
        return qos_profile(self.qos_spec)

    def input_qos(self, lockstep: bool) -> Any:
        """The QoS a node of the control loop subscribes with: the topic's in lock-step
        (every step, none lost); in real time a latest-value stream (KEEP_LAST
        LATEST_DEPTH), so a late message is replaced by the next one instead of queueing
        behind it. Only the loop's own inputs: the recorder and the diagnosis node (whose
        observers need every sample) keep the deep history."""
        if lockstep:
            return self.qos
        return qos_profile(replace(self.qos_spec, depth=LATEST_DEPTH))


MASTER_SETPOINT_JS = Topic("/master/setpoint_js", "sensor_msgs/msg/JointState", STREAM)
# The master link's slave end: the bridge relays /master/setpoint_js here, with the
# scenario's communication faults (delay, jitter, drops) applied; the controller reads this.
# Real time: the master's messages as they arrive (their own stamps, some late, some
# never). Lock-step: exactly one message per master tick, stamped with that tick; it
# carries the newest setpoint the link delivered by then, and no positions or velocities
# (joint names only) when the link delivered nothing new in that tick.
SLAVE_SETPOINT_JS = Topic("/slave/setpoint_js", "sensor_msgs/msg/JointState", STREAM)
MASTER_SETPOINT_CP = Topic("/master/setpoint_cp", "geometry_msgs/msg/PoseStamped", STREAM)
PLANT_MEASURED_JS = Topic("/slave/plant/measured_js", "sensor_msgs/msg/JointState", STREAM)
MEASURED_JS = Topic("/slave/measured_js", "sensor_msgs/msg/JointState", STREAM)
SERVO_JF = Topic("/slave/servo_jf", "sensor_msgs/msg/JointState", STREAM)
PLANT_SERVO_JF = Topic("/slave/plant/servo_jf", "sensor_msgs/msg/JointState", STREAM)
PLANT_MEASURED_CP = Topic("/slave/plant/measured_cp", "geometry_msgs/msg/PoseStamped", STREAM)
PLANT_BACKBONE = Topic("/slave/plant/backbone", "visualization_msgs/msg/MarkerArray", STREAM)
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_SPEC)
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", CLOCK_SPEC)
FAULT_TRUTH = Topic("/fault/truth", "diagnostic_msgs/msg/DiagnosticArray", FAULT_TRUTH_SPEC)
# The diagnosis node's streams, one message per step (sinus_fdi_observer.diagnosis_node).
FDI_STATE_ESTIMATE = Topic("/fdi/state_estimate", "sensor_msgs/msg/JointState", STREAM)
FDI_SENSOR_FAULT_ESTIMATE = Topic(
    "/fdi/sensor_fault_estimate", "sensor_msgs/msg/JointState", STREAM
)
FDI_RESIDUALS = Topic("/fdi/residuals", "sensor_msgs/msg/JointState", STREAM)
FDI_THRESHOLDS = Topic("/fdi/thresholds", "sensor_msgs/msg/JointState", STREAM)
# The controller's gain scale per joint, one message per command (sinus_ftc_controller).
FTC_GAINS = Topic("/ftc/gains", "sensor_msgs/msg/JointState", STREAM)

ALL_TOPICS: tuple[Topic, ...] = (
    CLOCK,
    MASTER_SETPOINT_JS,
    SLAVE_SETPOINT_JS,
    MASTER_SETPOINT_CP,
    PLANT_MEASURED_JS,
    MEASURED_JS,
    SERVO_JF,
    PLANT_SERVO_JF,
    PLANT_MEASURED_CP,
    PLANT_BACKBONE,
    DIAGNOSTICS,
    FAULT_TRUTH,
    FDI_STATE_ESTIMATE,
    FDI_SENSOR_FAULT_ESTIMATE,
    FDI_RESIDUALS,
    FDI_THRESHOLDS,
    FTC_GAINS,
)

# The service the orchestration calls once the whole graph is connected; the plant
# publishes step 0 only then, so every subscriber (the recorder included) sees it.
PLANT_START_SERVICE = "/slave/plant/start"
# Real time: the master console's clock of the scripted motion starts when this is called.
MASTER_START_SERVICE = "/master/start"

BASE_FRAME = "slave_base"

# Who may publish the streams that move the slave (node names, without namespace). Any
# other publisher on them is an intruder: its messages are ignored and the slave holds.
EXPECTED_PUBLISHERS: dict[str, tuple[str, ...]] = {
    MASTER_SETPOINT_JS.name: ("master",),
    SLAVE_SETPOINT_JS.name: ("bridge",),
    SERVO_JF.name: ("controller",),
    PLANT_SERVO_JF.name: ("bridge",),
}
