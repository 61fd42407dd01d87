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

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Joy
from std_srvs.srv import Trigger

from sinus_common import contract
from sinus_common.conversions import diagnostic_status, joint_state, pose_stamped, time_msg
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.reading import stamp_ns
from sinus_master_input.console import console_teleop, script_position, scripted_trajectory
from sinus_master_input.joy_mapping import JoyGate, JoyInputError, JoyIntegrator, JoyMapping
from sinus_master_input.params import MasterConfig
from sinus_master_input.status import ConsoleDiagnostics, console_statuses
from sinus_master_input.teleop import TeleopState
from sinus_robot_sim.kinematics import tip_pose

JOY_TOPIC = "/joy"


class MasterNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("master", **kwargs)
        self.config = config = self.declare_struct(MasterConfig)
        self.input = config.input
        self.rate_hz = config.rate_hz
        try:
            self.trajectory = scripted_trajectory(
                config.trajectory, seed=config.seed, duration_scale=config.duration_scale
            )
            q0 = self.trajectory.sample(0.0)[0]
            self.teleop = console_teleop(
                self.trajectory, config.rate_hz, config.motion_scale, config.velocity_limit
            )
        except (ValueError, TypeError) as exc:
            raise StartupError(str(exc)) from exc
        self.joy: JoyIntegrator | None = None
        self.joy_input: tuple[list[float], list[int]] = ([], [])
        mapping = JoyMapping()
        self.joy_gate = JoyGate(mapping, JOY_TOPIC)
        if self.input == "joy":
            self.joy = JoyIntegrator(mapping, q0)
            self.create_subscription(Joy, JOY_TOPIC, self.on_joy, 10)
        self.prev_t: int | None = None
        self.diagnostics = ConsoleDiagnostics(config.diagnostics_every)

        self.pub_js = self.counted_publisher(contract.MASTER_SETPOINT_JS, JointState)
        self.pub_cp = self.counted_publisher(contract.MASTER_SETPOINT_CP, PoseStamped)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        if self.lockstep():
            self.create_subscription(Clock, contract.CLOCK.name, self.on_clock, contract.CLOCK.qos)
        else:
            # Real time: the console starts when the orchestration says the graph is up.
            self.t0_ns = 0
            self.timer = self.create_timer(1.0 / config.rate_hz, self.on_timer, autostart=False)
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
            self.log_throttled("input", "warning", str(exc))

    def on_clock(self, msg: Clock) -> None:
        self.tick(stamp_ns(msg.clock))

    def on_timer(self) -> None:
        self.tick(self.node_clock_ns())

    def tick(self, t_ns: int) -> None:
        if self.joy is not None:
            dt = 0.0 if self.prev_t is None else (t_ns - self.prev_t) * 1e-9
            axes, buttons = self.joy_input
            try:
                master_q, clutch, present = self.joy.step(axes, buttons, dt)
            except ValueError as exc:
                self.log_throttled("joy", "warning", f"/joy: {exc}")
                master_q, clutch, present = self.joy.step([], [], 0.0)
        else:
            t_traj = t_ns if self.lockstep() else t_ns - self.t0_ns
            master_q = script_position(self.trajectory, t_traj)
            clutch, present = False, True
        self.prev_t = t_ns
        out = self.teleop.step(master_q, clutch=clutch, operator_present=present)
        self.pub_js(joint_state(t_ns, out.q, out.qd))
        self.pub_cp(pose_stamped(t_ns, tip_pose(out.q), contract.BASE_FRAME))
        if self.diagnostics.due(out.state, self.joy_gate):
            self.publish_diagnostics(t_ns, out.state, out.message)

    def publish_diagnostics(self, t_ns: int, state: TeleopState, message: str) -> None:
        array = DiagnosticArray()
        array.header.stamp = time_msg(t_ns)
        for status in console_statuses(state, message, self.input, self.joy_gate, self.get_name()):
            array.status.append(diagnostic_status(*status))
        self.pub_diag(array)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(MasterNode, args))


if __name__ == "__main__":
    main()
