"""GraphNode: in-process delivery between the nodes of one process, the cheap logger,
the real-time scheduling request and the compiled-kernel warm-up."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
from typing import Any

import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.local import LocalDelivery
from sinus_common.node import (
    RT_PRIORITY_ENV,
    GraphNode,
    link_local,
    take_rt_priority,
)


class Writer(GraphNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("writer", **kwargs)
        self.pub = self.counted_publisher(contract.MEASURED_JS, JointState)
        self.pub_command = self.counted_publisher(contract.SERVO_JF, JointState)


class Reader(GraphNode):
    """Reads the state with its message info and the command raw."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("reader", **kwargs)
        self.states: list[tuple[Any, Any]] = []
        self.raw: list[bytes] = []
        self.subscribe_input(
            JointState,
            contract.MEASURED_JS.name,
            lambda msg, info: self.on_state(msg, info),
            contract.MEASURED_JS.qos,
        )
        self.subscribe_input(
            JointState, contract.SERVO_JF.name, self.raw.append, contract.SERVO_JF.qos, raw=True
        )
        # a topic nobody in the process writes: stays a DDS subscription
        self.subscribe_input(JointState, contract.MASTER_SETPOINT_JS.name, lambda _m: None, 10)

    def on_state(self, msg: Any, info: Any) -> None:
        self.states.append((msg, info))


def test_a_message_to_a_node_of_the_same_process_is_handed_over_directly(
    rclpy_context: Any,
) -> None:
    writer = Writer(context=rclpy_context)
    reader = Reader(context=rclpy_context)
    before = len(list(reader.subscriptions))
    linked = link_local([writer, reader])
    assert linked == {contract.MEASURED_JS.name: ["reader"], contract.SERVO_JF.name: ["reader"]}
    # the linked inputs have no DDS subscription left; the others keep theirs
    assert len(list(reader.subscriptions)) == before - 2
    assert [s.topic_name for s in reader.subscriptions] == [contract.MASTER_SETPOINT_JS.name]
    assert sorted(reader.local_inputs) == sorted(linked)
    assert writer.local_inputs == []  # nothing writer reads is written in the process

    first, second = joint_state(1000, [1.0] * 4), joint_state(2000, [2.0] * 4)
    writer.pub(first)
    writer.pub(second)
    # at once (no executor), the very objects, numbered as DDS numbers a writer's samples
    assert [m for m, _ in reader.states] == [first, second]
    assert [i["publication_sequence_number"] for _, i in reader.states] == [1, 2]
    assert writer.published[contract.MEASURED_JS.name] == 2  # still counted (the recorder)
    writer.pub_command(joint_state(1000, effort=[0.5] * 4))
    assert len(reader.raw) == 1
    decoded = deserialize_message(reader.raw[0], JointState)
    assert list(decoded.effort) == [0.5] * 4


class Stepper(GraphNode):
    """Plant-like: a state for each command, stamped 1 ms later, up to 50 ms."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("stepper", **kwargs)
        self.pub = self.counted_publisher(contract.MEASURED_JS, JointState)
        self.subscribe_input(JointState, contract.SERVO_JF.name, self.on_command, 10)

    def on_command(self, msg: Any) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if stamp < 50 * 10**6:
            self.pub(joint_state(stamp + 10**6, [0.0] * 4))


class Answerer(GraphNode):
    """Controller-like: a command for each state, publishing from its callback."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("answerer", **kwargs)
        self.pub = self.counted_publisher(contract.SERVO_JF, JointState)
        self.stamps: list[int] = []
        self.depth = self.max_depth = 0
        self.subscribe_input(JointState, contract.MEASURED_JS.name, self.on_state, 10)

    def on_state(self, msg: Any) -> None:
        self.depth += 1
        self.max_depth = max(self.max_depth, self.depth)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        self.stamps.append(stamp)
        self.pub(joint_state(stamp, effort=[0.0] * 4))
        self.depth -= 1


def test_an_answer_published_from_a_callback_is_queued_not_nested(rclpy_context: Any) -> None:
    """A reader that publishes in its callback (the controller answering a state, whose
    command makes the plant step and publish the next one) must not recurse once per
    step: the outermost send delivers everything, in publication order."""
    stepper, answerer = Stepper(context=rclpy_context), Answerer(context=rclpy_context)
    link_local([stepper, answerer])
    stepper.pub(joint_state(0, [0.0] * 4))
    assert answerer.stamps == [k * 10**6 for k in range(51)]  # 0 .. 50 ms, in order
    assert answerer.max_depth == 1


def test_what_a_callback_publishes_reaches_the_others_when_it_has_returned() -> None:
    """Under the executor (hold/release around each callback) a callback runs to its end
    before another node sees what it published, as over the middleware."""
    delivery = LocalDelivery()
    seen: list[str] = []
    delivery.hold()
    delivery.send([lambda m, s: seen.append(m)], "state", 1)
    seen.append("callback ends")
    assert seen == ["callback ends"]
    delivery.release()
    assert seen == ["callback ends", "state"]


def test_an_error_in_a_reader_is_raised_and_leaves_nothing_queued() -> None:
    delivery = LocalDelivery()
    got: list[int] = []

    def bad(_msg: Any, _seq: int) -> None:
        raise RuntimeError("reader failed")

    with pytest.raises(RuntimeError, match="reader failed"):
        delivery.send([bad, lambda m, s: got.append(m)], 1, 1)
    delivery.send([lambda m, s: got.append(m)], 2, 2)
    assert got == [2]  # the message queued behind the failure was dropped with it


def test_the_logger_does_not_read_source_files(
    rclpy_context: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    node = GraphNode("logging_probe", context=rclpy_context)

    def no_source(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("read a source file")

    monkeypatch.setattr(inspect, "getframeinfo", no_source)
    logger = node.get_logger()
    assert logger.info("a line") is True
    assert logger.warning("a warning") is True
    assert logger.debug("below the level") is False
    assert logger.name == "logging_probe"
    monkeypatch.undo()
    # rclpy's filters still work: they go to rclpy's logger, keyed by the real call site
    # (two sites with filters at different severities do not collide)
    said = [(logger.warning("once", once=True), logger.info("too", once=True)) for _ in range(2)]
    assert said == [(True, True), (False, False)]
    assert logger.error("throttled", throttle_duration_sec=10.0) is True


def test_real_time_priority_is_asked_for_only_when_set(monkeypatch: pytest.MonkeyPatch) -> None:
    assert take_rt_priority({}) is None
    assert "not a priority" in str(take_rt_priority({RT_PRIORITY_ENV: "high"}))
    assert "not a priority" in str(take_rt_priority({RT_PRIORITY_ENV: "120"}))
    calls: list[tuple[int, int, int]] = []

    def refuse(pid: int, policy: int, param: Any) -> None:
        calls.append((pid, policy, param.sched_priority))
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    said = take_rt_priority({RT_PRIORITY_ENV: "40"})
    assert calls == [(0, os.SCHED_FIFO, 40)]
    assert said == "SCHED_FIFO 40 refused (Operation not permitted): normal scheduling"
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: calls.append(a))
    assert take_rt_priority({RT_PRIORITY_ENV: "40"}) == "SCHED_FIFO at priority 40"


def test_compiled_kernels_are_loaded_before_the_first_call() -> None:
    """The build compiles the kernels into the cache (make build); a process loads them
    all at once instead of at each one's first call inside the loop. In a process of its
    own: the variants loaded would otherwise serve this test process's later calls."""
    script = (
        "import sinus_fdi_observer.kernels as k\n"
        "from sinus_common.node import load_compiled_kernels\n"
        "n = load_compiled_kernels()\n"
        "sigs = k.observer_step.signatures\n"
        "assert n > 0 and sigs, (n, sigs)\n"
        "assert all(getattr(a, 'layout', 'C') == 'C' for s in sigs for a in s), sigs\n"
        "print(n)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip()) > 0
