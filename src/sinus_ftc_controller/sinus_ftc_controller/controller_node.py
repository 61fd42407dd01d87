"""The slave's controller: answers each measured state with one /slave/servo_jf.

Laws (parameter `controller`): "flc" (eq. 33), "oflc" (eq. 34) and "adaptive" (eqs.
35-36), the last two fed with the diagnosis node's estimates (/fdi/state_estimate,
/fdi/sensor_fault_estimate). Setpoints come from /slave/setpoint_js (the bridge's relay
of /master/setpoint_js, heard raw only for who sends it). Each command comes with
/ftc/gains: position = the PID gains' factor, velocity (adaptive) = alpha_online.

The node feeds messages and clocks to the pure pieces (`parts.build_parts`) and publishes
what they decide: `params` (the parameters), `inputs` (a gate per subscription),
`pairing` (lock-step pairing and its wall-clock deadlines, on a steady timer since /clock
stands still while the plant waits), `supervisor` (why it holds, what the law tracks,
the fallback without estimates), `controller_core` (the command), `status`
(/diagnostics); intruders on the setpoint streams (safety.IntruderMonitor) make it hold.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import diagnostic_status, joint_state, time_msg
from sinus_common.gates import InputGate
from sinus_common.joints import ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.plugins import declare_parameters
from sinus_common.reading import MessageError
from sinus_common.safety import publisher_names, sequence_number
from sinus_common.timing import LoopTiming
from sinus_ftc_controller.pairing import ACTUATOR, ENCODER, Estimates, Pair
from sinus_ftc_controller.params import ControllerConfig
from sinus_ftc_controller.parts import build_parts
from sinus_ftc_controller.plugins import is_builtin, law_plugin
from sinus_ftc_controller.status import STALE_MESSAGE
from sinus_ftc_controller.supervisor import LawInputs
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file

#: Real time only: how soon states are answered (sinus_common.timing).
TIMING_STATUS = "controller: timing"


class ControllerNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        self.config = cfg = self.declare_struct(ControllerConfig)
        adopt_after_ns, clear_after_ns = self.declare_sender_timing()
        self.uses_estimates = cfg.uses_estimates
        self.is_lockstep = self.lockstep()
        try:
            # A plug-in law's own parameters: declared as <name>.<parameter>.
            law_params = None
            if not is_builtin(cfg.controller):
                plugin = law_plugin(cfg.controller)
                law_params = declare_parameters(self.declare, plugin, self.get_name())
            parts = build_parts(
                cfg,
                load_plant_params(cfg.params_file or default_plant_file()),
                lockstep=self.is_lockstep,
                adopt_after_ns=adopt_after_ns,
                clear_after_ns=clear_after_ns,
                epoch=lambda: self.wall_time(),
                law_params=law_params,
            )
        except (ConfigError, OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.core, self.supervisor, self.pairer = parts.core, parts.supervisor, parts.pairer
        self.latest, self.intruders, self.gates = parts.latest, parts.intruders, parts.gates
        self.status, self.schedule = parts.status, parts.schedule
        # The newest setpoint stamp accepted while no intruder published: where the order
        # check restarts once an intruder is gone.
        self.trusted_setpoint_ns: int | None = None
        # Clocks and the graph query, replaceable in tests: the steady clock (s), the
        # wall clock (s since the epoch, for detected_wall_time), the node's clock (ns).
        self.wall_clock: Callable[[], float] = time.monotonic
        self.wall_time: Callable[[], float] = time.time
        self.now_ns: Callable[[], int] = self._node_clock_ns
        self.publisher_query = publisher_names(self)
        # Real time: how soon each state is answered (`controller: timing`): the command
        # published within one period of the state's sample time, or late.
        self.timing = None if self.is_lockstep else LoopTiming(parts.period_ns)
        self.next_diagnostics_ns = 0
        self._wire(parts.period_ns)

    def _wire(self, period_ns: int) -> None:
        """Publishers, subscriptions and timers."""
        self.pub_command = self.counted_publisher(contract.SERVO_JF, JointState)
        self.pub_gains = self.counted_publisher(contract.FTC_GAINS, JointState)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.subscribe(contract.MEASURED_JS, self.on_state)
        self.subscribe(
            contract.SLAVE_SETPOINT_JS,
            lambda msg, info: self.on_setpoint(msg, sequence_number(info)),
        )
        # The master's stream, as it reaches the bridge: only who sends it matters here.
        master = contract.MASTER_SETPOINT_JS.name
        self.subscribe(
            contract.MASTER_SETPOINT_JS,
            lambda _raw, info: self.on_watched(master, sequence_number(info)),
            raw=True,
        )
        if self.uses_estimates:
            self.subscribe(contract.FDI_STATE_ESTIMATE, self.on_state_estimate)
            self.subscribe(contract.FDI_SENSOR_FAULT_ESTIMATE, self.on_sensor_fault_estimate)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.is_lockstep:
            # /clock stands still while the plant waits for this node's command, so
            # the deadlines run on the steady (wall) clock, not on the node's clock.
            period_s = min(0.01, max(0.001, min(self.pairer.waits()) / 5.0))
            self.create_timer(period_s, self.check_deadline, clock=steady)
        else:
            self.create_timer(period_ns * 1e-9, self.on_control_timer)
        self.create_timer(self.config.intruder_poll_s, self.poll_intruders, clock=steady)

    def subscribe(self, topic: contract.Topic, callback: Any, *, raw: bool = False) -> None:
        qos = topic.input_qos(self.is_lockstep)
        self.subscribe_input(JointState, topic.name, callback, qos, raw=raw)

    def _node_clock_ns(self) -> int:
        return self.node_clock_ns()

    def accept(self, gate: InputGate, msg: JointState) -> tuple[int, dict[str, np.ndarray]] | None:
        """The gate's (stamp, channels), or None for a bad message (dropped, logged)."""
        try:
            return gate.accept(msg, self.now_ns())
        except MessageError as exc:
            self.dropped[gate.topic] += 1
            self.log_throttled("input", "warning", str(exc))
            return None

    def intruders_present(self) -> bool:
        return self.intruders.intruded

    def hold_causes(self) -> list[str]:
        return self.supervisor.causes(self.intruders_present())

    # --- subscriptions -------------------------------------------------------------

    def on_state(self, msg: JointState) -> None:
        accepted = self.accept(self.gates.state, msg)
        if accepted is None:
            return
        t, channels = accepted
        q, qd = channels["position"], channels["velocity"]
        if self.is_lockstep:
            self.supervisor.lockstep_state(t, q, qd)
            if self.pairer.state_came():
                self.get_logger().info("states arriving again")
            self.answer_pairs(
                self.pairer.add_state(t, q, qd, self.wall_clock(), self.intruders_present())
            )
            return
        now = self.now_ns()
        if self.timing is not None:
            self.timing.step(now, t)
        if self.supervisor.state(t, q, qd, now):
            self.get_logger().info("states arriving again")
        if self.supervisor.latest_setpoint is None:
            return  # nothing to track yet: no command (the plant brakes)
        self.answer(t, q, qd, self.latest.at(t) if self.uses_estimates else None)

    def on_setpoint(self, msg: JointState, seq: int | None = None) -> None:
        """A message on /slave/setpoint_js with its publication sequence number."""
        topic = contract.SLAVE_SETPOINT_JS.name
        if not self.on_watched(topic, seq):
            return  # an intruder's: never used, nor checked against the gate's order
        if not self.is_lockstep and self.gates.overtaken(msg):
            # A jittered link reorders: a link symptom (controller: master link), not bad
            # input; the older setpoint is not used.
            self.dropped[topic] += 1
            self.supervisor.reordered(self.now_ns())
            return
        accepted = self.accept(self.gates.setpoint, msg)
        if accepted is None:
            return
        t, channels = accepted
        intruded = self.intruders_present()
        if not intruded:
            self.trusted_setpoint_ns = t
        q_d, qd_d = channels.get("position"), channels.get("velocity")
        if self.is_lockstep:
            self.answer_pairs(self.pairer.add_setpoint(t, q_d, qd_d, self.wall_clock(), intruded))
        elif q_d is not None and qd_d is not None:  # else the lock-step marker: nothing new
            self.supervisor.setpoint(t, q_d, qd_d, self.now_ns(), intruded)

    def on_state_estimate(self, msg: JointState) -> None:
        self.take_estimate(msg, self.gates.actuator, "effort", ACTUATOR)

    def on_sensor_fault_estimate(self, msg: JointState) -> None:
        self.take_estimate(msg, self.gates.encoder, "position", ENCODER)

    def take_estimate(self, msg: JointState, gate: InputGate, channel: str, which: str) -> None:
        accepted = self.accept(gate, msg)
        if accepted is None:
            return
        t, value = accepted[0], accepted[1][channel]
        self.latest.take(which, t, value)
        if self.is_lockstep:
            now_s, intruded = self.wall_clock(), self.intruders_present()
            self.answer_pairs(self.pairer.add_estimate(which, t, value, now_s, intruded))

    def check_deadline(self) -> None:
        """Lock-step, steady-clock timer: answer a stamp whose setpoint message or
        estimates are overdue; report a state that does not come."""
        found = self.pairer.check(self.wall_clock(), self.intruders_present())
        if found.missing_setpoint_ns is not None:
            self.get_logger().warning(
                f"no setpoint message for stamp {found.missing_setpoint_ns * 1e-9:.6f} s "
                f"within {self.pairer.setpoint_wait_s:g} s: taken as nothing delivered",
                throttle_duration_sec=1.0,
            )
        self.answer_pairs(found.pairs)
        if found.state_went_stale:
            self.get_logger().warning(self.status.lockstep_state_message())
            self.publish_diagnostics(self.diagnostics_stamp(), event=True)

    def on_control_timer(self) -> None:
        """Real time, every control period: the watchdogs; without states, hold commands."""
        now = self.now_ns()
        if self.supervisor.tick(now):  # it was commanding: keep holding
            self.command(self.supervisor.hold_last_state(now, self.intruders_present()))
            self.publish_diagnostics(now)
        else:
            self.publish_diagnostics(now, poll=True)

    # --- commands -------------------------------------------------------------------

    def answer_pairs(self, pairs: list[Pair]) -> None:
        for pair in pairs:
            self.supervisor.lockstep_setpoint(pair)
            self.answer(pair.stamp_ns, pair.q, pair.qd, pair.estimates)

    def answer(self, t: int, q: np.ndarray, qd: np.ndarray, estimates: Estimates | None) -> None:
        inputs = self.supervisor.answer(t, q, qd, estimates, self.intruders_present())
        if inputs is not None:
            self.command(inputs)
            self.publish_diagnostics(t)

    def command(self, step: LawInputs) -> None:
        """Log what changed, compute and publish the command and the gains of `step`."""
        log = self.get_logger()
        if step.fell_back:
            self.log_throttled("fallback", "warning", STALE_MESSAGE)
        if step.hold_began is not None:
            log.warning(f"holding: {', '.join(step.hold_began)}")
        elif step.released:
            recover_s = self.supervisor.hold.recover_ns * 1e-9
            log.info(f"back to the setpoints over {recover_s:g} s")
        failed_before = self.core.law_failure
        t, tau = step.stamp_ns, step.command(self.core)
        if self.core.law_failure != failed_before:
            log.error(f"{self.core.law_failure}; the FLC on the measurement from now on")
        self.pub_command(joint_state(t, effort=tau))
        if self.timing is not None:
            self.timing.answer(t, self.now_ns())
        self.pub_gains(joint_state(t, position=self.core.gain_scale, velocity=self.core.alpha))

    # --- intruders ------------------------------------------------------------------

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
            self.log_throttled("poll", "warning", f"intruder poll: {exc}", 5.0)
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
                self.answer_pairs(self.pairer.retry(self.wall_clock(), True))
        else:
            self.get_logger().info("intruders gone: setpoints are used again")
            # Their messages may have moved the order check on; and buffered ones came in
            # while they published.
            self.gates.setpoint.last_ns = self.trusted_setpoint_ns
            if self.is_lockstep:
                self.pairer.forget_setpoints()
        self.publish_diagnostics(self.diagnostics_stamp(), event=True)

    # --- diagnostics ----------------------------------------------------------------

    def diagnostics_stamp(self) -> int:
        return self.status.lockstep_stamp() if self.is_lockstep else self.now_ns()

    def publish_diagnostics(self, t: int, *, event: bool = False, poll: bool = False) -> None:
        """See status.DiagnosticsSchedule; statuses judged at the stamp t in lock-step,
        at the node clock in real time."""
        now = t if self.is_lockstep else self.now_ns()
        if not self.is_lockstep and not event and now < self.next_diagnostics_ns:
            # Real time: at most one /diagnostics every realtime_diagnostics_gap_s (a
            # change waits that long at most: the next call publishes it). A lagging loop
            # flips levels every few periods, and each array costs more than a step.
            return
        levels = self.status.levels(now)
        if self.timing is not None:
            levels = (*levels, self.timing.level())
        if not self.schedule.due(levels, self.supervisor.commands, event=event, poll=poll):
            return
        array = DiagnosticArray()
        array.header.stamp = time_msg(t)
        steady = self.steady_ns()
        array.status = [
            diagnostic_status(name, hardware_id, *status)
            for name, hardware_id, status in self.status.statuses(now, steady)
        ]
        if self.timing is not None:
            array.status.append(
                diagnostic_status(TIMING_STATUS, "controller", *self.timing.status())
            )
        self.pub_diag(array)
        self.next_diagnostics_ns = now + round(self.config.realtime_diagnostics_gap_s * 1e9)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
