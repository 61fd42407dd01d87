"""The master console: the surgeon's motion, processed as a surgical console does it.

Input is a scripted trajectory (`input: script`) or a joystick (`input: joy`, reading
sensor_msgs/Joy on /joy). Each control tick (each /clock tick in lock-step, a wall timer
in real time) it publishes /master/setpoint_js and the tip pose that setpoint asks for on
/master/setpoint_cp; the console state (following, clutched, operator absent) goes to
/diagnostics, with "master: input", what the /joy gate dropped.

Every Joy message passes a `JoyGate` first (enough axes and buttons for the mapping,
finite axes within [-1, 1], buttons 0 or 1, stamps in order). A bad one is dropped and
counted (stats json `dropped`, the input status) and stands for no input: the console sees
the operator absent and the master holds until the next good message.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Joy
from std_srvs.srv import Trigger

from sinus_common import contract
from sinus_common.conversions import (
    diagnostic_status,
    joint_state,
    pose_stamped,
    stamp_ns,
    time_msg,
)
from sinus_common.joints import JOINT_NAMES
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.safety import status_of_gates
from sinus_master_input.console import (
    DEFAULT_MOTION_SCALE,
    DEFAULT_VELOCITY_LIMIT,
    console_teleop,
    script_position,
    scripted_trajectory,
)
from sinus_master_input.joy_mapping import JoyGate, JoyInputError, JoyIntegrator, JoyMapping
from sinus_master_input.teleop import TeleopState
from sinus_robot_sim.kinematics import tip_pose

INPUTS = ("script", "joy")
JOY_TOPIC = "/joy"
INPUT_STATUS = "master: input"


class MasterNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("master", **kwargs)
        self.input = self.declare("input", "script", f"Master input: one of {INPUTS}.")
        trajectory = self.declare(
            "trajectory",
            "sinus_access",
            "Scripted trajectory: sinus_access, multisine, steps or hold.",
        )
        duration_scale = self.declare(
            "duration_scale",
            1.0,
            "Time scale of the scripted trajectory (2: twice as slow).",
            low=0.1,
            high=100.0,
        )
        seed = self.declare("seed", 0, "Seed of the multisine phases.", low=0, high=2**31 - 1)
        self.rate_hz = self.declare(
            "rate_hz", 500.0, "Setpoint rate in real-time mode [Hz].", low=1.0, high=5000.0
        )
        scale = self.declare(
            "motion_scale",
            list(DEFAULT_MOTION_SCALE),
            "Slave increment per master increment, per joint.",
        )
        vlimit = self.declare(
            "velocity_limit",
            list(DEFAULT_VELOCITY_LIMIT),
            "Setpoint velocity limit per joint [m/s, rad/s, rad/s, rad/s].",
        )
        self.diagnostics_every = self.declare(
            "diagnostics_every",
            500,
            "Publish /diagnostics every N ticks (and on change).",
            low=1,
            high=1000000,
        )
        if self.input not in INPUTS:
            raise StartupError(f"parameter input: '{self.input}' is not one of {INPUTS}")
        try:
            self.trajectory = scripted_trajectory(
                trajectory, seed=int(seed), duration_scale=float(duration_scale)
            )
            q0 = self.trajectory.sample(0.0)[0]
            self.teleop = console_teleop(self.trajectory, float(self.rate_hz), scale, vlimit)
        except (ValueError, TypeError) as exc:
            raise StartupError(str(exc)) from exc
        self.joy: JoyIntegrator | None = None
        self.joy_input: tuple[list[float], list[int]] = ([], [])
        mapping = JoyMapping()
        self.joy_gate = JoyGate(mapping, JOY_TOPIC)
        self.input_level: int | None = None  # of the input status last published
        if self.input == "joy":
            self.joy = JoyIntegrator(mapping, q0)
            self.create_subscription(Joy, JOY_TOPIC, self.on_joy, 10)
        self.ticks = 0
        self.prev_t: int | None = None
        self.last_state: TeleopState | None = None

        self.pub_js = self.counted_publisher(contract.MASTER_SETPOINT_JS, JointState)
        self.pub_cp = self.counted_publisher(contract.MASTER_SETPOINT_CP, PoseStamped)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        if self.lockstep():
            self.create_subscription(Clock, contract.CLOCK.name, self.on_clock, contract.CLOCK.qos)
        else:
            # Real time: the console starts when the orchestration says the graph is up.
            self.t0_ns = 0
            self.timer = self.create_timer(
                1.0 / float(self.rate_hz), self.on_timer, autostart=False
            )
            self.create_service(Trigger, contract.MASTER_START_SERVICE, self.on_start)

    def on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.t0_ns == 0:
            self.t0_ns = self.get_clock().now().nanoseconds
            self.timer.reset()
        response.success = True
        return response

    def on_joy(self, msg: Joy) -> None:
        try:
            self.joy_input = self.joy_gate.accept(
                stamp_ns(msg.header.stamp), list(msg.axes), list(msg.buttons)
            )
        except JoyInputError as exc:
            # No input until a good message: operator absent, the master holds.
            self.joy_input = ([], [])
            self.dropped[JOY_TOPIC] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)

    def on_clock(self, msg: Clock) -> None:
        self.tick(stamp_ns(msg.clock))

    def on_timer(self) -> None:
        self.tick(self.get_clock().now().nanoseconds)

    def tick(self, t_ns: int) -> None:
        if self.joy is not None:
            dt = 0.0 if self.prev_t is None else (t_ns - self.prev_t) * 1e-9
            axes, buttons = self.joy_input
            try:
                master_q, clutch, present = self.joy.step(axes, buttons, dt)
            except ValueError as exc:
                self.get_logger().warning(f"/joy: {exc}", throttle_duration_sec=1.0)
                master_q, clutch, present = self.joy.step([], [], 0.0)
        else:
            t_traj = t_ns if self.lockstep() else t_ns - self.t0_ns
            master_q = script_position(self.trajectory, t_traj)
            clutch, present = False, True
        self.prev_t = t_ns
        out = self.teleop.step(master_q, clutch=clutch, operator_present=present)
        self.pub_js(joint_state(t_ns, out.q, out.qd))
        self.pub_cp(pose_stamped(t_ns, tip_pose(out.q), contract.BASE_FRAME))
        self.ticks += 1
        input_level = status_of_gates([self.joy_gate])[0]  # type: ignore[list-item]
        if (
            out.state != self.last_state
            or input_level != self.input_level
            or self.ticks % self.diagnostics_every == 0
        ):
            self.last_state = out.state
            self.publish_diagnostics(t_ns, out.state, out.message)

    def publish_diagnostics(self, t_ns: int, state: TeleopState, message: str) -> None:
        level = DiagnosticStatus.OK if state == TeleopState.FOLLOWING else DiagnosticStatus.WARN
        array = DiagnosticArray()
        array.header.stamp = time_msg(t_ns)
        for name in JOINT_NAMES:
            array.status.append(
                diagnostic_status(
                    f"master: {name}",
                    name,
                    int(level[0]),
                    message,
                    {"state": state.name.lower(), "input": self.input},
                )
            )
        level, text, values = status_of_gates([self.joy_gate])  # type: ignore[list-item]
        self.input_level = level
        values["input"] = self.input
        array.status.append(diagnostic_status(INPUT_STATUS, self.get_name(), level, text, values))
        self.pub_diag(array)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(MasterNode, args))


if __name__ == "__main__":
    main()
