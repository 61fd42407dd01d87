"""The simulated slave: integrates eq. 3 and publishes what the robot's sensors see.

Lock-step (use_sim_time true): the plant owns /clock. It publishes step 0 when the
orchestration calls /slave/plant/start, and each later step only once the command stamped
for the current step has arrived on /slave/plant/servo_jf. Real-time: it steps on a wall
timer with the latest command, braking when commands stop.

What it decides (which step to take, braked or not, when, and what /diagnostics says)
is `stepper.PlantStepper`, whose module text tells the fail-safe rules: the command gate
(`plant: input`), the command watchdog and the lock-step brake pace (`plant: commands`
STALE), and intruders on /slave/plant/servo_jf or /slave/servo_jf (`plant: commands`
ERROR; the plant also listens to /slave/servo_jf, raw, for who sends it alone, and polls
the ROS graph every `intruder_poll_s` of wall time). This node holds the slave
(`slave.seeded_slave_from`), the subscriptions, the timers (steady-clock ones for the
lock-step wait and pace: /clock stands still while the plant waits), the conversions and
the publishers. In a healthy lock-step run everything the plant publishes is a function
of the seed alone.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from sinus_common import contract, safety
from sinus_common.conversions import (
    backbone_markers,
    diagnostic_status,
    joint_state,
    pose_stamped,
    time_msg,
)
from sinus_common.joints import N_JOINTS, ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_robot_sim import stepper
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.kinematics import joint_frames, tip_pose
from sinus_robot_sim.params import PlantConfig
from sinus_robot_sim.ranges import input_range
from sinus_robot_sim.slave import seeded_slave_from, step_period_ns
from sinus_robot_sim.stepper import Now, PlantStepper


class PlantNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant", **kwargs)
        config = self.declare_struct(PlantConfig)
        adopt_after_ns, clear_after_ns = self.declare_sender_timing()
        self.config = config
        path = config.plant_file()
        try:
            nominal = load_plant_params(path)
        except (ConfigError, OSError) as exc:
            raise StartupError(str(exc)) from exc
        self.plant, self.noise = seeded_slave_from(config, nominal)
        self.dt_ns = step_period_ns(config.rate_hz)
        # The motor torque applied in the last step (zero when braked): what the joint
        # torque sensor measures.
        self.tau = np.zeros(N_JOINTS)

        # The clocks and the graph query are attributes, so tests can replace them:
        # wall_clock (steady, s) paces lock-step braking, intruder_clock (s since the
        # epoch) dates detections, clock_ns is the node's clock in real time.
        self.wall_clock: Callable[[], float] = time.monotonic
        self.intruder_clock: Callable[[], float] = time.time
        self.clock_ns: Callable[[], int] = self.node_clock_ns
        self.publisher_query: safety.PublisherQuery = safety.publisher_names(self)
        self.core = PlantStepper(
            config,
            lockstep=self.lockstep(),
            physical=input_range(nominal),
            adopt_after_ns=adopt_after_ns,
            clear_after_ns=clear_after_ns,
            epoch=lambda: self.intruder_clock(),
            step_period_ns=self.dt_ns,
        )

        self.pub_js = self.counted_publisher(contract.PLANT_MEASURED_JS, JointState)
        self.pub_cp = self.counted_publisher(contract.PLANT_MEASURED_CP, PoseStamped)
        self.pub_backbone = self.counted_publisher(contract.PLANT_BACKBONE, MarkerArray)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.subscribe_input(
            JointState,
            contract.PLANT_SERVO_JF.name,
            lambda msg, info: self.on_command(msg, safety.sequence_number(info)),
            contract.PLANT_SERVO_JF.input_qos(self.lockstep()),
        )
        # The controller's stream, as it reaches the bridge: only who sends it matters here.
        self.subscribe_input(
            JointState,
            contract.SERVO_JF.name,
            lambda _raw, info: self.on_watched(
                contract.SERVO_JF.name, safety.sequence_number(info)
            ),
            contract.SERVO_JF.input_qos(self.lockstep()),
            raw=True,
        )
        self.create_service(Trigger, contract.PLANT_START_SERVICE, self.on_start)
        # Wall-clock timers: /clock stands still while the plant waits for a command.
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(config.intruder_poll_s, self.poll_intruders, clock=steady)
        if self.lockstep():
            self.pub_clock = self.counted_publisher(contract.CLOCK, Clock)
            self.create_timer(
                min(0.05, max(0.001, config.lockstep_command_wait_s / 10.0)),
                self.check_commands,
                clock=steady,
            )
            self.pace_timer = self.create_timer(
                config.lockstep_brake_period_s, self.on_pace, clock=steady, autostart=False
            )
        else:
            self.timer = self.create_timer(self.dt_ns * 1e-9, self.on_timer, autostart=False)
        self.get_logger().info(
            f"plant ready: {'lock-step' if self.lockstep() else 'real-time'} at "
            f"{config.rate_hz:g} Hz, seed {config.seed}, parameters {path}"
        )

    def wall_ns(self) -> int:
        return round(self.wall_clock() * 1e9)

    def now(self) -> Now:
        """The wall clock, and in real time the node's clock, for the core."""
        return Now(self.wall_ns(), None if self.core.lockstep else self.clock_ns())

    @property
    def intruded(self) -> bool:
        return self.core.intruded

    # --- what happens: handed to the core, its actions carried out ------------------------

    def on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.core.started:
            self.act(self.core.start(self.now()))
            if not self.core.lockstep:
                self.timer.reset()
        response.success = True
        response.message = f"stepping from t={self.core.t_ns * 1e-9:.3f} s"
        return response

    def on_command(self, msg: JointState, seq: int | None = None) -> None:
        """A message on /slave/plant/servo_jf with its publication sequence number."""
        self.act(self.core.on_command(msg, seq, self.now(), self.publisher_query))

    def on_watched(self, topic: str, seq: int | None) -> None:
        """A message on a watched command stream (who sent it is all that matters)."""
        self.act(self.core.on_watched(topic, seq, self.now(), self.publisher_query))

    def check_commands(self) -> None:
        self.act(self.core.check_commands(self.now()))

    def on_pace(self) -> None:
        self.act(self.core.on_pace(self.now()))

    def on_timer(self) -> None:
        self.act(self.core.on_timer(self.now()))

    def poll_intruders(self) -> None:
        self.act(self.core.poll_intruders(self.now(), self.publisher_query))

    def act(self, actions: Sequence[stepper.Action]) -> None:
        """Carry out the core's actions, in order."""
        for action in actions:
            if isinstance(action, stepper.Step):
                dt = self.dt_ns * 1e-9
                if action.tau is None:
                    self.plant.step(np.zeros(N_JOINTS), dt, brake=True)
                    self.tau = np.zeros(N_JOINTS)
                else:
                    self.plant.step(action.tau, dt)
                    self.tau = action.tau
            elif isinstance(action, stepper.PublishState):
                self.publish_state(action.t_ns, action.step_index)
            elif isinstance(action, stepper.PublishDiagnostics):
                self.publish_diagnostics(action)
            elif isinstance(action, stepper.Pace):
                if action.on:
                    self.pace_timer.reset()
                else:
                    self.pace_timer.cancel()
            elif isinstance(action, stepper.Dropped):
                self.dropped[action.topic] += 1
                self.log_throttled("dropped", "warning", action.text)
            else:
                self.log(action)

    def log(self, entry: stepper.Log) -> None:
        # rclpy ties a severity and its filters to the line that logs: one line each.
        logger = self.get_logger()
        if entry.level == "info":
            logger.info(entry.text)
        elif entry.level == "error":
            logger.error(entry.text)
        elif entry.throttled:
            self.log_throttled("core", "warning", entry.text)
        else:
            logger.warning(entry.text)

    # --- state and diagnostics ------------------------------------------------------------

    def publish_state(self, t: int, step_index: int) -> None:
        if self.core.lockstep:
            self.pub_clock(Clock(clock=time_msg(t)))
        q, qd = self.plant.q, self.plant.qd
        q_meas, qd_meas, torque_meas = self.noise.measure(q, qd, self.tau)
        self.pub_js(joint_state(t, q_meas, qd_meas, torque_meas))
        self.pub_cp(pose_stamped(t, tip_pose(q), contract.BASE_FRAME))
        if step_index % self.config.backbone_every == 0:
            self.pub_backbone(backbone_markers(t, joint_frames(q), contract.BASE_FRAME))

    def publish_diagnostics(self, action: stepper.PublishDiagnostics) -> None:
        array = DiagnosticArray()
        array.header.stamp = time_msg(action.stamp_ns)
        for name, level, message, values in action.statuses:
            array.status.append(diagnostic_status(name, "plant", level, message, values))
        self.pub_diag(array)

    def write_stats(self) -> None:
        """The counts of GraphNode, plus the gate's drops by reason and the braking."""
        super().write_stats()
        directory = str(self.get_parameter("stats_dir").value)
        if not directory:
            return
        path = Path(directory) / f"{self.get_name()}.json"
        try:
            data = json.loads(path.read_text())
            data.update(self.core.stats())
            path.write_text(json.dumps(data, indent=2, sort_keys=True))
        except (OSError, ValueError) as exc:
            print(f"error: cannot add the safety counts to {path}: {exc}", flush=True)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(PlantNode, args))


if __name__ == "__main__":
    main()
