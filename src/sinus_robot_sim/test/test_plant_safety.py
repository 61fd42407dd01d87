"""The plant node fails safe: the command gate, the command watchdog, intruders, and what
it says on /diagnostics.

Most tests call the node's callbacks directly, with its publishers replaced by lists and
its clocks and graph query by fakes (exact, no DDS timing); the node's plant is compared
with a twin built from the same seed (`seeded_slave`), stepped by hand. Two tests spin the
node with rclpy in a domain of its own: a real second publisher is found by the node's own
graph query, and the lock-step brake pace runs on the real steady-clock timers.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
import rclpy
from numpy.testing import assert_array_equal
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.params import fields
from sinus_common.reading import stamp_ns
from sinus_common.testing import build_node, capture
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.params import PlantConfig
from sinus_robot_sim.plant_node import PlantNode
from sinus_robot_sim.slave import default_plant_path, seeded_slave
from sinus_robot_sim.stepper import COMMANDS_STATUS, INPUT_STATUS

DT_NS = 2_000_000  # 500 Hz
DT = DT_NS * 1e-9
SEED = 3
TAU = np.array([0.004, -0.001, 0.0015, 0.0005])
TAU2 = np.array([-0.002, 0.0005, 0.001, -0.0003])
NAN = np.array([0.0, math.nan, 0.0, 0.0])
OK, WARN, ERROR, STALE = 0, 1, 2, 3
HEALTHY = {
    contract.PLANT_SERVO_JF.name: ["/bridge"],
    contract.SERVO_JF.name: ["/controller"],
}


class Twin:
    """The slave the node should be simulating, stepped by hand (same seed)."""

    def __init__(self) -> None:
        self.plant, self.noise = seeded_slave(load_plant_params(default_plant_path()), SEED)

    def step(self, tau: np.ndarray | None) -> None:
        if tau is None:
            self.plant.step(np.zeros(4), DT, brake=True)
        else:
            self.plant.step(tau, DT)


class Captured:
    """A plant node whose publishers append to lists; fake clocks and graph."""

    def __init__(self, context: Any, *, fake_clocks: bool = True, **params: Any) -> None:
        params.setdefault("use_sim_time", True)  # lock-step unless a test says otherwise
        params.setdefault("seed", SEED)
        self.node = build_node(PlantNode, context, **params)
        self.core = self.node.core
        self.lockstep = bool(params["use_sim_time"])
        self.states: list[JointState] = []
        self.clock: list[Any] = []
        self.diagnostics: list[Any] = []
        self.order: list[tuple[str, int]] = []  # (topic, stamp) in publishing order
        sinks = [("pub_js", self.states), ("pub_diag", self.diagnostics)]
        if self.lockstep:
            sinks.append(("pub_clock", self.clock))
        for attr, sink in sinks:
            setattr(self.node, attr, self._sink(attr, sink))
        capture(self.node, pub_cp=[], pub_backbone=[])
        if fake_clocks:
            self.wall = 100.0  # steady clock [s]
            self.epoch = 1_700_000_000.0  # time.time() [s]
            self.now_ns = 5_000_000_000  # real time: the node's clock [ns]
            self.graph = {k: list(v) for k, v in HEALTHY.items()}
            self.node.wall_clock = lambda: self.wall
            self.node.intruder_clock = lambda: self.epoch
            self.node.clock_ns = lambda: self.now_ns
            self.node.publisher_query = lambda topic: list(self.graph.get(topic, []))

    def _sink(self, name: str, sink: list[Any]) -> Any:
        def publish(msg: Any) -> None:
            sink.append(msg)
            self.order.append(
                (name, stamp_ns(msg.clock if name == "pub_clock" else msg.header.stamp))
            )

        return publish

    def start(self) -> None:
        response = self.node.on_start(Trigger.Request(), Trigger.Response())
        assert response.success

    def command(self, k: int, tau: np.ndarray = TAU) -> None:
        self.node.on_command(joint_state(k * DT_NS, effort=tau))

    def tick(self, after_ns: int) -> None:
        """Real time: the step timer fires `after_ns` later on the node's clock."""
        self.now_ns += after_ns
        self.node.on_timer()

    def now_command(self, tau: np.ndarray) -> None:
        """Real time: a command stamped with the node's clock."""
        self.node.on_command(joint_state(self.now_ns, effort=tau))

    def status(self, name: str, index: int = -1) -> tuple[int, str, dict[str, str]]:
        status = next(s for s in self.diagnostics[index].status if s.name == name)
        return status.level[0], status.message, {kv.key: kv.value for kv in status.values}

    def close(self) -> None:
        self.node.destroy_node()


def started(context: Any, first: np.ndarray | None = None, **params: Any) -> tuple[Captured, Twin]:
    """A started plant node and its twin; with `first`, both took step 0 under it."""
    cap = Captured(context, **params)
    twin = Twin()
    cap.start()
    if first is not None:
        cap.command(0, first)
        twin.step(first)
    return cap, twin


def test_the_safety_parameters_are_declared_with_ranges(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)
    expected = {
        "command_timeout_s": (0.030, 0.001, 10.0),
        "lockstep_command_wait_s": (2.0, 0.001, 60.0),
        "intruder_poll_s": (0.2, 0.01, 60.0),
        "intruder_adopt_after_s": (0.25, 0.001, 60.0),
        "intruder_clear_after_s": (0.5, 0.001, 60.0),
        "diagnostics_period_s": (1.0, 0.001, 3600.0),
    }
    for name, (default, low, high) in expected.items():
        assert cap.node.get_parameter(name).value == pytest.approx(default), name
        descriptor = cap.node.describe_parameter(name)
        assert descriptor.description, name
        (span,) = descriptor.floating_point_range
        assert (span.from_value, span.to_value) == (low, high), name
    cap.close()


def test_every_plant_config_field_is_a_parameter_with_its_default(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context, use_sim_time=False, seed=0)
    for name, default, info in fields(PlantConfig):
        value = cap.node.get_parameter(name).value
        assert (tuple(value) if isinstance(default, tuple) else value) == default, name
        descriptor = cap.node.describe_parameter(name)
        assert descriptor.description == info.description and descriptor.read_only, name
    assert cap.node.config == PlantConfig()
    cap.close()


def test_a_healthy_lockstep_loop_is_the_plant_core_bit_for_bit(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context, diagnostics_period_s=0.01)
    twin = Twin()
    cap.start()
    torques = [TAU * (1 + 0.1 * k) * (-1) ** k for k in range(12)]
    for k, tau in enumerate(torques):
        cap.command(k, tau)
    expected = []
    applied = np.zeros(4)
    for k in range(len(torques) + 1):
        q, qd, effort = twin.noise.measure(twin.plant.q, twin.plant.qd, applied)
        expected.append((k * DT_NS, q, qd, effort))
        if k < len(torques):
            twin.step(torques[k])
            applied = torques[k]
    assert len(cap.states) == len(expected)
    for msg, (t, q, qd, effort) in zip(cap.states, expected, strict=True):
        assert stamp_ns(msg.header.stamp) == t
        assert_array_equal(msg.position, q)
        assert_array_equal(msg.velocity, qd)
        assert_array_equal(msg.effort, effort)
    assert [stamp_ns(c.clock) for c in cap.clock] == [k * DT_NS for k in range(13)]
    # at start, then every 10 ms (5 steps) of the plant's time, stamped with the step
    # taken; all OK, nothing braked
    assert [stamp_ns(d.header.stamp) for d in cap.diagnostics] == [0, 10_000_000, 20_000_000]
    for i in range(3):
        level, message, values = cap.status(COMMANDS_STATUS, i)
        assert (level, message) == (OK, "applying commands")
        assert values["braked_steps"] == "0" and "silence_ms" not in values
        assert cap.status(INPUT_STATUS, i)[0] == OK
    assert cap.status(INPUT_STATUS)[2]["accepted"] == "11"  # commands 0..10
    # each status goes out before the next state: nothing the others stamp can be older
    for stamp in (10_000_000, 20_000_000):
        i = cap.order.index(("pub_diag", stamp))
        assert cap.order[i - 1] == ("pub_js", stamp) and cap.order[i + 1][1] == stamp + DT_NS
    assert cap.node.dropped == {}
    cap.close()


def test_a_nan_command_for_another_step_is_dropped_and_not_applied(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context)
    cap.command(1, NAN)  # not the step the plant waits on (0): no step at all
    assert cap.core.step_index == 0 and len(cap.states) == 1
    assert cap.node.dropped[contract.PLANT_SERVO_JF.name] == 1
    assert cap.core.gate.rejected["malformed"] == 1
    level, message, values = cap.status(INPUT_STATUS)  # published at once: level changed
    assert level == WARN and "non-finite" in message
    assert values["dropped_malformed"] == "1"
    assert cap.status(COMMANDS_STATUS)[0] == OK
    cap.command(0, TAU)
    twin.step(TAU)
    assert cap.core.step_index == 1
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert_array_equal(cap.node.plant.qd, twin.plant.qd)
    cap.close()


def test_a_bad_command_for_the_awaited_step_brakes_that_step(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context, TAU)
    cap.command(1, np.array([100.0, 0.0, 0.0, 0.0]))  # 100 N*m: out of range, for step 1
    twin.step(None)
    assert cap.core.step_index == 2  # braked at once, and step 2 published
    assert [stamp_ns(m.header.stamp) for m in cap.states] == [0, DT_NS, 2 * DT_NS]
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert_array_equal(cap.node.plant.qd, twin.plant.qd)
    assert_array_equal(cap.node.tau, np.zeros(4))  # the torque sensor sees no motor torque
    assert cap.core.braked_steps == 1
    assert cap.core.gate.rejected["out_of_range"] == 1
    # the real command for step 1, coming after the bad one, is too late: not applied
    cap.command(1, TAU2)
    assert cap.core.step_index == 2
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    cap.command(2, TAU2)
    twin.step(TAU2)
    assert cap.core.step_index == 3
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    level, _, values = cap.status(COMMANDS_STATUS)
    assert level == OK and values["braked_steps"] == "1"
    assert cap.status(INPUT_STATUS)[2]["dropped"] == "1"
    cap.close()


def test_no_stamp_can_make_the_real_command_look_old(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context, TAU)
    cap.command(40, TAU2)  # a good message stamped far ahead: accepted, never applied
    assert cap.core.step_index == 1
    cap.command(1, TAU)  # the real command for step 1 is still taken
    twin.step(TAU)
    assert cap.core.step_index == 2
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert cap.core.gate.dropped == 0
    cap.close()


def test_realtime_a_bad_command_never_reaches_the_plant(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context, use_sim_time=False)
    cap.now_ns += 1_000_000
    cap.now_command(TAU)
    cap.now_ns += 1_000_000
    cap.now_command(NAN)
    cap.node.on_command(joint_state(cap.now_ns + 10**9, effort=TAU2))  # 1 s in the future
    cap.node.on_timer()
    twin.step(TAU)  # the last good command, not the NaN nor the future one
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert_array_equal(cap.node.plant.qd, twin.plant.qd)
    assert cap.node.dropped[contract.PLANT_SERVO_JF.name] == 2
    assert dict(cap.core.gate.rejected) == {"malformed": 1, "stale_or_future": 1}
    assert cap.status(INPUT_STATUS)[0] == WARN
    assert cap.status(COMMANDS_STATUS)[0] == OK
    cap.close()


def test_lockstep_silence_brakes_paced_at_real_time_then_commands_take_over(
    rclpy_context: Any,
) -> None:
    cap = Captured(rclpy_context, lockstep_command_wait_s=1.0)
    twin = Twin()
    cap.start()
    cap.wall += 30.0
    cap.node.check_commands()
    assert cap.core.step_index == 0  # before the first command nothing is expected yet
    assert cap.status(COMMANDS_STATUS)[0] == OK
    cap.command(0, TAU)
    twin.step(TAU)
    cap.wall += 0.5
    cap.node.check_commands()
    assert cap.core.step_index == 1 and not cap.core.pacing  # still waiting
    cap.wall += 0.515625
    cap.node.check_commands()  # 1.0156 s after step 1 went out: brake step 1 at once
    twin.step(None)
    assert cap.core.step_index == 2 and cap.core.pacing
    level, message, values = cap.status(COMMANDS_STATUS)
    assert level == STALE
    assert message == "no commands for 1016 ms (limit 1000 ms): braking"
    assert values["silence_ms"] == "1015.625" and values["trips"] == "1"
    published = len(cap.diagnostics)
    for _ in range(4):  # one braked step per period of wall time (the pace timer)
        cap.wall += DT
        cap.node.on_pace()
        twin.step(None)
    assert cap.core.step_index == 6
    assert [stamp_ns(c.clock) for c in cap.clock] == [k * DT_NS for k in range(7)]
    assert len(cap.diagnostics) == published  # no change of level: nothing new
    cap.command(6, TAU)
    twin.step(TAU)
    assert cap.core.step_index == 7 and not cap.core.pacing
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert_array_equal(cap.node.plant.qd, twin.plant.qd)
    level, message, values = cap.status(COMMANDS_STATUS)
    assert (level, message) == (OK, "applying commands")
    assert values["braked_steps"] == "5"
    assert cap.status(INPUT_STATUS)[0] == OK  # silence is not a bad message
    cap.node.on_pace()  # a pace tick already queued does nothing once commands are back
    assert cap.core.step_index == 7
    cap.close()


def test_lockstep_a_late_command_ends_the_pace_and_the_plant_waits_again(
    rclpy_context: Any,
) -> None:
    cap = Captured(rclpy_context, lockstep_command_wait_s=1.0)
    cap.start()
    cap.command(0, TAU)
    cap.wall += 1.2
    cap.node.check_commands()
    for _ in range(300):  # 0.6 s of braking: longer than the gate's clock tolerance
        cap.wall += DT
        cap.node.on_pace()
    assert cap.core.step_index == 302 and cap.core.pacing
    assert cap.status(COMMANDS_STATUS)[0] == STALE
    # the controller's answer to state 1, 0.6 s late (catching up after a restart): it
    # is never applied, but its sender is alive, so the braking pace stops
    cap.command(1, TAU)
    assert cap.core.step_index == 302 and not cap.core.pacing
    assert cap.core.gate.dropped == 0
    assert cap.status(COMMANDS_STATUS)[0] == OK
    for k in (2, 3):  # more late answers: the plant keeps waiting, time stands still
        cap.wall += 0.9
        cap.command(k, TAU)
        cap.node.check_commands()
    assert cap.core.step_index == 302 and not cap.core.pacing
    cap.command(302, TAU)
    assert cap.core.step_index == 303
    # a message stamped more than the tolerance ahead is still refused by its stamp
    cap.command(303 + 300, TAU)
    assert cap.core.gate.rejected["stale_or_future"] == 1
    cap.wall += 1.01
    cap.node.check_commands()  # and silence brakes again
    assert cap.core.step_index == 304 and cap.core.pacing
    cap.close()


def test_realtime_watchdog_goes_stale_and_ok_again_by_itself(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context, use_sim_time=False)
    assert cap.status(COMMANDS_STATUS)[0] == OK
    cap.tick(1_000_000)  # no command yet: braked
    twin.step(None)
    cap.now_command(TAU)
    cap.tick(2_000_000)
    twin.step(TAU)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    cap.tick(29_000_000)  # 31 ms after the last command: the 14 periods passed, braked
    for _ in range(14):
        twin.step(None)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    level, message, _ = cap.status(COMMANDS_STATUS)
    assert (level, message) == (STALE, "no commands for 31 ms (limit 30 ms): braking")
    cap.now_command(TAU2)
    cap.tick(2_000_000)
    twin.step(TAU2)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert cap.status(COMMANDS_STATUS)[:2] == (OK, "applying commands")
    assert cap.core.braked_steps == 1 + 14  # before the first command, then the stall
    cap.close()


def test_an_intruder_is_named_and_every_command_ignored_until_it_goes(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context, TAU)
    cap.graph[contract.SERVO_JF.name].append("/rogue")
    cap.node.poll_intruders()
    level, message, values = cap.status(COMMANDS_STATUS)
    assert level == ERROR
    assert "intruder on /slave/servo_jf: /rogue (expected controller)" in message
    assert message.endswith("braking")
    assert values["intruders"] == "/rogue"
    assert float(values["detected_wall_time"]) == cap.epoch
    # lock-step goes on at the loop's pace, but every awaited step is braked
    for k in (1, 2):
        cap.command(k, TAU)
        twin.step(None)
    assert cap.core.step_index == 3 and cap.core.ignored_commands == 2
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert_array_equal(cap.node.plant.qd, twin.plant.qd)
    first = cap.epoch
    cap.epoch += 0.2
    cap.node.poll_intruders()  # still there: first seen at the same time
    assert float(cap.core.commands_status(cap.node.wall_ns(), 0)[2]["detected_wall_time"]) == first
    cap.graph[contract.SERVO_JF.name].remove("/rogue")
    cap.node.poll_intruders()
    level, _, values = cap.status(COMMANDS_STATUS)
    assert level == OK and values["ever_seen"] == "/rogue"
    cap.command(3, TAU2)
    twin.step(TAU2)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    cap.close()


def test_an_intruder_is_refused_from_its_first_message_before_the_graph_names_it(
    rclpy_context: Any,
) -> None:
    cap, twin = started(rclpy_context)
    cap.node.on_command(joint_state(0, effort=TAU), 1000)  # the bridge's 1000th message
    twin.step(TAU)
    # A second publisher (a new writer numbers from 1) sends step 1's command first.
    cap.node.on_command(joint_state(DT_NS, effort=TAU2), 1)
    assert cap.core.step_index == 1, "an intruder's command was applied"
    level, message, values = cap.status(COMMANDS_STATUS)
    assert level == ERROR, message
    assert "/slave/plant/servo_jf: a second publisher, not yet named by discovery" in message
    assert values["refused_messages"] == "1"
    assert float(values["detected_wall_time"]) == cap.epoch and values["named_wall_time"] == ""
    cap.node.on_command(joint_state(DT_NS, effort=TAU), 1001)  # the bridge's: braked
    twin.step(None)
    assert cap.core.step_index == 2 and cap.core.ignored_commands == 1
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    # The graph names it later.
    detected = cap.epoch
    cap.epoch += 0.3
    cap.wall += 0.1
    cap.graph[contract.PLANT_SERVO_JF.name].append("/rogue")
    cap.node.poll_intruders()
    level, message, values = cap.status(COMMANDS_STATUS)
    assert level == ERROR and "/slave/plant/servo_jf: /rogue (expected bridge)" in message
    assert float(values["detected_wall_time"]) == detected
    assert float(values["named_wall_time"]) == cap.epoch
    # It leaves the graph and its messages stop: clear intruder_clear_after_s after the last.
    cap.graph[contract.PLANT_SERVO_JF.name].remove("/rogue")
    cap.node.poll_intruders()
    assert cap.node.intruded  # its last message was 0.1 s ago
    cap.wall += 0.45
    cap.node.poll_intruders()
    level, _, values = cap.status(COMMANDS_STATUS)
    assert level == OK and values["ever_seen"] == "/rogue"
    cap.node.on_command(joint_state(2 * DT_NS, effort=TAU2), 1002)
    twin.step(TAU2)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    cap.close()


def test_a_second_controller_is_seen_on_its_stream_before_the_bridge(rclpy_context: Any) -> None:
    """The plant listens to /slave/servo_jf (the bridge does not relay an intruder's
    messages there) and brakes at a second publisher's first message."""
    cap, twin = started(rclpy_context)
    cap.node.on_watched(contract.SERVO_JF.name, 500)
    cap.command(0, TAU)
    twin.step(TAU)
    assert not cap.node.intruded
    cap.node.on_watched(contract.SERVO_JF.name, 1)  # a second controller
    assert cap.node.intruded
    assert "/slave/servo_jf: a second publisher" in cap.status(COMMANDS_STATUS)[1]
    cap.command(1, TAU)
    twin.step(None)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    cap.close()


def test_a_restarted_controller_is_taken_over_without_an_alarm(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)
    cap.start()
    for seq in range(1, 4):
        cap.node.on_watched(contract.SERVO_JF.name, seq + 700)
        cap.command(seq - 1, TAU)
    cap.wall += 3.0  # killed; its successor numbers from 1 again, seconds later
    for seq in range(1, 4):
        cap.node.on_watched(contract.SERVO_JF.name, seq)
        cap.command(seq + 2, TAU)
    assert not cap.node.intruded and cap.core.braked_steps == 0
    assert cap.core.intruders.guards[contract.SERVO_JF.name].adoptions == 1
    cap.close()


def test_realtime_an_intruder_on_the_plant_input_makes_it_brake(rclpy_context: Any) -> None:
    cap, twin = started(rclpy_context, use_sim_time=False)
    cap.now_command(TAU)
    cap.graph[contract.PLANT_SERVO_JF.name].append("/ns/fuzzer")
    cap.node.poll_intruders()
    assert "/slave/plant/servo_jf: /ns/fuzzer (expected bridge)" in cap.status(COMMANDS_STATUS)[1]
    for _ in range(2):
        cap.now_ns += 2_000_000
        cap.now_command(TAU2)  # ignored
        cap.node.on_timer()
        twin.step(None)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert cap.core.ignored_commands == 2
    cap.graph[contract.PLANT_SERVO_JF.name].remove("/ns/fuzzer")
    cap.node.poll_intruders()
    cap.tick(2_000_000)  # nothing fresh since the intruder left: still braked
    twin.step(None)
    cap.now_command(TAU2)
    cap.tick(2_000_000)
    twin.step(TAU2)
    assert_array_equal(cap.node.plant.q, twin.plant.q)
    assert cap.status(COMMANDS_STATUS)[0] == OK
    cap.close()


def spin_until(executor: Any, done: Any, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not done():
        executor.spin_once(timeout_sec=0.02)
    return bool(done())


def test_spun_plant_finds_a_real_second_publisher(rclpy_context: Any) -> None:
    cap = Captured(
        rclpy_context, fake_clocks=False, intruder_poll_s=0.05, lockstep_command_wait_s=60.0
    )
    cap.start()
    rogue = rclpy.create_node("rogue", context=rclpy_context)
    rogue.create_publisher(JointState, contract.SERVO_JF.name, contract.SERVO_JF.qos)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(cap.node)
    executor.add_node(rogue)
    before = time.time()

    def error() -> bool:
        return bool(cap.diagnostics) and cap.status(COMMANDS_STATUS)[0] == ERROR

    try:
        assert spin_until(executor, error), "the intruder was never reported"
        _, message, values = cap.status(COMMANDS_STATUS)
        assert "/slave/servo_jf: /rogue (expected controller)" in message
        assert before <= float(values["detected_wall_time"]) <= time.time()
        rogue.destroy_node()
        assert spin_until(executor, lambda: cap.status(COMMANDS_STATUS)[0] == OK)
    finally:
        executor.shutdown()
        cap.close()


def test_spun_plant_brakes_at_real_time_pace_when_no_command_comes(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context, fake_clocks=False, lockstep_command_wait_s=0.05)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(cap.node)
    cap.start()
    cap.command(0, TAU)  # the first command arms the watchdog
    started = time.monotonic()
    try:
        assert spin_until(executor, lambda: len(cap.clock) > 50), "the plant never braked on"
        elapsed = time.monotonic() - started
        steps = len(cap.clock) - 2
        # not before the wait, and never faster than one step per period of wall time
        assert elapsed > 0.05
        assert steps <= (elapsed - 0.05) / DT + 5
        assert cap.core.braked_steps == steps
        assert cap.status(COMMANDS_STATUS)[0] == STALE
        cap.command(cap.core.step_index, TAU)
        assert cap.status(COMMANDS_STATUS)[0] == OK and not cap.core.pacing
    finally:
        executor.shutdown()
        cap.close()
