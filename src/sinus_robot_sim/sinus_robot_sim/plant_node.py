"""The simulated slave: integrates eq. 3 and publishes what the robot's sensors see.

Lock-step (use_sim_time true): the plant owns /clock. It publishes step 0 when the
orchestration calls /slave/plant/start, and each later step only once the command stamped
for the current step has arrived on /slave/plant/servo_jf. Real-time: it steps on a wall
timer with the latest command, braking when commands stop.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from sinus_robot_sim import graph
from sinus_robot_sim.conversions import (
    MessageError,
    backbone_markers,
    joint_state,
    joint_vector,
    pose_stamped,
    stamp_ns,
    time_msg,
)
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.joints import N_JOINTS, ConfigError
from sinus_robot_sim.kinematics import joint_frames, tip_pose
from sinus_robot_sim.node_support import GraphNode, StartupError, run
from sinus_robot_sim.slave import (
    DEFAULT_ENCODER_NOISE_STD,
    DEFAULT_INITIAL_POSITION,
    DEFAULT_PERTURBATION,
    DEFAULT_SUBSTEPS,
    DEFAULT_TORQUE_NOISE_STD,
    default_plant_path,
    seeded_slave,
    step_period_ns,
)


def default_plant_file() -> str:
    return str(default_plant_path())


class PlantNode(GraphNode):
    def __init__(self) -> None:
        super().__init__("plant")
        rate_hz = self.declare(
            "rate_hz", 500.0, "Control and publishing rate [Hz].", low=10.0, high=5000.0
        )
        substeps = self.declare(
            "substeps", DEFAULT_SUBSTEPS, "RK4 substeps per control period.", low=1, high=1000
        )
        seed = self.declare(
            "seed", 0, "Seed of the parameter perturbation and sensor noise.", low=0, high=2**31 - 1
        )
        perturbation = self.declare(
            "perturbation",
            DEFAULT_PERTURBATION,
            "Relative deviation of the true plant parameters from the nominal ones.",
            low=0.0,
            high=0.5,
        )
        params_file = self.declare(
            "params_file", "", "Plant parameter YAML (empty: the installed config/plant.yaml)."
        )
        q0 = self.declare(
            "initial_position",
            list(DEFAULT_INITIAL_POSITION),
            "Initial joint position [m, rad, rad, rad].",
        )
        self.encoder_noise = np.asarray(
            self.declare(
                "encoder_noise_std",
                list(DEFAULT_ENCODER_NOISE_STD),
                "Encoder noise standard deviation per joint [m, rad, rad, rad].",
            ),
            dtype=float,
        )
        self.torque_noise = np.asarray(
            self.declare(
                "torque_noise_std",
                list(DEFAULT_TORQUE_NOISE_STD),
                "Joint torque sensor noise standard deviation per joint [N*m].",
            ),
            dtype=float,
        )
        self.duration_s = self.declare(
            "duration_s",
            0.0,
            "Stop stepping after this simulated time [s] (0: run until stopped).",
            low=0.0,
            high=1e6,
        )
        self.backbone_every = self.declare(
            "backbone_every", 10, "Publish the backbone markers every N steps.", low=1, high=100000
        )
        self.command_timeout_s = self.declare(
            "command_timeout_s",
            0.030,
            "Real-time mode: brake when no command arrived for this long [s].",
            low=0.001,
            high=10.0,
        )

        if (
            len(q0) != N_JOINTS
            or len(self.encoder_noise) != N_JOINTS
            or len(self.torque_noise) != N_JOINTS
        ):
            raise StartupError(
                "initial_position, encoder_noise_std and torque_noise_std "
                f"need {N_JOINTS} values each"
            )
        path = params_file or default_plant_file()
        try:
            nominal = load_plant_params(path)
        except (ConfigError, OSError) as exc:
            raise StartupError(str(exc)) from exc
        self.plant, self.noise = seeded_slave(
            nominal,
            int(seed),
            perturbation=float(perturbation),
            initial_position=q0,
            encoder_noise_std=self.encoder_noise,
            torque_noise_std=self.torque_noise,
            substeps=int(substeps),
        )
        self.dt_ns = step_period_ns(rate_hz)
        self.step_index = 0
        self.tau = np.zeros(N_JOINTS)
        self.started = False
        self.done = False

        self.pub_js = self.counted_publisher(graph.PLANT_MEASURED_JS, JointState)
        self.pub_cp = self.counted_publisher(graph.PLANT_MEASURED_CP, PoseStamped)
        self.pub_backbone = self.counted_publisher(graph.PLANT_BACKBONE, MarkerArray)
        self.create_subscription(
            JointState, graph.PLANT_SERVO_JF.name, self.on_command, graph.PLANT_SERVO_JF.qos
        )
        self.create_service(Trigger, graph.PLANT_START_SERVICE, self.on_start)
        if self.lockstep():
            self.pub_clock = self.counted_publisher(graph.CLOCK, Clock)
        else:
            self.last_command_ns = 0
            self.timer = self.create_timer(self.dt_ns * 1e-9, self.on_timer, autostart=False)
        self.get_logger().info(
            f"plant ready: {'lock-step' if self.lockstep() else 'real-time'} at "
            f"{rate_hz:g} Hz, seed {seed}, parameters {path}"
        )

    @property
    def t_ns(self) -> int:
        return self.step_index * self.dt_ns

    def on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.started:
            self.started = True
            if self.lockstep():
                self.publish_state()
            else:
                self.timer.reset()
        response.success = True
        response.message = f"stepping from t={self.t_ns * 1e-9:.3f} s"
        return response

    def on_command(self, msg: JointState) -> None:
        try:
            tau = joint_vector(msg, "effort", graph.PLANT_SERVO_JF.name)
        except MessageError as exc:
            self.dropped[graph.PLANT_SERVO_JF.name] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)
            return
        if not self.lockstep():
            self.tau = tau
            self.last_command_ns = self.get_clock().now().nanoseconds
            return
        if not self.started or self.done or stamp_ns(msg.header.stamp) != self.t_ns:
            return  # not the command for the step the plant waits on
        self.plant.step(tau, self.dt_ns * 1e-9)
        self.tau = tau
        self.step_index += 1
        if self.duration_s > 0.0 and self.t_ns >= round(self.duration_s * 1e9):
            self.done = True
        self.publish_state()

    def on_timer(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        stale = now_ns - self.last_command_ns > self.command_timeout_s * 1e9
        self.plant.step(np.zeros(N_JOINTS) if stale else self.tau, self.dt_ns * 1e-9, brake=stale)
        self.step_index += 1
        self.publish_state(now_ns)

    def publish_state(self, t_ns: int | None = None) -> None:
        t = self.t_ns if t_ns is None else t_ns
        if self.lockstep():
            self.pub_clock(Clock(clock=time_msg(t)))
        q, qd = self.plant.q, self.plant.qd
        q_meas, qd_meas, torque_meas = self.noise.measure(q, qd, self.tau)
        self.pub_js(joint_state(t, q_meas, qd_meas, torque_meas))
        self.pub_cp(pose_stamped(t, tip_pose(q), graph.BASE_FRAME))
        if self.step_index % self.backbone_every == 0:
            self.pub_backbone(backbone_markers(t, joint_frames(q), graph.BASE_FRAME))


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(PlantNode, args))


if __name__ == "__main__":
    main()
