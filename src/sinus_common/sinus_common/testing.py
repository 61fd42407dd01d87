"""The workspace's pytest plugin: an isolated ROS domain, a private rclpy context, nodes
whose publishers are captured, and CDR as a publisher sends it.

Loaded for every test run by `-p sinus_common.testing` (pyproject.toml), so the node
packages' tests share these fixtures without importing each other or `sinus_bringup`.

- `ros_domain` (module scope): a ROS_DOMAIN_ID no other run on the machine holds, with
  localhost-only discovery set in the environment.
- `rclpy_context`: an initialised `rclpy.Context` on that domain, shut down afterwards.
- `build_node(cls, context, **params)`: the node with `params` as parameter overrides.
- `capture(node, **sinks)`: replace the node's publish functions by list appends.
- `joint_state_cdr(...)`: a JointState's CDR as rosbags serialises it (no trailing pad).
- `Listening`: a node of the test's own and its executor, spun until a condition holds.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import pytest

from sinus_common.domains import isolated_domain
from sinus_common.joints import JOINT_NAMES


@pytest.fixture(scope="module")
def ros_domain() -> Iterator[int]:
    """A ROS domain of the test module's own, with localhost-only discovery."""
    with pytest.MonkeyPatch.context() as mp, isolated_domain() as domain_id:
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        mp.setenv("ROS_DOMAIN_ID", str(domain_id))
        yield domain_id


@pytest.fixture
def rclpy_context(ros_domain: int) -> Iterator[Any]:
    """A private rclpy context on the module's domain."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    destroy_nodes_of(ctx)
    ctx.try_shutdown()


def destroy_nodes_of(context: Any) -> int:
    """Destroy every live node of `context`; how many there were.

    Tests leave their nodes to the garbage collector, and a node whose harness holds
    it in a reference cycle is freed by the cyclic collector at some later, arbitrary
    point: after its context was shut down, inside another test. Destroying a DDS
    participant's node then is what the middleware is not made for (one CI run hung
    there), so every node goes before its context does.
    """
    import contextlib
    import gc

    from rclpy.node import Node

    nodes = [o for o in gc.get_objects() if isinstance(o, Node) and o.context is context]
    for node in nodes:
        with contextlib.suppress(Exception):  # destroyed by the test itself already
            node.destroy_node()
    return len(nodes)


def build_node(cls: type, context: Any, **params: Any) -> Any:
    """`cls(context=context)` with `params` as its parameter overrides."""
    from rclpy.parameter import Parameter

    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return cls(context=context, parameter_overrides=overrides)


def capture(node: Any, **sinks: list[Any]) -> None:
    """Make each `node.<attr>` publish function append to the list given for it."""
    for attr, sink in sinks.items():
        if not hasattr(node, attr):
            raise AttributeError(f"{type(node).__name__} has no publisher {attr}")
        setattr(node, attr, sink.append)


class Listening:
    """A node of the test's own (`name`, in `context`) with an executor that spins it;
    subclasses subscribe on `self.node`."""

    def __init__(self, context: Any, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], deadline_s: float) -> bool:
        """Spin (20 ms at a time) until `condition()` holds: True, or False once
        `deadline_s` of monotonic time has passed."""
        end = time.monotonic() + deadline_s
        while not condition():
            if time.monotonic() >= end:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@functools.cache
def _typestore() -> Any:
    """rosbags' Jazzy typestore, built once (building one takes ~40 ms)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def joint_state_cdr(
    t_ns: int,
    position: Sequence[float] | np.ndarray = (),
    velocity: Sequence[float] | np.ndarray = (),
    effort: Sequence[float] | np.ndarray = (),
    names: Sequence[str] = JOINT_NAMES,
) -> bytes:
    """The CDR of a JointState stamped t_ns, as a publisher sends it (rosbags' serializer:
    rclpy's `serialize_message` appends a pad that rosbags' strict reader refuses)."""
    store = _typestore()
    types = store.types
    msg = types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id="",
        ),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
