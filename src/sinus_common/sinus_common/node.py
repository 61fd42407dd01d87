"""What every node of the workspace shares: counted publishers, run statistics, main().

The orchestration compares what each node says it published with what the recorder
recorded; nodes write those counts to `<stats_dir>/<node>.json` when they stop.
"""

from __future__ import annotations

import contextlib
import gc
import inspect
import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions

from sinus_common import params
from sinus_common.contract import Topic
from sinus_common.local import LOCAL_DELIVERY, LocalReader

T = TypeVar("T")


@dataclass
class _Input:
    """A subscription made with `GraphNode.subscribe_input`: its topic, the DDS
    subscription, and how to hand the node a message delivered in-process."""

    topic: str
    subscription: Any
    call: LocalReader


def link_local(nodes: Sequence[GraphNode]) -> dict[str, list[str]]:
    """Wire the nodes of one process to each other in-process (`LocalDelivery`).

    For every input a node made with `subscribe_input` on a topic another of `nodes`
    publishes, the DDS subscription is destroyed and the publisher hands its messages to
    the reader directly: a topic written inside the process is read only from there.
    Another process publishing on it is an intruder; the plant's and controller's
    graph polls name it and hold, as they do for one whose messages they receive, and
    its messages never reach the reader. Returns topic -> the nodes reading it locally.
    """
    linked: dict[str, list[str]] = {}
    for reader in nodes:
        for entry in list(reader._inputs):
            writers = [w for w in nodes if w is not reader and entry.topic in w._local_readers]
            if not writers:
                continue
            reader.destroy_subscription(entry.subscription)
            reader._inputs.remove(entry)
            for writer in writers:
                writer._local_readers[entry.topic].append(entry.call)
            reader.local_inputs.append(entry.topic)
            linked.setdefault(entry.topic, []).append(reader.get_name())
    return linked


def _takes_info(callback: Callable[..., Any]) -> bool:
    """Whether rclpy would hand `callback` the message info (it takes two arguments)."""
    try:
        inspect.signature(callback).bind(object())
        return False
    except TypeError:
        return True


def _skip_in_rclpy_caller_search() -> None:
    """Have rclpy's logger look past this module for the caller (its internal callers)."""
    from rclpy.impl import rcutils_logger

    here = os.path.realpath(__file__)
    if here not in rcutils_logger._internal_callers:
        rcutils_logger._internal_callers.append(here)


class NodeLogger:
    """A node's logger that costs microseconds, not milliseconds.

    rclpy's logger finds its caller with `inspect.getframeinfo`, which reads the
    caller's source file: 1-3 ms a line (py-spy), taken from the control loop each time
    a node logs a hold or a recovery. This one names the caller from the frame alone
    (function, file, line, as rclpy's does) and hands the line to rcutils directly; a
    call with rclpy's filters (`throttle_duration_sec`, `once`, `skip_first`) goes to
    rclpy's logger, which implements them.
    """

    def __init__(self, logger: Any) -> None:
        self._logger = logger
        self.name = logger.name

    def __getattr__(self, attr: str) -> Any:  # set_level, get_child, ...: rclpy's
        return getattr(self._logger, attr)

    def _log(self, severity: LoggingSeverity, message: str, kwargs: dict[str, Any]) -> bool:
        if kwargs:
            # rclpy keys a filter's state by its caller: this module must not be it, or
            # every call site would share one (and one severity: rclpy raises).
            _skip_in_rclpy_caller_search()
            return bool(self._logger.log(message, severity, **kwargs))
        if not self._logger.is_enabled_for(severity):
            return False
        frame = sys._getframe(2)
        _rclpy.rclpy_logging_rcutils_log(
            severity,
            self.name,
            message,
            frame.f_code.co_name,
            frame.f_code.co_filename,
            frame.f_lineno,
        )
        return True

    def debug(self, message: str, **kwargs: Any) -> bool:
        return self._log(LoggingSeverity.DEBUG, message, kwargs)

    def info(self, message: str, **kwargs: Any) -> bool:
        return self._log(LoggingSeverity.INFO, message, kwargs)

    def warning(self, message: str, **kwargs: Any) -> bool:
        return self._log(LoggingSeverity.WARN, message, kwargs)

    warn = warning

    def error(self, message: str, **kwargs: Any) -> bool:
        return self._log(LoggingSeverity.ERROR, message, kwargs)

    def fatal(self, message: str, **kwargs: Any) -> bool:
        return self._log(LoggingSeverity.FATAL, message, kwargs)


class GraphNode(Node):
    """A Node that counts what it publishes and writes the counts when it stops."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.published: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self._publishers_to_flush: list[Any] = []
        self._throttled_until: dict[str, float] = {}
        # In-process delivery (`link_local`): per published topic, the readers of the
        # same process; the inputs that may be linked; the topics read in-process.
        self._local_readers: dict[str, list[LocalReader]] = {}
        self._inputs: list[_Input] = []
        self.local_inputs: list[str] = []
        self._fast_logger = NodeLogger(super().get_logger())
        self.declare_struct(params.GraphNodeConfig)

    def get_logger(self) -> Any:
        """The node's logger (`NodeLogger`: rclpy's, without reading source files)."""
        return self._fast_logger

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
        readers = self._local_readers.setdefault(name, [])  # filled by link_local

        def publish(msg: Any) -> None:
            publisher.publish(msg)
            counts[name] += 1
            if readers:
                LOCAL_DELIVERY.send(readers, msg, counts[name])

        self._publishers_to_flush.append(publisher)
        return publish

    def subscribe_input(
        self,
        msg_cls: type,
        topic: str,
        callback: Callable[..., None],
        qos: Any,
        *,
        raw: bool = False,
    ) -> Any:
        """`create_subscription`, for an input another node of the same process may
        publish: `link_local` then hands its messages over in-process instead. The
        callback gets what rclpy would give it: the message (serialised when `raw`), and
        when it takes two arguments a message info holding the publication sequence
        number (the publisher's count, 1, 2, ..., as DDS numbers a writer's messages)."""
        subscription = self.create_subscription(msg_cls, topic, callback, qos, raw=raw)
        with_info = _takes_info(callback)

        def call(msg: Any, seq: int) -> None:
            payload = serialize_message(msg) if raw else msg
            if with_info:
                info = {"publication_sequence_number": seq, "reception_sequence_number": seq}
                callback(payload, info)
            else:
                callback(payload)

        self._inputs.append(_Input(topic, subscription, call))
        return subscription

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

    def node_clock_ns(self) -> int:
        """The node's clock [ns]: with use_sim_time the ROS time of /clock; else the
        system clock, read directly (what rclpy's ROS clock reads then, without the two
        Time objects its `now()` builds at each call: the loop reads it a dozen times a
        step)."""
        if self._time_source.ros_time_is_active:
            return int(self.get_clock().now().nanoseconds)
        return time.time_ns()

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
                "local_inputs": sorted(self.local_inputs),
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


#: Environment variable asking a node process for SCHED_FIFO at this priority (1-99),
#: set by the orchestration for real-time runs (`run.launch.process_priority`).
RT_PRIORITY_ENV = "SINUS_RT_PRIORITY"


def take_rt_priority(environ: Any = os.environ) -> str | None:
    """SCHED_FIFO for this process at $SINUS_RT_PRIORITY, before rclpy starts its
    threads (they inherit it). Returns what to log: None when not asked, else the
    priority taken or why not (no CAP_SYS_NICE: the process runs normally; a control
    loop's thread is scheduled this way where it can be, as ros2_control's is)."""
    text = environ.get(RT_PRIORITY_ENV, "")
    if not text:
        return None
    try:
        priority = int(text)
        if not 1 <= priority <= 99:
            raise ValueError
    except ValueError:
        return f"{RT_PRIORITY_ENV}={text!r} is not a priority 1-99: normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"SCHED_FIFO {priority} refused ({exc.strerror}): normal scheduling"
    return f"SCHED_FIFO at priority {priority}"


def load_compiled_kernels(prefix: str = "sinus_") -> int:
    """Load, now, every compiled numba kernel the on-disk cache holds for the loaded
    modules named `prefix`*; returns how many were loaded.

    numba loads a cached kernel at its first call: 10-50 ms (py-spy: `unserialize_library`,
    `get_function_address`) taken from the control loop the first time a path runs (a
    fault's onset, an identification). A node loads them before it spins instead. Only
    entries made by this source on this machine are loaded (numba's own index key); a
    kernel never compiled here is compiled at its first call, as before. numba internals
    (numba 0.68, pinned): a failure here costs only the warm-up.
    """
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:
        return 0
    loaded = 0
    for name, module in list(sys.modules.items()):
        if not name.startswith(prefix) or module is None:
            continue
        for obj in list(vars(module).values()):
            if not isinstance(obj, CPUDispatcher) or obj._cache is None:
                continue
            try:
                index = obj._cache._cache_file._load_index()
                codegen = obj.targetctx.codegen()
                for key in index:
                    sig = key[0]
                    if obj._cache._index_key(sig, codegen) == key and _plain(sig):
                        obj.compile(sig)
                        loaded += 1
            except Exception:
                continue
    return loaded


def drop_rt_priority() -> None:
    """Back to normal scheduling, for every thread of the process (the middleware's
    threads inherited the priority). A stopping node drains, flushes and tears down its
    middleware; at a real-time priority a saturated one starved everything else meanwhile
    (a composed slave beside a busy machine did not exit within 10 s of SIGINT)."""
    try:
        if os.sched_getscheduler(0) == os.SCHED_OTHER:
            return
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return
    for tid in tids:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


def _plain(sig: Any) -> bool:
    """A signature a node's own calls have: arrays C-contiguous and writable. numba runs
    a call on any loaded variant it can convert the arguments to (a C array on an
    any-layout one), whose arithmetic may differ in the last bit; loading only these
    keeps a node's results those of a fresh process."""
    for arg in sig:
        layout = getattr(arg, "layout", None)
        if layout is not None and (layout != "C" or not getattr(arg, "mutable", True)):
            return False
    return True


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
    callbacks, one at a time, and what one of them publishes to another's input goes
    over in-process (`link_local`), not through the middleware and the executor.

    rclpy's own signal handler would shut the context down at once, and a publisher of a
    shut-down context can no longer wait for its subscribers. So SIGINT and SIGTERM only
    set a flag the spin loop checks between callbacks (within 0.1 s). Then the executor
    runs what it still holds (`drain`: the events executor would otherwise drop queued
    messages on shutdown), and every publisher waits (up to `stop_flush_s` in all) until
    its reliable subscribers (the recorder among them) acknowledged what it sent: a node
    exits within 2 s of the signal.
    """
    scheduling = take_rt_priority()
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
        for topic, readers in link_local(nodes).items():
            nodes[0].get_logger().info(f"in-process: {topic} -> {', '.join(readers)}")
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        kernels = load_compiled_kernels()
        if kernels:
            nodes[0].get_logger().info(f"{kernels} compiled kernels loaded from the cache")
        # What the build made (modules, models, compiled kernels) lives as long as the
        # process: out of the collector's sight, a full collection no longer walks it
        # (5-30 ms pauses of the loop otherwise).
        gc.collect()
        gc.freeze()
        if scheduling is not None:
            nodes[0].get_logger().info(f"scheduling: {scheduling}")
        for node in nodes:
            node.get_logger().info(UP_MESSAGE)
        while rclpy.ok() and not _STOP.is_set():
            executor.spin_once(timeout_sec=0.1)
        # Stopping: no new work (a real-time plant would go on stepping and publishing
        # while the rest is drained), normal scheduling, then what is still queued.
        for node in nodes:
            for timer in list(node.timers):
                timer.cancel()
        drop_rt_priority()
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
    `limit_s`. The nodes' timers are cancelled before (`run_nodes`): only what is queued runs."""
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
