"""The run's own rclpy node: it reads the graph (who is matched, by name), calls the
plant's and the master's start services and, in lock-step, watches /clock."""

from __future__ import annotations

from typing import Any

from sinus_bringup.run.processes import OrchestrationError, wait_until
from sinus_common import contract


class ClockWatch:
    """Lock-step: the latest /clock, from a node of the orchestration's own spun in a
    thread. Progress and interventions are timed on it; the recorder's counts (the other
    source) stop when the recorder is killed."""

    def __init__(self, context: Any) -> None:
        import threading

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self.latest_ns = -1
        self.node = rclpy.create_node("orchestrator_clock", context=context)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Clock, contract.CLOCK.name, self._on_clock, qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name="clock-watch", daemon=True)
        self.thread.start()

    def _on_clock(self, msg: Any) -> None:
        t = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
        self.latest_ns = max(self.latest_ns, t)

    def _spin(self) -> None:
        import contextlib

        with contextlib.suppress(Exception):
            while not self._stop.is_set():
                self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self.thread.join(timeout=2.0)
        import contextlib

        with contextlib.suppress(Exception):
            self.executor.shutdown()
            self.node.destroy_node()


class OrchestratorNode:
    """The run's own rclpy node: reads the graph and calls the plant's start service."""

    def __init__(self, env: dict[str, str], expected: dict[str, tuple[int, int]]) -> None:
        import os

        self.expected = dict(expected)
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        import rclpy
        from rclpy.context import Context

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("orchestrator", context=self.context)
        self.clock: ClockWatch | None = None

    def __enter__(self) -> OrchestratorNode:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.clock is not None:
            self.clock.stop()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def snapshot(self) -> dict[str, dict[str, list[str]]]:
        """Who publishes and who subscribes to every topic of the graph, by node name
        (polled until discovery has told every endpoint's node, up to 10 s)."""
        result: dict[str, dict[str, list[str]]] = {}

        def named() -> bool:
            nonlocal result
            result = self._snapshot_once()
            return not any(
                "_NODE_NAME_UNKNOWN_" in names
                for ends in result.values()
                for names in ends.values()
            )

        wait_until(named, 10.0, 0.05)
        return result

    def _snapshot_once(self) -> dict[str, dict[str, list[str]]]:
        out = {}
        for topic in contract.ALL_TOPICS:
            pubs = self.node.get_publishers_info_by_topic(topic.name)
            subs = self.node.get_subscriptions_info_by_topic(topic.name)
            out[topic.name] = {
                "publishers": sorted(p.node_name for p in pubs),
                "subscribers": sorted(s.node_name for s in subs),
            }
        return out

    def watch_clock(self) -> ClockWatch:
        self.clock = ClockWatch(self.context)
        return self.clock

    def graph_missing(self) -> list[str]:
        missing = []
        for topic, (pubs, subs) in self.expected.items():
            have_pubs = self.node.count_publishers(topic)
            have_subs = self.node.count_subscribers(topic)
            if have_pubs < pubs or have_subs < subs:
                missing.append(
                    f"{topic} has {have_pubs}/{pubs} publishers, {have_subs}/{subs} subscriptions"
                )
        return missing

    def call_start(self, service: str) -> None:
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=30.0):
            raise OrchestrationError(f"service {service} did not appear")
        future = client.call_async(Trigger.Request())
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        executor.spin_until_future_complete(future, timeout_sec=30.0)
        executor.remove_node(self.node)
        result = future.result()
        if result is None or not result.success:
            raise OrchestrationError(f"{service} failed: {result}")
