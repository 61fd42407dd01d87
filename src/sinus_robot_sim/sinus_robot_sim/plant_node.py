"""The simulated slave: integrates eq. 3 and publishes what the robot's sensors see.

Lock-step (use_sim_time true): the plant owns /clock. It publishes step 0 when the
orchestration calls /slave/plant/start, and each later step only once the command stamped
for the current step has arrived on /slave/plant/servo_jf. Real-time: it steps on a wall
timer with the latest command, braking when commands stop.

Fail safe (the slave holds still when in doubt, and says why on /diagnostics):

- Every command passes an `InputGate` (four finite efforts within twice the nominal
  torque limit, stamp in order and near the plant's clock). A bad one is dropped,
  counted and never applied (`plant: input`). Lock-step: a bad message stamped with the
  step the plant waits on is that step's command, so the step is braked at once. The
  gate's order check never looks past the awaited step, so no message, however stamped,
  can make the plant refuse the real command for its step.
- Command watchdog (`plant: commands` STALE "no commands for N ms (limit L ms):
  braking", OK again by itself). Real time: brake while no good command came for
  `command_timeout_s` (and until the first one). Lock-step, from the first command on:
  when the command for the awaited step has not come `lockstep_command_wait_s` of WALL
  time after the state went out (a steady-clock timer), that step is braked, and the
  plant goes on braking one step per `lockstep_brake_period_s` of wall time (10 ms: a
  fifth of real time at 500 Hz), so /clock advances, the graph is not flooded, and a
  restarted controller catches up. A command for the current step is applied at once
  and ends it; any other good command (a late one, from a controller catching up) shows
  its sender alive: the braking stops and the plant waits for the current step's
  command again, as long as commands keep coming.
- Intruders: another node than the bridge publishing on /slave/plant/servo_jf, or than
  the controller on /slave/servo_jf. Seen two ways (safety.IntruderMonitor): by each
  message's publication sequence number, from the intruder's first delivered message on
  (the plant also listens to /slave/servo_jf, raw, for that alone; the bridge relays
  nothing from there while a second publisher is on it), and by the ROS graph, polled
  every `intruder_poll_s` of wall time, which names the node. A message of the
  intruder's on /slave/plant/servo_jf is refused, never applied. While an intruder
  publishes (and `intruder_clear_after_s` after its last message) every command is
  ignored and the plant brakes (lock-step: each awaited step is braked when its command
  arrives, so the pace stays; when the bridge holds the commands back, the command
  watchdog brakes as for a silent controller); `plant: commands`
  is ERROR naming the node (or saying discovery has not named it yet), with
  `detected_wall_time` and `named_wall_time` (time.time()).

/diagnostics: `plant: commands` and `plant: input`, at once on a change of level and
every `diagnostics_period_s` of the plant's time (stamped with it: in lock-step the stamp
of the last step taken, published before the next state). In a healthy lock-step run
everything the plant publishes is a function of the seed alone.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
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
from sinus_common.gates import InputGate, counts
from sinus_common.joints import N_JOINTS, ConfigError
from sinus_common.node import GraphNode, StartupError, run
from sinus_common.reading import MessageError, stamp_ns
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.kinematics import joint_frames, tip_pose
from sinus_robot_sim.ranges import input_range
from sinus_robot_sim.slave import (
    DEFAULT_ENCODER_NOISE_STD,
    DEFAULT_INITIAL_POSITION,
    DEFAULT_PERTURBATION,
    DEFAULT_SUBSTEPS,
    DEFAULT_TORQUE_NOISE_STD,
    default_plant_file,
    seeded_slave,
    step_period_ns,
)

#: The command streams that reach the plant and who alone may publish on them.
WATCHED_TOPICS = (contract.PLANT_SERVO_JF.name, contract.SERVO_JF.name)
COMMANDS_STATUS = "plant: commands"
INPUT_STATUS = "plant: input"


class PlantNode(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant", **kwargs)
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
            "Real-time mode: brake when no good command arrived for this long [s].",
            low=0.001,
            high=10.0,
        )
        # Lock-step results must not depend on machine load, so this wait is long: it
        # catches a controller or bridge that stopped, not one that is a little slow.
        self.lockstep_wait_s = self.declare(
            "lockstep_command_wait_s",
            2.0,
            "Lock-step: brake the step whose command has not arrived this long after its "
            "state was published, then go on braking one step per "
            "lockstep_brake_period_s until commands come back [s of wall time].",
            low=0.001,
            high=60.0,
        )
        # Slower than real time (a fifth at 500 Hz): a restarted controller must work
        # through the stream's transient-local history and catch up with the plant, which a
        # Python node on a loaded machine does not at 500 steps per second.
        self.brake_period_s = self.declare(
            "lockstep_brake_period_s",
            0.01,
            "Lock-step, commands silent: the wall time between two braked steps [s].",
            low=0.0001,
            high=10.0,
        )
        intruder_poll_s = self.declare(
            "intruder_poll_s",
            0.2,
            "Look for other publishers on /slave/plant/servo_jf and /slave/servo_jf this "
            "often [s of wall time].",
            low=0.01,
            high=60.0,
        )
        adopt_after_ns, clear_after_ns = self.declare_sender_timing("the command streams")
        self.diagnostics_period_s = self.declare(
            "diagnostics_period_s",
            1.0,
            "Publish /diagnostics at least this often [s of the plant's time] (and at once "
            "on a change of level).",
            low=0.001,
            high=3600.0,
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
        # The motor torque applied in the last step (zero when braked): what the joint
        # torque sensor measures. Real time: `command` is the latest good command.
        self.tau = np.zeros(N_JOINTS)
        self.command = np.zeros(N_JOINTS)
        self.got_command = False
        self.started = False
        self.done = False

        # Fail safe. The clocks and the graph query are attributes, so tests can replace
        # them: wall_clock (steady, s) paces lock-step braking, intruder_clock (s since
        # the epoch) dates detections, clock_ns is the node's clock in real time.
        self.wall_clock: Callable[[], float] = time.monotonic
        self.intruder_clock: Callable[[], float] = time.time
        self.clock_ns: Callable[[], int] = lambda: self.get_clock().now().nanoseconds
        self.publisher_query: safety.PublisherQuery = safety.publisher_names(self)
        self.gate = InputGate(
            contract.PLANT_SERVO_JF.name,
            ("effort",),
            input_range(nominal),
        )
        timeout_s = self.lockstep_wait_s if self.lockstep() else self.command_timeout_s
        self.watchdog = safety.Watchdog("commands", round(timeout_s * 1e9))
        self.intruders = safety.IntruderMonitor(
            {topic: contract.EXPECTED_PUBLISHERS[topic] for topic in WATCHED_TOPICS},
            adopt_after_ns=adopt_after_ns,
            clear_after_ns=clear_after_ns,
            epoch=lambda: self.intruder_clock(),
        )
        self.pacing = False  # lock-step: braking one step per lockstep_brake_period_s
        self.braked_steps = 0
        self.ignored_commands = 0  # good commands ignored while an intruder publishes
        self.diag_period_ns = round(self.diagnostics_period_s * 1e9)
        self.next_diagnostics_ns = 0
        self.last_diagnostics_key: tuple[object, ...] | None = None

        self.pub_js = self.counted_publisher(contract.PLANT_MEASURED_JS, JointState)
        self.pub_cp = self.counted_publisher(contract.PLANT_MEASURED_CP, PoseStamped)
        self.pub_backbone = self.counted_publisher(contract.PLANT_BACKBONE, MarkerArray)
        self.pub_diag = self.counted_publisher(contract.DIAGNOSTICS, DiagnosticArray)
        self.create_subscription(
            JointState,
            contract.PLANT_SERVO_JF.name,
            lambda msg, info: self.on_command(msg, safety.sequence_number(info)),
            contract.PLANT_SERVO_JF.qos,
        )
        # The controller's stream, as it reaches the bridge: only who sends it matters here.
        self.create_subscription(
            JointState,
            contract.SERVO_JF.name,
            lambda _raw, info: self.on_watched(
                contract.SERVO_JF.name, safety.sequence_number(info)
            ),
            contract.SERVO_JF.qos,
            raw=True,
        )
        self.create_service(Trigger, contract.PLANT_START_SERVICE, self.on_start)
        # Wall-clock timers: /clock stands still while the plant waits for a command.
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(intruder_poll_s), self.poll_intruders, clock=steady)
        if self.lockstep():
            self.pub_clock = self.counted_publisher(contract.CLOCK, Clock)
            self.create_timer(
                min(0.05, max(0.001, self.lockstep_wait_s / 10.0)),
                self.check_commands,
                clock=steady,
            )
            self.pace_timer = self.create_timer(
                self.brake_period_s, self.on_pace, clock=steady, autostart=False
            )
        else:
            self.timer = self.create_timer(self.dt_ns * 1e-9, self.on_timer, autostart=False)
        self.get_logger().info(
            f"plant ready: {'lock-step' if self.lockstep() else 'real-time'} at "
            f"{rate_hz:g} Hz, seed {seed}, parameters {path}"
        )

    @property
    def t_ns(self) -> int:
        return self.step_index * self.dt_ns

    def wall_ns(self) -> int:
        return round(self.wall_clock() * 1e9)

    @property
    def intruded(self) -> bool:
        return self.intruders.intruded

    def on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.started:
            self.started = True
            if self.lockstep():
                # The watchdog is armed by the first command, not here: how long the ring
                # takes to carry step 0 round depends on discovery and load (seconds on a
                # loaded machine), and a brake there would change a healthy run. Before
                # the first command the slave has not moved, and lock-step time stands
                # still until it comes.
                self.publish_state()
                self.update_diagnostics()
            else:
                self.watchdog.feed(self.clock_ns())
                self.timer.reset()
                self.update_diagnostics(self.clock_ns())
        response.success = True
        response.message = f"stepping from t={self.t_ns * 1e-9:.3f} s"
        return response

    # --- commands -------------------------------------------------------------------------

    def on_command(self, msg: JointState, seq: int | None = None) -> None:
        """A message on /slave/plant/servo_jf with its publication sequence number."""
        topic = contract.PLANT_SERVO_JF.name
        if not self.on_watched(topic, seq):
            return  # an intruder's: never applied, nor checked against the gate's order
        lockstep = self.lockstep()
        stamp = self._readable_stamp(msg)
        now_ns: int | None
        if lockstep:
            # Step k waits for the command stamped k: the order check starts after the
            # step before it, whatever was accepted so far (a message stamped ahead, sent
            # by an intruder or a broken node, must not make the real command look old).
            before = self.t_ns - self.dt_ns
            if self.gate.last_ns is not None and self.gate.last_ns > before:
                self.gate.last_ns = before if before >= 0 else None
            # A command stamped before the awaited step is never applied, so its age does
            # not matter: a controller catching up after braking (or a restart) is late,
            # not wrong. Stamps from the awaited step on are checked against the clock.
            now_ns = self.t_ns if stamp is None or stamp >= self.t_ns else None
        else:
            now_ns = self.clock_ns()
        try:
            t, values = self.gate.accept(msg, now_ns)
        except MessageError as exc:
            self.dropped[topic] += 1
            self.get_logger().warning(f"{exc}: dropped", throttle_duration_sec=1.0)
            if lockstep and self.stepping() and stamp == self.t_ns:
                self.advance(None)  # the command for this step is bad: brake it
            else:
                self.update_diagnostics(None if lockstep else now_ns)
            return
        tau = values["effort"]
        if not lockstep:
            if self.intruded:
                self.ignored_commands += 1
                return
            self.command = tau
            self.got_command = True
            if self.watchdog.feed(self.clock_ns()):
                self.get_logger().info("commands are back")
            return
        if not self.stepping():
            return
        if t != self.t_ns:
            # Not the command for the step the plant waits on. A late one still shows its
            # sender alive (catching up): stop braking and wait for the current step's as
            # long as commands keep coming; lock-step time stands still meanwhile.
            if not self.intruded:
                self.stop_pacing()
                if self.watchdog.feed(self.wall_ns()):
                    self.get_logger().info("commands are back (late): waiting for the current step")
                    self.update_diagnostics()
            return
        if self.intruded:
            self.ignored_commands += 1
            self.advance(None)
        else:
            self.advance(tau)

    @staticmethod
    def _readable_stamp(msg: Any) -> int | None:
        try:
            return stamp_ns(msg.header.stamp)
        except (AttributeError, TypeError, ValueError, OverflowError):
            return None

    def stepping(self) -> bool:
        """Lock-step: the plant waits for a command (started and not done)."""
        return self.started and not self.done

    def advance(self, tau: np.ndarray | None, *, paced: bool = False) -> None:
        """Lock-step: one step under `tau`, or braked (None); then publish the next state.

        `paced`: a braking step of the wall-clock pace (commands silent), which does not
        restart the wait for a command.
        """
        if tau is None:
            self.plant.step(np.zeros(N_JOINTS), self.dt_ns * 1e-9, brake=True)
            self.tau = np.zeros(N_JOINTS)
            self.braked_steps += 1
        else:
            self.plant.step(tau, self.dt_ns * 1e-9)
            self.tau = tau
        self.step_index += 1
        if self.duration_s > 0.0 and self.t_ns >= round(self.duration_s * 1e9):
            self.done = True
        if not paced or self.done:
            self.stop_pacing()
        if not paced and self.watchdog.feed(self.wall_ns()):
            self.get_logger().info("commands are back")  # the wait restarts from here
        # The statuses of the step just taken go out before the next state, so nothing
        # another node stamps earlier can follow them on /diagnostics.
        self.update_diagnostics()
        self.publish_state()

    def check_commands(self) -> None:
        """Lock-step, steady-clock timer: brake a step whose command is overdue."""
        if not self.stepping() or self.pacing:
            return
        if self.watchdog.check(self.wall_ns()):
            self.get_logger().warning(
                f"{self.watchdog.message(self.wall_ns())}: braking", throttle_duration_sec=1.0
            )
            self.pacing = True
            self.pace_timer.reset()
            self.advance(None, paced=True)

    def on_pace(self) -> None:
        """Lock-step, one period of wall time while commands are silent: brake a step."""
        if not self.pacing or not self.stepping():
            self.stop_pacing()
            return
        self.advance(None, paced=True)

    def stop_pacing(self) -> None:
        if self.pacing:
            self.pacing = False
            self.pace_timer.cancel()

    def on_timer(self) -> None:
        """Real time: one step with the latest command, braked without a fresh one."""
        now_ns = self.clock_ns()
        stale = self.watchdog.check(now_ns) or not self.got_command
        if stale or self.intruded:
            self.plant.step(np.zeros(N_JOINTS), self.dt_ns * 1e-9, brake=True)
            self.tau = np.zeros(N_JOINTS)
            self.braked_steps += 1
        else:
            self.plant.step(self.command, self.dt_ns * 1e-9)
            self.tau = self.command
        self.step_index += 1
        self.publish_state(now_ns)
        self.update_diagnostics(now_ns)

    # --- intruders ------------------------------------------------------------------------

    def on_watched(self, topic: str, seq: int | None) -> bool:
        """A message on a watched command stream: True when the expected node sent it."""
        accepted = self.intruders.on_message(topic, seq, self.wall_ns(), self.publisher_query)
        if not accepted or self.intruded:
            self.check_intruders()
        return accepted

    def poll_intruders(self) -> None:
        """Steady-clock timer: who else publishes on the command streams?"""
        self.intruders.poll(self.publisher_query, self.wall_ns())
        self.check_intruders()

    def check_intruders(self) -> None:
        """Act on an episode's start or end, and on the graph naming the intruder."""
        named_before = self.intruders.named_wall_time
        if not self.intruders.update(self.wall_ns()):
            if self.intruded and self.intruders.named_wall_time != named_before:
                self.get_logger().error("; ".join(self.intruders.describe(self.wall_ns())))
                self.update_diagnostics(None if self.lockstep() else self.clock_ns())
            return
        if self.intruded:
            self.got_command = False  # real time: afterwards, only a fresh command moves
            for line in self.intruders.describe(self.wall_ns()):
                self.get_logger().error(f"{line}: ignoring all commands, braking")
        else:
            self.get_logger().warning("intruders gone: commands accepted again")
        self.update_diagnostics(None if self.lockstep() else self.clock_ns())

    # --- state and diagnostics ------------------------------------------------------------

    def publish_state(self, t_ns: int | None = None) -> None:
        t = self.t_ns if t_ns is None else t_ns
        if self.lockstep():
            self.pub_clock(Clock(clock=time_msg(t)))
        q, qd = self.plant.q, self.plant.qd
        q_meas, qd_meas, torque_meas = self.noise.measure(q, qd, self.tau)
        self.pub_js(joint_state(t, q_meas, qd_meas, torque_meas))
        self.pub_cp(pose_stamped(t, tip_pose(q), contract.BASE_FRAME))
        if self.step_index % self.backbone_every == 0:
            self.pub_backbone(backbone_markers(t, joint_frames(q), contract.BASE_FRAME))

    def commands_level(self) -> int:
        if self.intruded:
            return safety.ERROR
        return safety.STALE if self.watchdog.tripped else safety.OK

    def commands_status(self, now_ns: int) -> tuple[int, str, dict[str, object]]:
        """`plant: commands`: ERROR (intruder) before STALE (silence) before OK. Its
        values depend on the wall clock only when it is not OK, so a healthy lock-step
        run publishes the same statuses every time."""
        wall_ns = self.wall_ns()
        values: dict[str, object] = {
            "mode": "lockstep" if self.lockstep() else "realtime",
            "timeout_ms": self.watchdog.timeout_ns * 1e-6,
            "trips": self.watchdog.trips,
            "braked_steps": self.braked_steps,
            "ignored_commands": self.ignored_commands,
            **self.intruders.values(wall_ns),
        }
        if self.intruded:
            text = "; ".join(self.intruders.describe(wall_ns))
            return safety.ERROR, f"{text}: commands ignored, braking", values
        if self.watchdog.tripped:
            _, text, watchdog_values = safety.status_of_watchdog(self.watchdog, now_ns)
            values.update(watchdog_values)
            return safety.STALE, f"{text}: braking", values
        return safety.OK, "applying commands", values

    def update_diagnostics(self, t_ns: int | None = None) -> None:
        """Publish the statuses on a change of level, or when the period is due, stamped
        with the plant's time: lock-step, the stamp of the last step taken (0 before the
        first), which every other node has reached already, so /diagnostics stays in
        stamp order; real time passes the node's clock as t_ns."""
        if not self.started:
            return
        t = max(0, self.t_ns - self.dt_ns) if t_ns is None else t_ns
        key = (
            self.commands_level(),
            safety.WARN if self.gate.dropped else safety.OK,
            tuple(self.intruders.names()),
        )
        if key == self.last_diagnostics_key and t < self.next_diagnostics_ns:
            return
        self.last_diagnostics_key = key
        self.next_diagnostics_ns = t + self.diag_period_ns
        silence_now = self.wall_ns() if self.lockstep() else t
        array = DiagnosticArray()
        array.header.stamp = time_msg(t)
        for name, (level, message, values) in (
            (COMMANDS_STATUS, self.commands_status(silence_now)),
            (INPUT_STATUS, safety.status_of_gates([self.gate])),
        ):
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
            data.update(
                {
                    "rejected": {self.gate.topic: counts([self.gate])},
                    "braked_steps": self.braked_steps,
                    "ignored_commands": self.ignored_commands,
                    "watchdog_trips": self.watchdog.trips,
                    "intruders_seen": [
                        n for w in self.intruders.watches.values() for n in w.history
                    ],
                    "intruder_messages_refused": sum(
                        g.foreign for g in self.intruders.guards.values()
                    ),
                }
            )
            path.write_text(json.dumps(data, indent=2, sort_keys=True))
        except (OSError, ValueError) as exc:
            print(f"error: cannot add the safety counts to {path}: {exc}", flush=True)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(PlantNode, args))


if __name__ == "__main__":
    main()
