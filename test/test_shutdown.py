"""Clean shutdown: SIGINT or SIGTERM to any node ends it with exit code 0 within 2 s, with
no traceback; the recorder's bag is then closed and complete (readable with its index).

Each node runs alone in a ROS domain of its own (as `ros2 run` would start it); the test
waits until the node is in the ROS graph and has logged that it is up before signalling
it. A signal while a node is still being built stops it too (no stats then: it has
published nothing); `test_a_signal_during_start_up_ends_the_node` shows it.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from sinus_bringup.record.bag_io import read_messages
from sinus_bringup.run.graph import NODES
from sinus_bringup.run.processes import (
    NodeProcess,
    executable,
    isolated_domain,
    ros_environment,
    wait_until,
)
from sinus_common.node import UP_MESSAGE

EXIT_WITHIN_S = 2.0


@pytest.fixture
def domain() -> Iterator[int]:
    with isolated_domain() as d:
        yield d


def _probe(domain: int) -> Any:
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("shutdown_probe", context=ctx)
    return ctx, node


def _signal(proc: NodeProcess, signum: int) -> tuple[int | None, float]:
    """Send the started `proc` `signum`: (its exit code, the seconds it took to exit)."""
    assert proc.process is not None
    sent = time.monotonic()
    proc.process.send_signal(signum)
    code = proc.wait(10.0)
    return code, time.monotonic() - sent


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize(("name", "package", "exe"), NODES, ids=[n[0] for n in NODES])
def test_a_signal_ends_the_node_cleanly_and_quickly(
    tmp_path: Path, domain: int, name: str, package: str, exe: str, signum: int
) -> None:
    env = ros_environment(domain)
    command = [str(executable(package, exe)), "--ros-args", "-r", f"__node:={name}"]
    command += ["-p", "use_sim_time:=false", "-p", f"stats_dir:={tmp_path / 'stats'}"]
    if name == "recorder":
        command += ["-p", f"bag_path:={tmp_path / 'bag'}"]
    proc = NodeProcess(name, command, tmp_path / f"{name}.log", env)
    ctx, probe = _probe(domain)
    try:
        proc.start()
        up = wait_until(
            lambda: (
                (name in probe.get_node_names() and UP_MESSAGE in proc.log_tail(50))
                or proc.poll() is not None
            ),
            60.0,
            0.05,
        )
        assert up and proc.poll() is None, f"{name} did not come up:\n{proc.log_tail()}"
        code, took = _signal(proc, signum)
    finally:
        proc.kill()
        probe.destroy_node()
        ctx.try_shutdown()
    log = (tmp_path / f"{name}.log").read_text(errors="replace")
    assert code == 0, f"{name} exited with {code}:\n{log}"
    assert took <= EXIT_WITHIN_S, f"{name} took {took:.2f} s to exit"
    assert "Traceback" not in log
    assert (tmp_path / "stats" / f"{name}.json").exists()
    if name == "recorder":
        assert (tmp_path / "bag" / "metadata.yaml").exists()
        assert list(read_messages(tmp_path / "bag")) == []  # complete, indexed, empty


def test_a_signal_during_start_up_ends_the_node(tmp_path: Path, domain: int) -> None:
    """The diagnosis node takes longest to build (model, Kalman gains): signal it as soon
    as it is in the ROS graph, before it is up."""
    env = ros_environment(domain)
    command = [str(executable("sinus_fdi_observer", "diagnosis_node")), "--ros-args"]
    command += ["-p", "use_sim_time:=false"]
    proc = NodeProcess("diagnosis", command, tmp_path / "diagnosis.log", env)
    ctx, probe = _probe(domain)
    try:
        proc.start()
        assert wait_until(lambda: proc.process is not None, 10.0, 0.01)
        assert wait_until(lambda: "diagnosis" in probe.get_node_names(), 60.0, 0.01)
        code, took = _signal(proc, signal.SIGTERM)
    finally:
        proc.kill()
        probe.destroy_node()
        ctx.try_shutdown()
    log = (tmp_path / "diagnosis.log").read_text(errors="replace")
    assert code == 0, log
    assert took <= EXIT_WITHIN_S
    assert "Traceback" not in log
