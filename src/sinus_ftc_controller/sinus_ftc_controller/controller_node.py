"""The slave's controller: answers each measured state with one /slave/servo_jf.

Control laws (parameter `controller`): "flc" (eq. 33, flc.py), "oflc" (eq. 34) and
"adaptive" (eqs. 35-36, Table 4), the last two in oflc.py, fed with the diagnosis node's
estimates: /fdi/state_estimate (effort = actuator-fault estimate) and
/fdi/sensor_fault_estimate (position = encoder-fault estimate).

Lock-step: the command for stamp t is computed once the state and the setpoint stamped t
have arrived (and, for oflc / adaptive, both estimates stamped t: the diagnosis node
publishes them right after measurement t, from the command of t-1, so nothing waits in a
circle), and carries stamp t. Real-time: each state is answered at once with the latest
setpoint and the latest estimates.

Graceful degradation (oflc / adaptive): when the estimates for the state being answered
have not arrived `lockstep_estimate_wait_s` of WALL time after the state and the
setpoint were both there (lock-step; a steady-clock timer checks), or the latest
estimates are older than `estimate_timeout_s` of message time (real time), that step is
answered by the FLC on the measurement, and /diagnostics says "observer estimates stale:
FLC on the measurement" (WARN) until estimates are in time again (back to OK). In
lock-step, an observer that has sent nothing since that fallback is taken as gone: the
following states are answered by the FLC at once instead of after one wait each, until
an estimate arrives again; the next state then waits for its estimates as before.

Every command is accompanied by /ftc/gains (same stamp): position = the factor the PID
gains are multiplied by (1 for flc and oflc, and on fallback steps), velocity (adaptive
only) = Table 4's alpha_online in [0.1, 2].
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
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

from sinus_ftc_controller.controller_core import (
    CONTROLLERS,
    DEFAULT_DITHER_HOLD_STEPS,
    FUZZY_INPUTS,
    OBSERVER_BASED,
    ControlLaw,
    ControllerCore,
    build_law,
)
from sinus_ftc_controller.oflc import (
    DEFAULT_CHANGE_FULL_SCALE,
    DEFAULT_ERROR_FULL_SCALE,
    DEFAULT_INTEGRAL_LIMIT,
    DEFAULT_KD,
    DEFAULT_KI,
    DEFAULT_KP,
    AdaptiveFuzzyOflc,
)
from sinus_robot_sim import graph

STALE_MESSAGE = "observer estimates stale: FLC on the measurement"


class ControllerNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        self.kind = self.declare("controller", "flc", f"Control law: one of {CONTROLLERS}.")
        if self.kind not in CONTROLLERS:
            raise StartupError(
                f"parameter controller: '{self.kind}' is not one of {', '.join(CONTROLLERS)}"
            )
        kp = self.declare("kp", [DEFAULT_KP] * 4, "Proportional gain per joint [1/s^2].")
        kd = self.declare("kd", [DEFAULT_KD] * 4, "Derivative gain per joint [1/s].")
        ki = self.declare("ki", [DEFAULT_KI] * 4, "Integral gain per joint [1/s^3].")
        integral_limit = self.declare(
            "integral_limit",
            list(DEFAULT_INTEGRAL_LIMIT),
            "Anti-windup bound of the error integral per joint [m*s, rad*s, rad*s, rad*s].",
        )
        self.estimate_timeout_s = self.declare(
            "estimate_timeout_s",
            0.05,
            "oflc/adaptive, real time: answer with the FLC on the measurement when the "
            "latest estimates are older than this [s of message time].",
            low=0.001,
            high=60.0,
        )
        # Lock-step results must not depend on machine load, so the wait there is long:
        # it catches an observer that stopped, not one that is a little slow.
        self.lockstep_wait_s = self.declare(
            "lockstep_estimate_wait_s",
            1.0,
            "oflc/adaptive, lock-step: answer with the FLC on the measurement when the "
            "estimates for a state are this late [s of wall time].",
            low=0.001,
            high=60.0,
        )
        fuzzy_inputs = self.declare(
            "fuzzy_inputs",
            "symmetric",
            f"adaptive: Table 4's input convention, one of {tuple(FUZZY_INPUTS)}.",
        )
        error_full_scale = self.declare(
            "fuzzy_error_full_scale",
            list(DEFAULT_ERROR_FULL_SCALE),
            "adaptive: tracking error at the edge of Table 4's error universe (0.1) per "
            "joint [m, rad, rad, rad].",
        )
        change_full_scale = self.declare(
            "fuzzy_change_full_scale",
            list(DEFAULT_CHANGE_FULL_SCALE),
            "adaptive: error rate at the edge of Table 4's change universe (2) per joint "
            "[m/s, rad/s, rad/s, rad/s].",
        )
        alpha_reference = self.declare(
            "alpha_reference",
            0.0,
            "adaptive: the gains are scaled by alpha / alpha_reference; 0 takes "
            "alpha_online(0, 0) (resting gains = kp, kd, ki); 1 is eq. 36 literally.",
            low=0.0,
            high=2.0,
        )
        alpha_smoothing_s = self.declare(
            "alpha_smoothing_s",
            0.02,
            "adaptive: time constant of the first-order filter on alpha_online [s] (0: none).",
            low=0.0,
            high=10.0,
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
            self.law: ControlLaw = build_law(
                self.kind,
                nominal,
                kp=kp,
                kd=kd,
                ki=ki,
                integral_limit=integral_limit,
                fuzzy_inputs=fuzzy_inputs,
                error_full_scale=error_full_scale,
                change_full_scale=change_full_scale,
                alpha_reference=alpha_reference,
                alpha_smoothing_s=alpha_smoothing_s,
            )
        except (ConfigError, OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.uses_estimates = self.kind in OBSERVER_BASED
        # Identification runs: a pseudo-random binary torque dither, independent of the
        # feedback, so the recorded torques excite the plant's fast (inertial) dynamics.
        dither = self.declare(
            "dither_nm",
            [0.0] * N_JOINTS,
            "PRBS torque dither amplitude per joint added to the command [N*m] (0: none).",
        )
        seed = self.declare("seed", 0, "Seed of the dither sequence.", low=0, high=2**31 - 1)
        dither_hold = self.declare(
            "dither_hold_steps",
            DEFAULT_DITHER_HOLD_STEPS,
            "Commands each dither level is held for (longer holds move the joint further "
            "than the encoder noise within the controller's bandwidth).",
            low=1,
            high=1000,
        )
        if len(dither) != N_JOINTS or any(float(d) < 0.0 for d in dither):
            raise StartupError("parameter dither_nm: expected four non-negative torques")
        self.core = ControllerCore(
            self.law,
            nominal.max_torque,
            dither_nm=dither,
            seed=seed,
            dither_hold_steps=dither_hold,
        )
        self.states: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.setpoints: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.latest_setpoint: tuple[int, np.ndarray, np.ndarray] | None = None
        self.commands = 0
        self.last_levels: tuple[int, ...] = ()
        # Observer estimates by stamp (lock-step) and the latest ones (real time):
        # actuator-fault estimates (motor N*m) and encoder-fault estimates (joint units).
        self.actuator_estimates: dict[int, np.ndarray] = {}
        self.encoder_estimates: dict[int, np.ndarray] = {}
        self.latest_actuator: tuple[int, np.ndarray] | None = None
        self.latest_encoder: tuple[int, np.ndarray] | None = None
        # Lock-step: the stamp whose state and setpoint are here, waiting for its
        # estimates, and the steady-clock time (s) after which it is answered without them.
        self.waiting: tuple[int, float] | None = None
        self.wall_clock = time.monotonic  # seconds, steady; replaceable in tests
        self.answered_ns: int | None = None
        # Lock-step: the newest stamp any estimate came for. After a fallback, an observer
        # that has sent nothing since is taken as gone: the next states are answered at
        # once by the FLC, not after another wall-clock wait each, until estimates come
        # again (then the next state waits for its estimates as before).
        self.estimate_seen_ns = -1
        self.estimates_stale = False
        self.last_stale: bool | None = None
        self.fallbacks = 0

        self.pub_command = self.counted_publisher(graph.SERVO_JF, JointState)
        self.pub_gains = self.counted_publisher(graph.FTC_GAINS, JointState)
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
        if self.uses_estimates:
            self.create_subscription(
                JointState,
                graph.FDI_STATE_ESTIMATE.name,
                self.on_state_estimate,
                graph.FDI_STATE_ESTIMATE.qos,
            )
            self.create_subscription(
                JointState,
                graph.FDI_SENSOR_FAULT_ESTIMATE.name,
                self.on_sensor_fault_estimate,
                graph.FDI_SENSOR_FAULT_ESTIMATE.qos,
            )
            if self.lockstep():
                # /clock stands still while the plant waits for this node's command, so
                # the deadline runs on the steady (wall) clock, not on the node's clock.
                self.create_timer(
                    min(0.01, max(0.001, self.lockstep_wait_s / 5.0)),
                    self.check_deadline,
                    clock=Clock(clock_type=ClockType.STEADY_TIME),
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
            self.answer(t, q, qd, q_d, qd_d, self.latest_estimates(t))

    def on_setpoint(self, msg: JointState) -> None:
        setpoint = self.read(msg, graph.MASTER_SETPOINT_JS.name)
        if setpoint is None:
            return
        t, q_d, qd_d = setpoint
        self.latest_setpoint = (t, q_d, qd_d)
        if self.lockstep():
            self.setpoints[t] = (q_d, qd_d)
            self.try_answer(t)

    def read_channel(
        self, msg: JointState, channel: str, topic: str
    ) -> tuple[int, np.ndarray] | None:
        """(stamp, one channel) of an estimate message, or None (dropped, counted)."""
        try:
            value = joint_vector(msg, channel, topic)
        except MessageError as exc:
            self.dropped[topic] += 1
            self.get_logger().warning(str(exc), throttle_duration_sec=1.0)
            return None
        return stamp_ns(msg.header.stamp), value

    def on_state_estimate(self, msg: JointState) -> None:
        est = self.read_channel(msg, "effort", graph.FDI_STATE_ESTIMATE.name)
        if est is not None:
            self.take_estimate(est, self.actuator_estimates, "latest_actuator")

    def on_sensor_fault_estimate(self, msg: JointState) -> None:
        est = self.read_channel(msg, "position", graph.FDI_SENSOR_FAULT_ESTIMATE.name)
        if est is not None:
            self.take_estimate(est, self.encoder_estimates, "latest_encoder")

    def take_estimate(
        self, est: tuple[int, np.ndarray], buffer: dict[int, np.ndarray], latest: str
    ) -> None:
        t, value = est
        setattr(self, latest, est)
        if not self.lockstep():
            return
        self.estimate_seen_ns = max(self.estimate_seen_ns, t)
        if self.answered_ns is not None and t <= self.answered_ns:
            return  # too late: that stamp was answered without it
        buffer[t] = value
        self.try_answer(t)

    def latest_estimates(self, t: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Real time: the latest (actuator, encoder) estimates unless older than the timeout."""
        if not self.uses_estimates:
            return None
        if self.latest_actuator is None or self.latest_encoder is None:
            return None
        oldest = min(self.latest_actuator[0], self.latest_encoder[0])
        if t - oldest > self.estimate_timeout_s * 1e9:
            return None
        return self.latest_actuator[1], self.latest_encoder[1]

    def try_answer(self, t: int) -> None:
        """Lock-step: answer stamp t if everything it needs is here, else start waiting."""
        if t not in self.states or t not in self.setpoints:
            return
        estimates = None
        if self.uses_estimates:
            if t not in self.actuator_estimates or t not in self.encoder_estimates:
                silent = self.answered_ns is not None and self.estimate_seen_ns < self.answered_ns
                if self.estimates_stale and silent:
                    self.answer_stamp(t, None)
                    return
                if self.waiting is None or self.waiting[0] != t:
                    self.waiting = (t, self.wall_clock() + self.lockstep_wait_s)
                return
            estimates = (self.actuator_estimates[t], self.encoder_estimates[t])
        self.answer_stamp(t, estimates)

    def check_deadline(self) -> None:
        """Lock-step, steady-clock timer: answer a stamp whose estimates are overdue."""
        if self.waiting is None:
            return
        t, deadline = self.waiting
        if self.wall_clock() < deadline:
            return
        if t in self.states and t in self.setpoints:
            self.answer_stamp(t, None)
        else:
            self.waiting = None

    def answer_stamp(self, t: int, estimates: tuple[np.ndarray, np.ndarray] | None) -> None:
        q, qd = self.states.pop(t)
        q_d, qd_d = self.setpoints.pop(t)
        self.waiting = None
        self.answered_ns = t
        # Anything older can no longer be answered in lock-step.
        for buffer in (self.states, self.setpoints):
            for old in [k for k in buffer if k < t]:
                del buffer[old]
        for est_buffer in (self.actuator_estimates, self.encoder_estimates):
            for old in [k for k in est_buffer if k <= t]:
                del est_buffer[old]
        self.answer(t, q, qd, q_d, qd_d, estimates)

    def answer(
        self,
        t: int,
        q: np.ndarray,
        qd: np.ndarray,
        q_d: np.ndarray,
        qd_d: np.ndarray,
        estimates: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        if self.uses_estimates:
            self.estimates_stale = estimates is None
            if estimates is None:
                self.fallbacks += 1
                self.get_logger().warning(STALE_MESSAGE, throttle_duration_sec=1.0)
        tau = self.core.command(t, q, qd, q_d, qd_d, estimates)
        self.pub_command(joint_state(t, effort=tau))
        self.pub_gains(joint_state(t, position=self.core.gain_scale, velocity=self.core.alpha))
        self.commands += 1
        self.publish_diagnostics(t)

    def publish_diagnostics(self, t: int) -> None:
        saturated = self.law.saturated
        levels = tuple(
            int(DiagnosticStatus.WARN[0]) if s else int(DiagnosticStatus.OK[0]) for s in saturated
        )
        stale = self.estimates_stale
        if (
            levels == self.last_levels
            and stale == self.last_stale
            and self.commands % self.diagnostics_every != 1
        ):
            return
        self.last_levels = levels
        self.last_stale = stale
        array = DiagnosticArray()
        array.header.stamp = time_msg(t)
        for j, (name, level, sat) in enumerate(zip(JOINT_NAMES, levels, saturated, strict=True)):
            values: dict[str, object] = {"controller": self.kind, "saturated": bool(sat)}
            if isinstance(self.law, AdaptiveFuzzyOflc):
                values["gain_scale"] = float(self.core.gain_scale[j])
            array.status.append(
                diagnostic_status(
                    f"controller: {name}",
                    name,
                    level,
                    "torque saturated" if sat else f"{self.kind} tracking",
                    values,
                )
            )
        if self.uses_estimates:
            array.status.append(
                diagnostic_status(
                    "controller: estimates",
                    "controller",
                    int(DiagnosticStatus.WARN[0]) if stale else int(DiagnosticStatus.OK[0]),
                    STALE_MESSAGE if stale else "observer estimates in use",
                    {
                        "controller": self.kind,
                        "estimate_timeout_s": self.estimate_timeout_s,
                        "fallback_steps": self.fallbacks,
                    },
                )
            )
        self.pub_diag(array)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
