"""The slave's controller: answers each measured state with one /slave/servo_jf.

Control laws (parameter `controller`): "flc" (eq. 33, flc.py), "oflc" (eq. 34) and
"adaptive" (eqs. 35-36, Table 4), the last two in oflc.py, fed with the diagnosis node's
estimates: /fdi/state_estimate (effort = actuator-fault estimate) and
/fdi/sensor_fault_estimate (position = encoder-fault estimate).

Setpoints come from /slave/setpoint_js, the master link's slave end (the bridge relays
/master/setpoint_js there with the scenario's communication faults). Lock-step: the
command for stamp t is computed once the state and the setpoint message stamped t have
arrived (and, for oflc / adaptive, both estimates stamped t: the diagnosis node publishes
them right after measurement t, from the command of t-1, so nothing waits in a circle),
and carries stamp t. A setpoint message with the joint names but no positions and
velocities says "the link delivered nothing new this tick": that stamp is answered with
the last setpoint delivered. Real-time: each state is answered at once with the latest
setpoint and the latest estimates; before the first setpoint, no command (the plant
brakes).

Graceful degradation (oflc / adaptive): when the estimates for the state being answered
have not arrived `lockstep_estimate_wait_s` of WALL time after the state and the
setpoint were both there (lock-step; a steady-clock timer checks), or the latest
estimates are older than `estimate_timeout_s` of message time (real time), that step is
answered by the FLC on the measurement, and /diagnostics says "observer estimates stale:
FLC on the measurement" (WARN) until estimates are in time again (back to OK). In
lock-step, an observer that has sent nothing since that fallback is taken as gone: the
following states are answered by the FLC at once instead of after one wait each, until
an estimate arrives again; the next state then waits for its estimates as before.

Fail safe (when in doubt the slave holds still and the node says why):

- Every subscription has an `InputGate` (names, finiteness, order; states and setpoints
  also the slave's physical range): a bad message is dropped and counted
  (`dropped[topic]`, `controller: input`), never used for a torque. Only accepted stamps
  advance a gate, so the good message of a stamp is still taken after a bad one.
- Hold (`controller_core.HoldReference`): the reference freezes at the position the law
  tracks (the measurement, less the encoder-fault estimate where one is used) with zero
  velocity, tracked with the configured law; when every cause cleared, it goes back to
  the live setpoint over `recover_s` (smoothstep, no jump). Causes: no setpoint delivered
  for more than `setpoint_timeout_s` (lock-step: of stamps; real time: of the node clock,
  checked at each state and on a timer), none delivered yet (lock-step), an intruder
  publishing on /master/setpoint_js or /slave/setpoint_js (safety.IntruderMonitor: seen
  from its first delivered message by the publication sequence numbers, the node
  listening to /master/setpoint_js raw for that alone, and named from the ROS graph,
  polled every `intruder_poll_s` on a steady timer; an intruder's messages on
  /slave/setpoint_js are refused, the expected ones ignored meanwhile), and in
  real time no state for `state_timeout_periods` control periods (a timer then publishes
  each period the law's torque at the last state with reference = its position, zero
  velocity).
- Lock-step, from the first setpoint message on: a setpoint message that has not come
  `lockstep_setpoint_wait_s` of wall time after its state is taken as "nothing
  delivered"; a link end that has sent nothing since is taken as gone and the next states
  are answered at once (one wait, not one per step). No state for
  `lockstep_state_wait_s` of wall time after a command (before `duration_s`, the plant's
  end of the run) is reported STALE by the steady timer (no commands: /clock stands
  still).
- /diagnostics: `controller: <joint>`, `controller: estimates` (oflc / adaptive),
  `controller: setpoints`, `controller: state`, `controller: intruders`, `controller:
  master link` (missing, late and reordered setpoints) and `controller: input`, on every
  change of level and every `diagnostics_every` commands.

Every command is accompanied by /ftc/gains (same stamp): position = the factor the PID
gains are multiplied by (1 for flc and oflc, and on fallback steps), velocity (adaptive
only) = Table 4's alpha_online in [0.1, 2].
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import diagnostic_status, joint_state, time_msg
from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES, N_JOINTS, ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.reading import MessageError, stamp_ns
from sinus_common.safety import (
    ERROR,
    OK,
    STALE,
    WARN,
    IntruderMonitor,
    Watchdog,
    publisher_names,
    sequence_number,
    status_of_gates,
    status_of_watchdog,
)
from sinus_ftc_controller.controller_core import (
    CONTROLLERS,
    DEFAULT_DITHER_HOLD_STEPS,
    FUZZY_INPUTS,
    OBSERVER_BASED,
    ControlLaw,
    ControllerCore,
    HoldReference,
    LinkMonitor,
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
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.ranges import estimate_range, input_range
from sinus_robot_sim.slave import default_plant_file, step_period_ns

STALE_MESSAGE = "observer estimates stale: FLC on the measurement"

# How a lock-step stamp's setpoint was resolved.
DELIVERED = "delivered"  # a setpoint came for it
EMPTY = "empty"  # the link delivered nothing new in that tick (names-only message)
MISSING = "missing"  # no message within lockstep_setpoint_wait_s (or the link end is gone)
IGNORED = "ignored"  # an intruder publishes: setpoints are not used

Setpoint = tuple[str, np.ndarray | None, np.ndarray | None]


def is_empty_setpoint(msg: Any) -> bool:
    """The lock-step "nothing delivered" marker: joint names, no positions, no velocities."""
    try:
        return len(msg.name) > 0 and len(msg.position) == 0 and len(msg.velocity) == 0
    except (AttributeError, TypeError):
        return False


class SetpointGate(InputGate):
    """The setpoint stream's gate: also accepts the "nothing delivered" marker (the four
    joint names, no positions and velocities), with no channels; it takes part in the
    order check like any other message of the stream."""

    def accept(self, msg: Any, now_ns: int | None = None) -> tuple[int, dict[str, np.ndarray]]:
        if not is_empty_setpoint(msg):
            return super().accept(msg, now_ns)
        try:
            t_ns = stamp_ns(msg.header.stamp)
            names = [str(n) for n in msg.name]
        except (AttributeError, TypeError, ValueError, OverflowError) as exc:
            raise self._reject("malformed", f"unreadable message ({exc})") from exc
        if sorted(names) != sorted(JOINT_NAMES):
            raise self._reject("malformed", f"joint names {names} are not {list(JOINT_NAMES)}")
        self.take_stamp(t_ns, now_ns)
        return t_ns, {}


def _stamp_or_none(msg: Any) -> int | None:
    try:
        return stamp_ns(msg.header.stamp)
    except (AttributeError, TypeError, ValueError, OverflowError):
        return None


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
        self.is_lockstep = self.lockstep()
        setpoint_timeout_s = self.declare(
            "setpoint_timeout_s",
            0.030,
            "Hold when no setpoint was delivered for this long [s of message time in "
            "lock-step, of the node clock in real time].",
            low=0.001,
            high=60.0,
        )
        state_timeout_periods = self.declare(
            "state_timeout_periods",
            3,
            "Real time: hold (a timer commands the last position) when no state came for "
            "this many control periods.",
            low=1,
            high=100000,
        )
        rate_hz = self.declare(
            "rate_hz",
            500.0,
            "Control rate of the graph (the plant's and the master's rate_hz) [Hz]: the "
            "period of the state timeout, the real-time hold timer and the setpoint gaps.",
            low=10.0,
            high=5000.0,
        )
        self.intruder_poll_s = self.declare(
            "intruder_poll_s",
            0.2,
            "Look for intruders publishing setpoints every this long [s of wall time].",
            low=0.01,
            high=60.0,
        )
        adopt_after_ns, clear_after_ns = self.declare_sender_timing("the setpoint streams")
        self.lockstep_setpoint_wait_s = self.declare(
            "lockstep_setpoint_wait_s",
            1.0,
            "Lock-step: a state's setpoint message this late is taken as 'nothing "
            "delivered' [s of wall time].",
            low=0.001,
            high=60.0,
        )
        self.lockstep_state_wait_s = self.declare(
            "lockstep_state_wait_s",
            3.0,
            "Lock-step: report the state STALE when none came this long after a command "
            "[s of wall time].",
            low=0.001,
            high=60.0,
        )
        recover_s = self.declare(
            "recover_s",
            0.3,
            "After a hold, go from the hold point to the live setpoint over this long [s] "
            "(longer when the setpoint went far: see recover_velocity).",
            low=0.0,
            high=60.0,
        )
        recover_velocity = self.declare(
            "recover_velocity",
            [0.05, 4.0, 5.0, 3.0],
            "After a hold, the reference moves back at most this fast per joint "
            "[m/s, rad/s x3] (the master console's velocity limit).",
        )
        link_age_warn_s = self.declare(
            "link_age_warn_s",
            0.02,
            "Real time: a setpoint older than this on arrival is late (master link WARN) [s].",
            low=0.0,
            high=60.0,
        )
        link_clean_s = self.declare(
            "link_clean_s",
            0.5,
            "The master link is OK again after this long without a fault [s].",
            low=0.0,
            high=60.0,
        )
        duration_s = self.declare(
            "duration_s",
            0.0,
            "Lock-step: the plant's duration_s (0: unknown); no state is expected after "
            "the one stamped at or after it, so the graph falling quiet then is no fault [s].",
            low=0.0,
            high=1e6,
        )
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
        self.period_ns = step_period_ns(rate_hz)
        self.duration_ns = round(duration_s * 1e9)
        try:
            self.hold = HoldReference(recover_s, recover_velocity)
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        if len(recover_velocity) != N_JOINTS:
            raise StartupError("parameter recover_velocity: expected four values")
        self.link = LinkMonitor(
            self.period_ns, round(link_age_warn_s * 1e9), round(link_clean_s * 1e9)
        )
        self.setpoint_watch = Watchdog("setpoints", round(setpoint_timeout_s * 1e9))
        self.state_watch = Watchdog("states", state_timeout_periods * self.period_ns)
        self.intruders = IntruderMonitor(
            {
                topic: contract.EXPECTED_PUBLISHERS[topic]
                for topic in (contract.MASTER_SETPOINT_JS.name, contract.SLAVE_SETPOINT_JS.name)
            },
            adopt_after_ns=adopt_after_ns,
            clear_after_ns=clear_after_ns,
            epoch=lambda: self.wall_time(),
        )
        physical = input_range(nominal)
        # Stamps far from the node's clock are refused: besides a bad sender, that is a
        # restarted controller's backlog (transient-local history it must not answer).
        tolerance_ns = round(
            1e9
            * self.declare(
                "input_clock_tolerance_s",
                0.5,
                "Drop an input stamped further than this from the node's clock [s].",
                low=0.001,
                high=1e6,
            )
        )
        self.gate_state = InputGate(
            contract.MEASURED_JS.name,
            ("position", "velocity"),
            physical,
            clock_tolerance_ns=tolerance_ns,
        )
        self.gate_setpoint = SetpointGate(
            contract.SLAVE_SETPOINT_JS.name,
            ("position", "velocity"),
            physical,
            clock_tolerance_ns=tolerance_ns,
        )
        estimates = estimate_range(nominal)
        self.gate_actuator = InputGate(
            contract.FDI_STATE_ESTIMATE.name,
            ("effort",),
            estimates,
            clock_tolerance_ns=tolerance_ns,
        )
        self.gate_encoder = InputGate(
            contract.FDI_SENSOR_FAULT_ESTIMATE.name,
            ("position",),
            estimates,
            clock_tolerance_ns=tolerance_ns,
        )
        self.gates = [self.gate_state, self.gate_setpoint]
        if self.uses_estimates:
            self.gates += [self.gate_actuator, self.gate_encoder]
        # Clocks and the graph query, replaceable in tests: the steady clock (s), the
        # wall clock (s since the epoch, for detected_wall_time), the node's clock (ns).
        self.wall_clock: Callable[[], float] = time.monotonic
        self.wall_time: Callable[[], float] = time.time
        self.now_ns: Callable[[], int] = self._node_clock_ns
        self.publisher_query = publisher_names(self)

        self.states: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.setpoints: dict[int, Setpoint] = {}
        # The last setpoint delivered (stamp, q_d, qd_d): what is tracked.
        self.latest_setpoint: tuple[int, np.ndarray, np.ndarray] | None = None
        self.last_state: tuple[int, np.ndarray, np.ndarray] | None = None
        self.first_state_ns: int | None = None  # real time: node clock at the first state
        self.last_estimates: tuple[np.ndarray, np.ndarray] | None = None
        self.commands = 0
        self.hold_commands = 0
        self.last_command_ns: int | None = None  # the stamp of the last command sent
        self.late_states = 0  # real time: states older than the last command, not answered
        self.last_signature: tuple[int, ...] | None = None
        # Observer estimates by stamp (lock-step) and the latest ones (real time):
        # actuator-fault estimates (motor N*m) and encoder-fault estimates (joint units).
        self.actuator_estimates: dict[int, np.ndarray] = {}
        self.encoder_estimates: dict[int, np.ndarray] = {}
        self.latest_actuator: tuple[int, np.ndarray] | None = None
        self.latest_encoder: tuple[int, np.ndarray] | None = None
        # Lock-step: the stamp whose state and setpoint are here, waiting for its
        # estimates, and the steady-clock time (s) after which it is answered without them.
        self.waiting: tuple[int, float] | None = None
        self.answered_ns: int | None = None
        # Lock-step: the newest stamp any estimate came for. After a fallback, an observer
        # that has sent nothing since is taken as gone: the next states are answered at
        # once by the FLC, not after another wall-clock wait each, until estimates come
        # again (then the next state waits for its estimates as before).
        self.estimate_seen_ns = -1
        self.estimates_stale = False
        self.fallbacks = 0
        # Lock-step, the same for the setpoint messages: the stamp whose state is here,
        # waiting for its setpoint message, with its deadline (steady s); the newest stamp
        # a setpoint message was accepted for; whether the last answered stamp had to do
        # without one.
        self.setpoint_waiting: tuple[int, float] | None = None
        self.setpoint_seen_ns = -1
        self.setpoint_fell_back = False
        self.setpoint_fallbacks = 0
        self.ignored_setpoints = 0
        self.reordered_setpoints = 0
        # The newest setpoint stamp accepted while no intruder published: where the order
        # check restarts once an intruder is gone.
        self.trusted_setpoint_ns: int | None = None
        # Lock-step: steady time since which the next state is owed (after a command).
        self.owed_since: float | None = None
        self.lockstep_state_stale = False
        self.state_stale_episodes = 0

        self.pub_command = self.counted_publisher(contract.SERVO_JF, JointState)
        self.pub_gains = self.counted_publisher(contract.FTC_GAINS, JointState)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.create_subscription(
            JointState, contract.MEASURED_JS.name, self.on_state, contract.MEASURED_JS.qos
        )
        self.create_subscription(
            JointState,
            contract.SLAVE_SETPOINT_JS.name,
            lambda msg, info: self.on_setpoint(msg, sequence_number(info)),
            contract.SLAVE_SETPOINT_JS.qos,
        )
        # The master's stream, as it reaches the bridge: only who sends it matters here.
        self.create_subscription(
            JointState,
            contract.MASTER_SETPOINT_JS.name,
            lambda _raw, info: self.on_watched(
                contract.MASTER_SETPOINT_JS.name, sequence_number(info)
            ),
            contract.MASTER_SETPOINT_JS.qos,
            raw=True,
        )
        if self.uses_estimates:
            self.create_subscription(
                JointState,
                contract.FDI_STATE_ESTIMATE.name,
                self.on_state_estimate,
                contract.FDI_STATE_ESTIMATE.qos,
            )
            self.create_subscription(
                JointState,
                contract.FDI_SENSOR_FAULT_ESTIMATE.name,
                self.on_sensor_fault_estimate,
                contract.FDI_SENSOR_FAULT_ESTIMATE.qos,
            )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.is_lockstep:
            # /clock stands still while the plant waits for this node's command, so
            # the deadlines run on the steady (wall) clock, not on the node's clock.
            waits = [self.lockstep_setpoint_wait_s, self.lockstep_state_wait_s]
            if self.uses_estimates:
                waits.append(self.lockstep_wait_s)
            self.create_timer(
                min(0.01, max(0.001, min(waits) / 5.0)), self.check_deadline, clock=steady
            )
        else:
            self.create_timer(self.period_ns * 1e-9, self.on_control_timer)
        self.create_timer(self.intruder_poll_s, self.poll_intruders, clock=steady)

    def _node_clock_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def drop(self, topic: str, exc: Exception) -> None:
        self.dropped[topic] += 1
        self.get_logger().warning(str(exc), throttle_duration_sec=1.0)

    # --- subscriptions -------------------------------------------------------------

    def on_state(self, msg: JointState) -> None:
        try:
            t, channels = self.gate_state.accept(msg, self.now_ns())
        except MessageError as exc:
            self.drop(contract.MEASURED_JS.name, exc)
            return
        q, qd = channels["position"], channels["velocity"]
        self.last_state = (t, q, qd)
        if self.is_lockstep:
            self.state_watch.feed(t)
            self.owed_since = None
            if self.lockstep_state_stale:
                self.lockstep_state_stale = False
                self.get_logger().info("states arriving again")
            self.states[t] = (q, qd)
            self.try_answer(t)
            return
        now = self.now_ns()
        if self.first_state_ns is None:
            self.first_state_ns = now
        if self.state_watch.feed(now):
            self.get_logger().info("states arriving again")
        self.setpoint_watch.check(now)
        if self.latest_setpoint is None:
            return  # nothing to track yet: no command (the plant brakes)
        self.answer(t, q, qd, self.latest_estimates(t))

    def on_setpoint(self, msg: JointState, seq: int | None = None) -> None:
        """A message on /slave/setpoint_js with its publication sequence number."""
        topic = contract.SLAVE_SETPOINT_JS.name
        if not self.on_watched(topic, seq):
            return  # an intruder's: never used, nor checked against the gate's order
        if not self.is_lockstep:
            # A jittered link reorders: a link symptom (controller: master link), not bad
            # input; the older setpoint is not used.
            t_raw = _stamp_or_none(msg)
            last = self.gate_setpoint.last_ns
            if t_raw is not None and last is not None and t_raw <= last:
                self.reordered_setpoints += 1
                self.dropped[topic] += 1
                self.link.reordered(self.now_ns())
                return
        try:
            t, channels = self.gate_setpoint.accept(msg, self.now_ns())
        except MessageError as exc:
            self.drop(topic, exc)
            return
        intruded = self.intruders_present()
        if not intruded:
            self.trusted_setpoint_ns = t
        if self.is_lockstep:
            self.setpoint_seen_ns = max(self.setpoint_seen_ns, t)
            if self.answered_ns is not None and t <= self.answered_ns:
                return  # too late: that stamp was answered without it
            if channels:
                self.setpoints[t] = (DELIVERED, channels["position"], channels["velocity"])
            else:
                self.setpoints[t] = (EMPTY, None, None)
            self.try_answer(t)
            return
        if not channels:
            return  # the lock-step marker: nothing delivered, nothing to do
        if intruded:
            self.ignored_setpoints += 1
            return
        now = self.now_ns()
        self.latest_setpoint = (t, channels["position"], channels["velocity"])
        self.setpoint_watch.feed(now)
        self.link.delivered(t, now, age_ns=now - t, count_gaps=True)

    def on_state_estimate(self, msg: JointState) -> None:
        self.take_estimate(msg, self.gate_actuator, "effort", self.actuator_estimates, True)

    def on_sensor_fault_estimate(self, msg: JointState) -> None:
        self.take_estimate(msg, self.gate_encoder, "position", self.encoder_estimates, False)

    def take_estimate(
        self,
        msg: JointState,
        gate: InputGate,
        channel: str,
        buffer: dict[int, np.ndarray],
        actuator: bool,
    ) -> None:
        try:
            t, channels = gate.accept(msg, self.now_ns())
        except MessageError as exc:
            self.drop(gate.topic, exc)
            return
        est = (t, channels[channel])
        if actuator:
            self.latest_actuator = est
        else:
            self.latest_encoder = est
        if not self.is_lockstep:
            return
        self.estimate_seen_ns = max(self.estimate_seen_ns, t)
        if self.answered_ns is not None and t <= self.answered_ns:
            return  # too late: that stamp was answered without it
        buffer[t] = est[1]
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

    # --- lock-step pairing ----------------------------------------------------------

    def try_answer(self, t: int) -> None:
        """Lock-step: answer stamp t if everything it needs is here, else start waiting."""
        if t not in self.states:
            return
        if t not in self.setpoints:
            if self.intruders_present():
                self.setpoints[t] = (IGNORED, None, None)  # holding anyway: no wait
            elif (
                self.setpoint_fell_back
                and self.answered_ns is not None
                and self.setpoint_seen_ns < self.answered_ns
            ):
                self.setpoints[t] = (MISSING, None, None)  # the link's end is gone
            else:
                # Armed by the first setpoint message: how long the ring takes to start
                # (discovery, a slow import) is no fault, and a deadline there would make
                # the run's start depend on machine load.
                armed = self.setpoint_seen_ns >= 0
                if armed and (self.setpoint_waiting is None or self.setpoint_waiting[0] != t):
                    self.setpoint_waiting = (t, self.wall_clock() + self.lockstep_setpoint_wait_s)
                return
        estimates = None
        if self.uses_estimates:
            if t not in self.actuator_estimates or t not in self.encoder_estimates:
                silent = self.answered_ns is not None and self.estimate_seen_ns < self.answered_ns
                if self.estimates_stale and silent:
                    self.answer_stamp(t, None)
                    return
                # Armed by the first estimate, as the setpoint wait: a slow start of the
                # diagnosis node is no fault (it made step 0 fall back under load).
                armed = self.estimate_seen_ns >= 0
                if armed and (self.waiting is None or self.waiting[0] != t):
                    self.waiting = (t, self.wall_clock() + self.lockstep_wait_s)
                return
            estimates = (self.actuator_estimates[t], self.encoder_estimates[t])
        self.answer_stamp(t, estimates)

    def check_deadline(self) -> None:
        """Lock-step, steady-clock timer: answer a stamp whose setpoint message or
        estimates are overdue; report a state that does not come."""
        now = self.wall_clock()
        if self.setpoint_waiting is not None and now >= self.setpoint_waiting[1]:
            t = self.setpoint_waiting[0]
            self.setpoint_waiting = None
            if t in self.states and t not in self.setpoints:
                self.get_logger().warning(
                    f"no setpoint message for stamp {t * 1e-9:.6f} s within "
                    f"{self.lockstep_setpoint_wait_s:g} s: taken as nothing delivered",
                    throttle_duration_sec=1.0,
                )
                self.setpoints[t] = (MISSING, None, None)
                self.try_answer(t)
        if self.waiting is not None and now >= self.waiting[1]:
            t = self.waiting[0]
            if t in self.states and t in self.setpoints:
                self.answer_stamp(t, None)
            else:
                self.waiting = None
        if (
            self.owed_since is not None
            and not self.lockstep_state_stale
            and now - self.owed_since > self.lockstep_state_wait_s
        ):
            self.lockstep_state_stale = True
            self.state_stale_episodes += 1
            self.get_logger().warning(self.lockstep_state_message())
            self.publish_diagnostics(self.diagnostics_stamp(), event=True)

    def answer_stamp(self, t: int, estimates: tuple[np.ndarray, np.ndarray] | None) -> None:
        q, qd = self.states.pop(t)
        kind, q_d, qd_d = self.setpoints.pop(t)
        self.waiting = None
        if self.setpoint_waiting is not None and self.setpoint_waiting[0] <= t:
            self.setpoint_waiting = None
        self.answered_ns = t
        # Anything older can no longer be answered in lock-step.
        for buffer in (self.states, self.setpoints):
            for old in [k for k in buffer if k < t]:
                del buffer[old]
        for est_buffer in (self.actuator_estimates, self.encoder_estimates):
            for old in [k for k in est_buffer if k <= t]:
                del est_buffer[old]
        if kind == DELIVERED and self.intruders_present():
            kind = IGNORED
        self.setpoint_fell_back = kind == MISSING
        if kind == DELIVERED and q_d is not None and qd_d is not None:
            self.latest_setpoint = (t, q_d, qd_d)
            self.setpoint_watch.feed(t)
            self.link.delivered(t, t)
        elif kind == IGNORED:
            self.ignored_setpoints += 1
        else:
            self.setpoint_fallbacks += kind == MISSING
            self.link.missed(t)
        self.setpoint_watch.check(t)
        self.answer(t, q, qd, estimates)
        end = self.duration_ns > 0 and t >= self.duration_ns
        self.owed_since = None if (self.states or end) else self.wall_clock()

    # --- commands -------------------------------------------------------------------

    def hold_causes(self) -> list[str]:
        causes = []
        if self.intruders_present():
            causes.append("intruders")
        if self.latest_setpoint is None:
            causes.append("no setpoint delivered yet")
        elif self.setpoint_watch.tripped:
            causes.append("setpoints stale")
        if not self.is_lockstep and self.state_watch.tripped:
            causes.append("states stale")
        return causes

    def answer(
        self,
        t: int,
        q: np.ndarray,
        qd: np.ndarray,
        estimates: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        if self.last_command_ns is not None and t <= self.last_command_ns:
            # Real time: a state older than a hold command already sent (the timer's,
            # stamped with the node's clock) is not answered: commands go forward in time.
            self.late_states += 1
            return
        if self.uses_estimates:
            self.estimates_stale = estimates is None
            if estimates is None:
                self.fallbacks += 1
                self.get_logger().warning(STALE_MESSAGE, throttle_duration_sec=1.0)
        causes = self.hold_causes()
        if causes:
            tracked = q if estimates is None else q - estimates[1]
            if self.hold.hold(tracked, t):
                self.get_logger().warning(f"holding: {', '.join(causes)}")
        elif self.hold.release(t):
            self.get_logger().info(f"back to the setpoints over {self.hold.recover_ns * 1e-9:g} s")
        live = self.latest_setpoint
        q_d, qd_d = self.hold.reference(
            t, None if live is None else live[1], None if live is None else live[2]
        )
        accel = np.zeros(N_JOINTS) if self.hold.holding else None
        tau = self.core.command(t, q, qd, q_d, qd_d, estimates, desired_acceleration=accel)
        self.last_estimates = estimates
        self.publish_command(t, tau)
        self.publish_diagnostics(t)

    def publish_command(self, t: int, tau: np.ndarray) -> None:
        self.pub_command(joint_state(t, effort=tau))
        self.last_command_ns = t
        self.pub_gains(joint_state(t, position=self.core.gain_scale, velocity=self.core.alpha))
        self.commands += 1

    def on_control_timer(self) -> None:
        """Real time, every control period: the watchdogs; without states, hold commands."""
        now = self.now_ns()
        self.setpoint_watch.check(now)
        stale = self.state_watch.check(now)
        if stale and self.last_state is not None and self.latest_setpoint is not None:
            self.hold_last_state(now)  # it was commanding: keep holding
            self.publish_diagnostics(now)
        else:
            self.publish_diagnostics(now, poll=True)

    def hold_last_state(self, now: int) -> None:
        """The law at the last state with its (tracked) position as the reference, zero
        velocity: the torque that holds the joint where it was last seen."""
        assert self.last_state is not None
        _, q, _ = self.last_state
        estimates = self.last_estimates
        tracked = q if estimates is None else q - estimates[1]
        if self.hold.hold(tracked, now):
            self.get_logger().warning(f"holding: {', '.join(self.hold_causes())}")
        zeros = np.zeros(N_JOINTS)
        tau = self.core.command(
            now, q, zeros, tracked, zeros, estimates, desired_acceleration=zeros
        )
        self.hold_commands += 1
        self.publish_command(now, tau)

    # --- intruders ------------------------------------------------------------------

    def intruders_present(self) -> bool:
        return self.intruders.intruded

    def on_watched(self, topic: str, seq: int | None) -> bool:
        """A message on a watched setpoint stream: True when the expected node sent it."""
        accepted = self.intruders.on_message(topic, seq, self.steady_ns(), self.publisher_query)
        if not accepted or self.intruders.intruded:
            self.check_intruders()
        return accepted

    def steady_ns(self) -> int:
        return round(self.wall_clock() * 1e9)

    def poll_intruders(self) -> None:
        """Steady timer: who publishes setpoints; hold while anyone unexpected does."""
        try:
            self.intruders.poll(self.publisher_query, self.steady_ns())
        except Exception as exc:  # the graph query failing (e.g. at shutdown) stops nothing
            self.get_logger().warning(f"intruder poll: {exc}", throttle_duration_sec=5.0)
            return
        self.check_intruders()

    def check_intruders(self) -> None:
        """Act on an episode's start or end, and on the graph naming the intruder."""
        named_before = self.intruders.named_wall_time
        if not self.intruders.update(self.steady_ns()):
            if self.intruders.intruded and self.intruders.named_wall_time != named_before:
                for line in self.intruders.describe(self.steady_ns()):
                    self.get_logger().error(line)
                self.publish_diagnostics(self.diagnostics_stamp(), event=True)
            return
        if self.intruders.intruded:
            for line in self.intruders.describe(self.steady_ns()):
                self.get_logger().error(f"{line}: its setpoints are ignored, holding")
            if self.is_lockstep:  # held anyway: the waiting states need no setpoint
                for t in sorted(self.states):
                    if t in self.states:
                        self.try_answer(t)
        else:
            self.get_logger().info("intruders gone: setpoints are used again")
            # Their messages may have moved the order check on; and buffered ones came in
            # while they published.
            self.gate_setpoint.last_ns = self.trusted_setpoint_ns
            if self.is_lockstep:
                self.setpoints.clear()
        self.publish_diagnostics(self.diagnostics_stamp(), event=True)

    # --- diagnostics ----------------------------------------------------------------

    def diagnostics_stamp(self) -> int:
        if not self.is_lockstep:
            return self.now_ns()
        if self.answered_ns is not None:
            return self.answered_ns
        return 0 if self.last_state is None else self.last_state[0]

    def status_now(self, t: int) -> int:
        """The time the time-dependent statuses are judged at: stamps in lock-step."""
        return t if self.is_lockstep else self.now_ns()

    def no_setpoint_yet(self, now: int) -> bool:
        """States came but no setpoint was ever delivered: lock-step holds (once it
        answered), real time does not command (after setpoint_timeout_s of states)."""
        if self.latest_setpoint is not None:
            return False
        if self.is_lockstep:
            return self.commands > 0
        first = self.first_state_ns
        return first is not None and now - first > self.setpoint_watch.timeout_ns

    def setpoints_level(self, now: int) -> int:
        if self.setpoint_watch.tripped or self.no_setpoint_yet(now):
            return STALE
        return OK

    def state_level(self) -> int:
        stale = self.lockstep_state_stale if self.is_lockstep else self.state_watch.tripped
        return STALE if stale else OK

    def levels(self, now: int) -> tuple[int, ...]:
        joints = tuple(WARN if s else OK for s in self.law.saturated)
        return (
            *joints,
            WARN if self.estimates_stale else OK,
            self.setpoints_level(now),
            self.state_level(),
            ERROR if self.intruders_present() else OK,
            WARN if self.link.faulty(now) else OK,
            WARN if any(g.dropped for g in self.gates) else OK,
        )

    def publish_diagnostics(self, t: int, *, event: bool = False, poll: bool = False) -> None:
        """On a change of level and every `diagnostics_every` commands (a command); on a
        change of level only (`event`: a wall-clock event; `poll`: the real-time timer,
        not before something happened)."""
        now = self.status_now(t)
        signature = self.levels(now)
        if poll:
            if signature == self.last_signature:
                return
            if self.last_signature is None and all(level == OK for level in signature):
                return
        elif event:
            if signature == self.last_signature:
                return
        elif signature == self.last_signature and self.commands % self.diagnostics_every != 1:
            return
        self.last_signature = signature
        array = DiagnosticArray()
        array.header.stamp = time_msg(t)
        array.status = self.statuses(now)
        self.pub_diag(array)

    def statuses(self, now: int) -> list[DiagnosticStatus]:
        out = []
        saturated = self.law.saturated
        for j, (name, sat) in enumerate(zip(JOINT_NAMES, saturated, strict=True)):
            values: dict[str, object] = {"controller": self.kind, "saturated": bool(sat)}
            if isinstance(self.law, AdaptiveFuzzyOflc):
                values["gain_scale"] = float(self.core.gain_scale[j])
            out.append(
                diagnostic_status(
                    f"controller: {name}",
                    name,
                    WARN if sat else OK,
                    "torque saturated" if sat else f"{self.kind} tracking",
                    values,
                )
            )
        stale = self.estimates_stale
        if self.uses_estimates:
            out.append(
                diagnostic_status(
                    "controller: estimates",
                    "controller",
                    WARN if stale else OK,
                    STALE_MESSAGE if stale else "observer estimates in use",
                    {
                        "controller": self.kind,
                        "estimate_timeout_s": self.estimate_timeout_s,
                        "fallback_steps": self.fallbacks,
                    },
                )
            )
        out.append(self.setpoints_status(now))
        out.append(self.state_status(now))
        out.append(self.intruders_status())
        out.append(
            diagnostic_status(
                "controller: master link",
                "controller",
                WARN if self.link.faulty(now) else OK,
                self.link.message(now),
                {**self.link.values(), "topic": contract.SLAVE_SETPOINT_JS.name},
            )
        )
        level, message, values = status_of_gates(self.gates)
        for gate in self.gates:
            values[f"dropped {gate.topic}"] = gate.dropped
        values["reordered_setpoints"] = self.reordered_setpoints
        out.append(diagnostic_status("controller: input", "controller", level, message, values))
        return out

    def setpoints_status(self, now: int) -> DiagnosticStatus:
        _, message, values = status_of_watchdog(self.setpoint_watch, now)
        level = self.setpoints_level(now)
        phase = self.hold.phase(now)
        if self.setpoint_watch.tripped:
            message += ": holding"
        elif level == STALE and self.is_lockstep:
            message = "no setpoint delivered yet: holding"
        elif level == STALE:
            message = "no setpoint delivered yet: no commands (the plant brakes)"
        elif self.latest_setpoint is None:
            message = "waiting for the first setpoint"
        elif phase == "recovering":
            message += f" (back from a hold over {self.hold.recover_ns * 1e-9:g} s)"
        values.update(
            {
                "topic": contract.SLAVE_SETPOINT_JS.name,
                "reference": phase,
                "holding_for": ", ".join(self.hold_causes()),
                "holds": self.hold.holds,
                "recover_s": self.hold.recover_ns * 1e-9,
                "lockstep_fallback_steps": self.setpoint_fallbacks,
            }
        )
        return diagnostic_status("controller: setpoints", "controller", level, message, values)

    def lockstep_state_message(self) -> str:
        return (
            f"no state for more than {self.lockstep_state_wait_s:g} s of wall time after "
            f"the command of {self.diagnostics_stamp() * 1e-9:.3f} s: /clock stands still "
            "(the plant or the bridge stopped?)"
        )

    def state_status(self, now: int) -> DiagnosticStatus:
        if self.is_lockstep:
            stale = self.lockstep_state_stale
            message = self.lockstep_state_message() if stale else "states arriving"
            values: dict[str, object] = {
                "lockstep_state_wait_s": self.lockstep_state_wait_s,
                "stale_episodes": self.state_stale_episodes,
            }
        else:
            _, message, values = status_of_watchdog(self.state_watch, now)
            if self.state_watch.tripped:
                message += ": holding the last measured position"
            values["hold_commands"] = self.hold_commands
        values["topic"] = contract.MEASURED_JS.name
        return diagnostic_status(
            "controller: state", "controller", self.state_level(), message, values
        )

    def intruders_status(self) -> DiagnosticStatus:
        monitor = self.intruders
        now = self.steady_ns()
        if monitor.intruded:
            message = "; ".join(monitor.describe(now)) + ": its setpoints are ignored, holding"
        else:
            message = (
                "only "
                + ", ".join(f"{'/'.join(w.expected)} on {t}" for t, w in monitor.watches.items())
                + " publishing setpoints"
            )
        values: dict[str, object] = {
            **monitor.values(now),
            "ignored_setpoints": self.ignored_setpoints,
        }
        return diagnostic_status(
            "controller: intruders",
            "controller",
            ERROR if monitor.intruded else OK,
            message,
            values,
        )


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
