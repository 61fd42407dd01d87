"""StaticExecutor: what the graph's nodes rely on, on a private domain."""

from __future__ import annotations

import time
from typing import Any

from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from sinus_common.executor import StaticExecutor


def spin_until(executor: StaticExecutor, condition: Any, deadline_s: float = 5.0) -> bool:
    end = time.monotonic() + deadline_s
    while not condition():
        if time.monotonic() >= end:
            return False
        executor.spin_once(timeout_sec=0.02)
    return True


def test_messages_with_and_without_info_raw_timers_and_services(rclpy_context: Any) -> None:
    import rclpy

    node = rclpy.create_node("static_probe", context=rclpy_context)
    got: dict[str, list[Any]] = {"plain": [], "info": [], "raw": [], "timer": []}
    node.create_subscription(JointState, "/a", got["plain"].append, 10)
    node.create_subscription(JointState, "/a", lambda m, i: got["info"].append((m, i)), 10)
    node.create_subscription(JointState, "/a", got["raw"].append, 10, raw=True)
    node.create_timer(0.01, lambda: got["timer"].append(1))
    node.create_service(
        Trigger, "/probe/start", lambda _req, res: setattr(res, "success", True) or res
    )
    pub = node.create_publisher(JointState, "/a", 10)
    executor = StaticExecutor(context=rclpy_context)
    executor.add_node(node)
    for k in range(3):
        msg = JointState()
        msg.header.stamp.sec = k
        pub.publish(msg)
    assert spin_until(executor, lambda: len(got["raw"]) == 3 and len(got["timer"]) >= 2)
    assert [m.header.stamp.sec for m in got["plain"]] == [0, 1, 2]
    seqs = [i["publication_sequence_number"] for _m, i in got["info"]]
    assert seqs == sorted(seqs) and len(set(seqs)) == 3
    assert all(isinstance(r, bytes) for r in got["raw"])
    # a service call from another node, answered by the executor
    client_node = rclpy.create_node("static_client", context=rclpy_context)
    client = client_node.create_client(Trigger, "/probe/start")
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    other = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    other.add_node(client_node)

    def answered() -> bool:
        other.spin_once(timeout_sec=0.0)
        return future.done()

    assert spin_until(executor, answered)
    assert future.result().success
    other.shutdown()


def test_an_entity_made_after_the_start_is_waited_on_too(rclpy_context: Any) -> None:
    import rclpy

    node = rclpy.create_node("static_late", context=rclpy_context)
    executor = StaticExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.spin_once(timeout_sec=0.0)
    ticks: list[int] = []
    node.create_timer(0.005, lambda: ticks.append(1))
    assert spin_until(executor, lambda: len(ticks) >= 3)


def test_wake_ends_a_wait_without_a_timeout(rclpy_context: Any) -> None:
    import threading

    import rclpy

    node = rclpy.create_node("static_wake", context=rclpy_context)
    executor = StaticExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.spin_once(timeout_sec=0.0)  # adding the node woke it: that wake is taken
    threading.Timer(0.2, executor.wake).start()
    start = time.monotonic()
    executor.spin_once()  # no timeout: only the wake ends it
    assert 0.1 < time.monotonic() - start < 5.0
