"""The slave's controller: answers each measured state with one /slave/servo_jf.

Lock-step: the command for stamp t is computed once both the state and the setpoint
stamped t have arrived, and carries stamp t. Real-time: each state is answered at once
with the latest setpoint.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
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
from sinus_robot_sim.joints import JOINT_NAMES, N_JOINTS, ConfigError
from sinus_robot_sim.node_support import GraphNode, StartupError, run
from sinus_robot_sim.plant_node import default_plant_file

from sinus_ftc_controller.flc import FeedbackLinearizationController, FlcConfig
from sinus_robot_sim import graph

CONTROLLERS = ("flc",)


class ControllerNode(GraphNode):
    def __init__(self) -> None:
        super().__init__("controller")
        self.kind = self.declare("controller", "flc", f"Control law: one of {CONTROLLERS}.")
        if self.kind not in CONTROLLERS:
            raise StartupError(
                f"parameter controller: '{self.kind}' is not one of {', '.join(CONTROLLERS)}"
            )
        kp = self.declare("kp", [3000.0] * 4, "Proportional gain per joint [1/s^2].")
        kd = self.declare("kd", [160.0] * 4, "Derivative gain per joint [1/s].")
        ki = self.declare("ki", [20000.0] * 4, "Integral gain per joint [1/s^3].")
        integral_limit = self.declare(
            "integral_limit",
            [0.002, 0.02, 0.02, 0.02],
            "Anti-windup bound of the error integral per joint [m*s, rad*s, rad*s, rad*s].",
        )
        params_file = self.declare(
            "params_file",
            "",
            "Nominal plant parameter YAML (empty: sinus_robot_sim's config/plant.yaml).",
        )
        self.diagnostics_every = self.declare(
            "diagnostics_every",
            500,
            "Publish /diagnostics every N commands (and on change).",
            low=1,
            high=1000000,
        )
        try:
            nominal = load_plant_params(params_file or default_plant_file())
            config = FlcConfig(
                kp=np.asarray(kp),
                kd=np.asarray(kd),
                ki=np.asarray(ki),
                torque_limit=np.asarray(nominal.max_torque),
                integral_limit=np.asarray(integral_limit),
            )
        except (ConfigError, OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.law = FeedbackLinearizationController(config, nominal)
        # Identification runs: a pseudo-random binary torque dither, independent of the
        # feedback, so the recorded torques excite the plant's fast (inertial) dynamics.
        dither = self.declare(
            "dither_nm",
            [0.0] * N_JOINTS,
            "PRBS torque dither amplitude per joint added to the command [N*m] (0: none).",
        )
        seed = self.declare("seed", 0, "Seed of the dither sequence.", low=0, high=2**31 - 1)
        self.dither_hold = self.declare(
            "dither_hold_steps",
            5,
            "Commands each dither level is held for (longer holds move the joint further "
            "than the encoder noise within the controller's bandwidth).",
            low=1,
            high=1000,
        )
        self.dither_signs = np.ones(N_JOINTS)
        if len(dither) != N_JOINTS or any(float(d) < 0.0 for d in dither):
            raise StartupError("parameter dither_nm: expected four non-negative torques")
        self.dither = np.asarray(dither, dtype=float)
        self.dither_rng = np.random.default_rng([seed, 0xD17])
        self.torque_limit = np.asarray(nominal.max_torque, dtype=float)
        self.states: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.setpoints: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.prev_setpoint: tuple[int, np.ndarray] | None = None
        self.latest_setpoint: tuple[int, np.ndarray, np.ndarray] | None = None
        self.prev_state_ns: int | None = None
        self.commands = 0
        self.last_levels: tuple[int, ...] = ()

        self.pub_command = self.counted_publisher(graph.SERVO_JF, JointState)
        self.pub_diag = self.counted_publisher(graph.DIAGNOSTICS, DiagnosticArray)
        self.create_subscription(
            JointState, graph.MEASURED_JS.name, self.on_state, graph.MEASURED_JS.qos
        )
        self.create_subscription(
            JointState,
            graph.MASTER_SETPOINT_JS.name,
            self.on_setpoint,
            graph.MASTER_SETPOINT_JS.qos,
        )

    def read(self, msg: JointState, topic: str) -> tuple[int, np.ndarray, np.ndarray] | None:
        """(stamp, position, velocity) of a message, or None (dropped, counted) if unusable."""
        try:
            q = joint_vector(msg, "position", topic)
            qd = joint_vector(msg, "velocity", topic)
        except MessageError as exc:
            self.dropped[topic] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)
            return None
        return stamp_ns(msg.header.stamp), q, qd

    def on_state(self, msg: JointState) -> None:
        state = self.read(msg, graph.MEASURED_JS.name)
        if state is None:
            return
        t, q, qd = state
        if self.lockstep():
            self.states[t] = (q, qd)
            self.try_answer(t)
        elif self.latest_setpoint is not None:
            _, q_d, qd_d = self.latest_setpoint
            self.answer(t, q, qd, q_d, qd_d)

    def on_setpoint(self, msg: JointState) -> None:
        setpoint = self.read(msg, graph.MASTER_SETPOINT_JS.name)
        if setpoint is None:
            return
        t, q_d, qd_d = setpoint
        self.latest_setpoint = (t, q_d, qd_d)
        if self.lockstep():
            self.setpoints[t] = (q_d, qd_d)
            self.try_answer(t)

    def try_answer(self, t: int) -> None:
        if t in self.states and t in self.setpoints:
            q, qd = self.states.pop(t)
            q_d, qd_d = self.setpoints.pop(t)
            # Anything older can no longer be answered in lock-step.
            for buffer in (self.states, self.setpoints):
                for old in [k for k in buffer if k < t]:
                    del buffer[old]
            self.answer(t, q, qd, q_d, qd_d)

    def answer(
        self, t: int, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray
    ) -> None:
        # Desired acceleration from the setpoint's velocity (JointState has no such field).
        qdd_d = np.zeros(N_JOINTS)
        if self.prev_setpoint is not None and t > self.prev_setpoint[0]:
            qdd_d = (qd_d - self.prev_setpoint[1]) / ((t - self.prev_setpoint[0]) * 1e-9)
        self.prev_setpoint = (t, qd_d)
        dt = 0.0 if self.prev_state_ns is None else (t - self.prev_state_ns) * 1e-9
        self.prev_state_ns = t
        tau = self.law.step(q, qd, q_d, qd_d, qdd_d, dt)
        if np.any(self.dither > 0.0):
            if self.commands % self.dither_hold == 0:
                self.dither_signs = np.where(self.dither_rng.random(N_JOINTS) < 0.5, -1.0, 1.0)
            tau = np.clip(
                tau + self.dither_signs * self.dither, -self.torque_limit, self.torque_limit
            )
        self.pub_command(joint_state(t, effort=tau))
        self.commands += 1
        self.publish_diagnostics(t)

    def publish_diagnostics(self, t: int) -> None:
        saturated = self.law.saturated
        levels = tuple(
            int(DiagnosticStatus.WARN[0]) if s else int(DiagnosticStatus.OK[0]) for s in saturated
        )
        if levels == self.last_levels and self.commands % self.diagnostics_every != 1:
            return
        self.last_levels = levels
        array = DiagnosticArray()
        array.header.stamp = time_msg(t)
        for name, level, sat in zip(JOINT_NAMES, levels, saturated, strict=True):
            array.status.append(
                diagnostic_status(
                    f"controller: {name}",
                    name,
                    level,
                    "torque saturated" if sat else f"{self.kind} tracking",
                    {"controller": self.kind, "saturated": bool(sat)},
                )
            )
        self.pub_diag(array)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
