"""Starting, watching and stopping the graph's node processes, each in an isolated domain
(`sinus_common.domains`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from sinus_common.domains import (  # noqa: F401  (the orchestration's API)
    DOMAIN_IDS,
    LOCK_DIR,
    OrchestrationError,
    isolated_domain,
    ros_environment,
)


def executable(package: str, name: str) -> Path:
    """The installed executable `lib/<package>/<name>`, the file `ros2 run` starts."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise OrchestrationError(
            f"package {package} is not installed; run 'make build' (and use ./env.sh)"
        ) from exc
    path = prefix / "lib" / package / name
    if not os.access(path, os.X_OK):
        raise OrchestrationError(f"{path}: no such executable; run 'make build'")
    return path


@dataclass
class NodeProcess:
    """One node running as its own process, its output in a log file."""

    name: str
    command: list[str]
    log_path: Path
    env: dict[str, str]
    process: subprocess.Popen[bytes] | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)

    def start(self) -> None:
        self._log = self.log_path.open("wb")
        self.process = subprocess.Popen(
            self.command,
            env=self.env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # a Ctrl-C at the terminal reaches the orchestrator only
        )

    def poll(self) -> int | None:
        assert self.process is not None
        return self.process.poll()

    def interrupt(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float) -> int | None:
        """Exit code, or None when it did not exit in time (then it is killed)."""
        assert self.process is not None
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            return None
        finally:
            if self._log is not None:
                self._log.close()

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()

    def log_text(self) -> str:
        """The whole log so far ("" if it cannot be read)."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


def wait_until(condition: object, deadline_s: float, period_s: float = 0.05) -> bool:
    """Poll `condition()` until it is true or `deadline_s` of wall time passed."""
    assert callable(condition)
    end = time.monotonic() + deadline_s
    while True:
        if condition():
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(period_s)


@dataclass(frozen=True)
class TwoHosts:
    """Two network namespaces joined by a veth pair: the master console's and the slave's."""

    master: str
    slave: str
    master_address: str
    slave_address: str


def two_hosts_unavailable() -> str | None:
    """Why `two_hosts` cannot work here (None if it can): it needs root and `ip`."""
    if os.geteuid() != 0:
        return "creating network namespaces needs root"
    if not any(os.access(Path(d) / "ip", os.X_OK) for d in ("/usr/sbin", "/sbin", "/usr/bin")):
        return "the ip command (iproute2) is not installed"
    return None


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise OrchestrationError(f"ip {' '.join(args)}: {result.stderr.strip()}")


@contextlib.contextmanager
def two_hosts(tag: str | None = None) -> Iterator[TwoHosts]:
    """Create two network namespaces with a veth pair between them (10.77.x.1 and .2/24,
    a default route each, so DDS multicast discovery crosses), and delete them after."""
    reason = two_hosts_unavailable()
    if reason is not None:
        raise OrchestrationError(f"two hosts: {reason}")
    tag = tag or str(os.getpid() % 100000)
    hosts = TwoHosts(f"sinus_master_{tag}", f"sinus_slave_{tag}", "10.77.0.1", "10.77.0.2")
    veth_m, veth_s = f"sm{tag}", f"ss{tag}"
    created: list[str] = []
    try:
        for ns in (hosts.master, hosts.slave):
            _ip("netns", "add", ns)
            created.append(ns)
        _ip("link", "add", veth_m, "type", "veth", "peer", "name", veth_s)
        for ns, dev, address in (
            (hosts.master, veth_m, hosts.master_address),
            (hosts.slave, veth_s, hosts.slave_address),
        ):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "default", "dev", dev)
        yield hosts
    finally:
        for ns in created:  # deleting a namespace deletes its end of the veth pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)


def network_namespace(pid: int) -> str:
    """The network namespace of process `pid` ("net:[inode]"), "" if unknown."""
    try:
        return os.readlink(f"/proc/{pid}/ns/net")
    except OSError:
        return ""
