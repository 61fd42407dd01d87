"""What every node of the workspace shares: counted publishers, run statistics, main().

The orchestration compares what each node says it published with what the recorder
recorded; nodes write those counts to `<stats_dir>/<node>.json` when they stop.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from sinus_common import params
from sinus_common.contract import Topic

T = TypeVar("T")


class GraphNode(Node):
    """A Node that counts what it publishes and writes the counts when it stops."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.published: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self._publishers_to_flush: list[Any] = []
        self._throttled_until: dict[str, float] = {}
        self.declare_struct(params.GraphNodeConfig)

    def log_throttled(self, key: str, level: str, text: str, period_s: float = 1.0) -> None:
        """Log `text` at `level` ("info", "warning", "error") at most once per `period_s`
        for the call site `key`. rclpy's own `throttle_duration_sec` inspects the caller's
        frame and resolves file paths on every call, logged or not: ~1 ms, which took half
        of a lagging bridge's CPU dropping stale messages, so it fell further behind."""
        now = time.monotonic()
        if now < self._throttled_until.get(key, 0.0):
            return
        self._throttled_until[key] = now + period_s
        getattr(self.get_logger(), level)(text)

    def declare(self, name: str, default: Any, description: str, **limits: Any) -> Any:
        """Declare a parameter with a descriptor (and range) and return its value; `limits`
        are `low`, `high` and `read_only`, as for `sinus_common.params.param`."""
        info = params.ParamInfo(description, **limits)
        low, high = info.low, info.high
        descriptor = ParameterDescriptor(description=description, read_only=info.read_only)
        if low is not None and high is not None:
            if isinstance(default, bool) or not isinstance(default, int | float):
                raise TypeError(f"parameter {name}: a range needs a number")
            if isinstance(default, int):
                descriptor.integer_range = [
                    IntegerRange(from_value=int(low), to_value=int(high), step=0)
                ]
            else:
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
                ]
        try:
            return self.declare_parameter(name, default, descriptor).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            given = self._given_value(name)
            raise StartupError(
                f"parameter {name} of node {self.get_name()}: {given!r} rejected "
                f"({_reason(exc, default, low, high)})"
            ) from exc

    def declare_struct(self, cls: type[T]) -> T:
        """Declare every field of the parameter struct `cls` (`sinus_common.params`) as a
        ROS parameter with its descriptor and range, and return the struct built from the
        values given (its `validate()` run; a violation stops the node with one line)."""
        values = {}
        for name, default, info in params.fields(cls):
            ros_default = list(default) if isinstance(default, tuple) else default
            value = self.declare(
                name,
                ros_default,
                info.description,
                low=info.low if not isinstance(default, tuple) else None,
                high=info.high if not isinstance(default, tuple) else None,
                read_only=info.read_only,
            )
            try:
                values[name] = params.check_value(name, value, default, info)
            except params.ParameterError as exc:
                raise StartupError(f"parameter {exc} (node {self.get_name()})") from None
        try:
            return params.from_mapping(cls, values)
        except params.ParameterError as exc:
            raise StartupError(f"node {self.get_name()}: {exc}") from None

    def declare_sender_timing(self) -> tuple[int, int]:
        """The two wall-time parameters of a node's sequence-number guards
        (`params.SenderTimingConfig`), declared; returns (adopt_after_ns, clear_after_ns)."""
        timing = self.declare_struct(params.SenderTimingConfig)
        return timing.adopt_after_ns, timing.clear_after_ns

    def _given_value(self, name: str) -> Any:
        override = getattr(self, "_parameter_overrides", {}).get(name)
        return None if override is None else override.value

    def check_overrides(self) -> None:
        """After the node declared its parameters: a parameter given to it (parameters
        file or -p) that it does not have is a mistake (a typo would otherwise be
        ignored silently and the run made with the default)."""
        given = set(getattr(self, "_parameter_overrides", {}))
        unknown = sorted(given - set(self._parameters))
        if unknown:
            known = ", ".join(sorted(self._parameters))
            raise StartupError(
                f"node {self.get_name()} has no parameter {', '.join(unknown)} "
                f"(its parameters: {known})"
            )

    def counted_publisher(
        self, topic: Topic, msg_cls: type, *, qos: Any = None
    ) -> Callable[[Any], None]:
        """A publish function for `topic` that counts each message sent; `qos` (an rclpy
        QoSProfile) replaces the contract's, as the player does with a bag's offered QoS."""
        publisher = self.create_publisher(msg_cls, topic.name, topic.qos if qos is None else qos)
        name = topic.name
        counts = self.published

        def publish(msg: Any) -> None:
            publisher.publish(msg)
            counts[name] += 1

        self._publishers_to_flush.append(publisher)
        return publish

    def flush(self, timeout_s: float = 1.5) -> None:
        """Wait until every reliable subscriber acknowledged what this node published, at
        most `timeout_s` in all (a subscriber that has already gone never acknowledges)."""
        deadline = time.monotonic() + timeout_s
        for publisher in self._publishers_to_flush:
            left = deadline - time.monotonic()
            if left <= 0.0:
                return
            with contextlib.suppress(Exception):
                publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def lockstep(self) -> bool:
        """True when the graph runs on the plant's /clock (use_sim_time)."""
        return bool(self.get_parameter("use_sim_time").value)

    def write_stats(self) -> None:
        directory = str(self.get_parameter("stats_dir").value)
        if not directory:
            return
        path = Path(directory) / f"{self.get_name()}.json"
        tmp = path.with_suffix(".json.tmp")
        text = json.dumps(
            {
                "node": self.get_name(),
                "published": dict(self.published),
                "dropped": dict(self.dropped),
            },
            indent=2,
            sort_keys=True,
        )
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(text)
            os.replace(tmp, path)
        except OSError as exc:
            # At exit: say so in one line; the node's work is done either way.
            print(f"error: parameter stats_dir: cannot write {path}: {exc}", flush=True)


#: Environment variable choosing the executor every node spins with: "static" (default,
#: sinus_common.executor.StaticExecutor), "single" (rclpy's SingleThreadedExecutor) or
#: "events" (rclpy's experimental EventsExecutor).
EXECUTOR_ENV = "SINUS_ROS_EXECUTOR"
EXECUTORS = ("static", "single", "events")


def make_executor(kind: str | None = None) -> Any:
    """The executor a graph node spins with: `kind`, else $SINUS_ROS_EXECUTOR, else
    "static".

    "static" (`sinus_common.executor.StaticExecutor`) waits on one wait set built once:
    the five-process ring 2.1 times as fast as with "single" (792 against 328-385 laps/s,
    load 3.6-4.2). "single" is rclpy's SingleThreadedExecutor, which rebuilds a wait set
    of every entity at every wake-up. "events" is rclpy.experimental.EventsExecutor (C++),
    as fast as "static" (736 laps/s), but in rclpy 7.1.6 it fails on a callback that
    takes the message info, which the plant, bridge and controller need for their
    intruder guards: only the recorder, diagnosis and master can run on it. Callbacks run
    one at a time in the spinning thread with all three.
    """
    choice = kind or os.environ.get(EXECUTOR_ENV) or EXECUTORS[0]
    if choice not in EXECUTORS:
        raise StartupError(f"{EXECUTOR_ENV}={choice}: not one of {', '.join(EXECUTORS)}")
    if choice == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if choice == "static":
        from sinus_common.executor import StaticExecutor

        return StaticExecutor()
    return SingleThreadedExecutor()


_STOP = threading.Event()
_BUILDING = threading.Event()  # the node is being built: a signal ends it at once
#: Logged once a node is built and spinning (tests and tools wait for it).
UP_MESSAGE = "up: spinning until SIGINT or SIGTERM"


def _request_stop(_signum: int, frame: Any) -> None:
    # While spinning, only a flag: an exception raised from a signal handler can land
    # inside rclpy's native code (taking a message) and come out as an unrelated
    # RuntimeError. While the node is still being built (loading models, solving for
    # gains: seconds on a loaded machine), stop at once, unless the signal came inside
    # numba's machinery (loading the compiled kernels): there it lands in a callback from
    # native code, which would swallow it and print a traceback; the flag ends the node
    # as soon as it is built.
    _STOP.set()
    if _BUILDING.is_set() and not _in_native_callback(frame):
        raise KeyboardInterrupt


def _in_native_callback(frame: Any) -> bool:
    """True when `frame` runs inside numba or llvmlite (their callbacks from C)."""
    while frame is not None:
        name = frame.f_code.co_filename
        if "/llvmlite/" in name or "/numba/" in name:
            return True
        frame = frame.f_back
    return False


def run(node_factory: Callable[[], GraphNode], args: list[str] | None = None) -> int:
    """The Jazzy main() of one node: `run_nodes` with one factory."""
    return run_nodes([node_factory], args)


def run_nodes(
    node_factories: Sequence[Callable[[], GraphNode]], args: list[str] | None = None
) -> int:
    """Build the nodes (one process, one executor), spin until SIGINT/SIGTERM, then
    drain, flush, write stats and shut down.

    Several factories make a composed process: each node keeps its own name, parameters
    (from the same parameter file, by node name) and topics; one thread runs all their
    callbacks, one at a time.

    rclpy's own signal handler would shut the context down at once, and a publisher of a
    shut-down context can no longer wait for its subscribers. So SIGINT and SIGTERM only
    set a flag the spin loop checks between callbacks (within 0.1 s). Then the executor
    runs what it still holds (`drain`: the events executor would otherwise drop queued
    messages on shutdown), and every publisher waits (up to `stop_flush_s` in all) until
    its reliable subscribers (the recorder among them) acknowledged what it sent: a node
    exits within 2 s of the signal.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    _STOP.clear()
    _BUILDING.clear()
    nodes: list[GraphNode] = []
    executor: Any = None
    code = 0
    try:
        _BUILDING.set()
        signal.signal(signal.SIGINT, _request_stop)
        signal.signal(signal.SIGTERM, _request_stop)
        for factory in node_factories:
            nodes.append(factory())
        # From here a signal only sets the flag: raised inside rclpy's executor
        # constructor it would leave a half-built executor whose __del__ complains.
        _BUILDING.clear()
        for node in nodes:
            node.check_overrides()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        for node in nodes:
            node.get_logger().info(UP_MESSAGE)
        while rclpy.ok() and not _STOP.is_set():
            executor.spin_once(timeout_sec=0.1)
        drain(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        print(f"error: {exc}", flush=True)
        code = 2
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if executor is not None:
            with contextlib.suppress(Exception):
                executor.shutdown()
        deadline = time.monotonic() + max(
            (float(n.get_parameter("stop_flush_s").value) for n in nodes), default=0.0
        )
        for node in nodes:
            node.flush(max(0.0, deadline - time.monotonic()))
            node.write_stats()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


#: A drained executor: this many waits in a row found nothing to run.
DRAIN_IDLE_WAITS = 3
DRAIN_WAIT_S = 0.02


def drain(executor: Any, limit_s: float = 0.5) -> None:
    """Run what the executor still holds: until DRAIN_IDLE_WAITS waits in a row of
    DRAIN_WAIT_S each found nothing (a wait that returns early ran a callback), at most
    `limit_s`. Timers firing meanwhile are run too; they only end the drain at its limit."""
    end = time.monotonic() + limit_s
    idle = 0
    while idle < DRAIN_IDLE_WAITS and time.monotonic() < end and rclpy.ok():
        start = time.monotonic()
        executor.spin_once(timeout_sec=DRAIN_WAIT_S)
        idle = idle + 1 if time.monotonic() - start >= 0.9 * DRAIN_WAIT_S else 0


def _reason(exc: Exception, default: Any, low: float | None, high: float | None) -> str:
    if isinstance(exc, InvalidParameterTypeException):
        return f"expected a {type(default).__name__}"
    if low is not None and high is not None:
        return f"expected {low:g} .. {high:g}"
    return str(exc)


class StartupError(RuntimeError):
    """A node cannot start (bad parameter or configuration file); the text says why."""
