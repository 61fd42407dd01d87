"""The executor the graph's nodes spin with: one wait set, built once.

rclpy's SingleThreadedExecutor rebuilds, at every wake-up, a new wait set of every
subscription, timer, service, guard condition and QoS event of its nodes (a context
manager entered per entity, a generator, a task per callback, and for `spin_once` with a
timeout a new timer); that is half of each node's CPU in a lock-step run and four fifths
of the recorder's. rclpy's EventsExecutor would be cheaper, but in rclpy 7.1.6 a
subscription callback that takes the message info (the publication sequence numbers
the intruder guards of plant, bridge and controller need) makes it fail with
"SystemError: null argument to internal routine".

`StaticExecutor` does what those nodes need with rclpy's own wait set: the entities of
its nodes are listed once (again only when a node's entity count changes), each
wake-up re-adds their handles to the same wait set, waits with rcl's own timeout, and
runs every ready callback in the order timers, subscriptions, services, events (these
waited on every EVENTS_PERIOD_S only), as rclpy does: timers first, then each ready
subscription's message (with its info when the callback takes it), services with their
response sent. One thread, one callback at
a time, like the single-threaded executor; callbacks are plain functions (no
coroutines), as every node of this workspace's are.

It uses rclpy internals (`rclpy.impl.implementation_singleton.rclpy_implementation`'s
WaitSet, the entities' handles), pinned with rclpy 7.1.6; `test_executor.py` checks the
behaviour the nodes rely on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import get_default_context

from sinus_common.local import LOCAL_DELIVERY

#: How often the QoS event handlers are waited on [s].
EVENTS_PERIOD_S = 0.1


class StaticExecutor:
    """Spins nodes on one reused wait set (see the module docstring)."""

    def __init__(self, *, context: Any = None) -> None:
        self._context = context or get_default_context()
        self._nodes: list[Any] = []
        self._guard = GuardCondition(None, None, context=self._context)
        self._wait_set: Any = None
        self._signature: tuple[int, ...] = ()
        self._timers: dict[int, Any] = {}
        self._subscriptions: dict[int, tuple[Any, Callable[..., Any], bool, type, bool]] = {}
        self._services: dict[int, Any] = {}
        self._guards: list[Any] = []
        self._waitables: list[Any] = []
        self._shutdown = False
        self._next_events = 0.0
        self.callbacks = 0  # how many callbacks ran (tests, drains)

    # --- the rclpy executor API the workspace uses --------------------------------------

    def add_node(self, node: Any) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        self._signature = ()  # rebuilt at the next wait
        self.wake()
        return True

    def remove_node(self, node: Any) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            self._signature = ()

    def get_nodes(self) -> list[Any]:
        return list(self._nodes)

    def wake(self) -> None:
        """Make a wait in progress return (thread-safe)."""
        self._guard.trigger()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._shutdown = True
        self._nodes.clear()
        self._signature = ()
        self._wait_set = None
        return True

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait (at most `timeout_sec`, forever if None) and run what is ready."""
        if self._shutdown or not self._context.ok():
            return
        self._build()
        ws = self._wait_set
        ws.clear_entities()
        for handle in self._subscription_handles:
            ws.add_subscription(handle)
        for handle in self._guard_handles:
            ws.add_guard_condition(handle)
        for handle in self._timer_handles:
            ws.add_timer(handle)
        for handle in self._service_handles:
            ws.add_service(handle)
        # The QoS events (incompatible QoS, lost messages: warnings) are waited on every
        # EVENTS_PERIOD_S only: a dozen Python calls per entity and wake-up otherwise,
        # for events that rmw keeps pending until they are taken.
        now = time.monotonic()
        with_events = now >= self._next_events
        if with_events:
            self._next_events = now + EVENTS_PERIOD_S
            for waitable in self._waitables:
                waitable.add_to_wait_set(ws)
        ws.wait(-1 if timeout_sec is None else max(0, round(timeout_sec * 1e9)))
        if self._shutdown or not self._context.ok():
            return
        self._run_ready(ws, with_events)

    def spin(self) -> None:
        while not self._shutdown and self._context.ok():
            self.spin_once()

    # --- internals ------------------------------------------------------------------------

    def _entity_signature(self) -> tuple[int, ...]:
        sig: list[int] = []
        for node in self._nodes:
            # rclpy's Node keeps its entities in these lists (its properties are
            # generators over them)
            sig += [
                len(node._subscriptions),
                len(node._timers),
                len(node._services),
                len(node._guards),
                len(node._Node__waitables),
                len(node._clients),
            ]
        return tuple(sig)

    def _build(self) -> None:
        signature = self._entity_signature()
        if signature == self._signature and self._wait_set is not None:
            return
        timers, subs, services, guards, waitables = [], [], [], [self._guard], []
        for node in self._nodes:
            if node._clients:
                raise RuntimeError(
                    f"node {node.get_name()}: StaticExecutor runs no service clients"
                )
            timers += list(node.timers)
            subs += list(node.subscriptions)
            services += list(node.services)
            guards += list(node.guards)
            waitables += list(node.waitables)
        self._timers = {t.handle.pointer: t for t in timers}
        self._subscriptions = {
            s.handle.pointer: (
                s.handle,
                s.callback,
                s._callback_type is Subscription.CallbackType.WithMessageInfo,
                s.msg_type,
                s.raw,
            )
            for s in subs
        }
        self._services = {s.handle.pointer: s for s in services}
        self._guards = guards
        self._waitables = waitables
        self._subscription_handles = [s.handle for s in subs]
        self._timer_handles = [t.handle for t in timers]
        self._service_handles = [s.handle for s in services]
        self._guard_handles = [g.handle for g in guards]
        events = 0
        for waitable in waitables:
            events += waitable.get_num_entities().num_events
        self._wait_set = _rclpy.WaitSet(
            len(subs), len(guards), len(timers), 0, len(services), events, self._context.handle
        )
        self._signature = signature

    def _run_ready(self, ws: Any, with_events: bool) -> None:
        # What a callback publishes to a node of the same process is delivered when it
        # has returned (sinus_common.node.LocalDelivery).
        hold, release = LOCAL_DELIVERY.hold, LOCAL_DELIVERY.release
        timers_ready = ws.get_ready_entities("timer")
        for pointer in timers_ready:
            timer = self._timers.get(pointer)
            if timer is None or not timer.handle.is_timer_ready():
                continue
            timer.handle.call_timer()
            hold()
            try:
                timer.callback()
            finally:
                release()
            self.callbacks += 1
        for pointer in ws.get_ready_entities("subscription"):
            entry = self._subscriptions.get(pointer)
            if entry is None:
                continue
            handle, callback, with_info, msg_type, raw = entry
            taken = handle.take_message(msg_type, raw)
            if taken is None:
                continue
            hold()
            try:
                if with_info:
                    callback(taken[0], taken[1])
                else:
                    callback(taken[0])
            finally:
                release()
            self.callbacks += 1
        for pointer in ws.get_ready_entities("service"):
            service = self._services.get(pointer)
            if service is None:
                continue
            request, header = service.handle.service_take_request(service.srv_type.Request)
            if header is None:
                continue
            hold()
            try:
                response = service.callback(request, service.srv_type.Response())
            finally:
                release()
            service.send_response(response, header)
            self.callbacks += 1
        guards_ready = ws.get_ready_entities("guard_condition")
        for guard in self._guards:
            if guard is not self._guard and guard.callback and guard.handle.pointer in guards_ready:
                guard.callback()
                self.callbacks += 1
        for waitable in self._waitables if with_events else ():
            if waitable.is_ready(ws):
                data = waitable.take_data()
                coroutine = waitable.execute(data)
                try:
                    coroutine.send(None)
                except StopIteration:
                    pass
                else:  # it awaited something: not one of ours, run it to the end
                    coroutine.close()
                self.callbacks += 1
