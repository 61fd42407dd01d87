from __future__ import annotations

import sys
from pathlib import Path

import pytest

from sinus_bringup.run import processes
from sinus_bringup.run.processes import NodeProcess, isolated_domain, ros_environment, wait_until


@pytest.fixture(autouse=True)
def private_lock_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(processes, "LOCK_DIR", tmp_path / "locks")


def test_concurrent_runs_hold_different_domains() -> None:
    with isolated_domain() as first, isolated_domain() as second:
        assert first != second
    with isolated_domain() as again:
        assert again == first  # released on exit


def test_environment_is_localhost_only() -> None:
    env = ros_environment(42)
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_wait_until_gives_up_at_the_deadline() -> None:
    assert wait_until(lambda: True, 0.0)
    assert not wait_until(lambda: False, 0.05, 0.01)


def test_node_process_stops_on_sigint(tmp_path: Path) -> None:
    script = (
        "import signal, sys, threading\n"
        "done = threading.Event()\n"
        "signal.signal(signal.SIGINT, lambda *_: done.set())\n"
        "print('ready', flush=True)\n"
        "done.wait(30)\n"
        "sys.exit(0 if done.is_set() else 3)\n"
    )
    proc = NodeProcess("waiter", [sys.executable, "-c", script], tmp_path / "log", {})
    proc.start()
    assert wait_until(lambda: "ready" in proc.log_tail(), 20.0)
    proc.interrupt()
    assert proc.wait(10.0) == 0
