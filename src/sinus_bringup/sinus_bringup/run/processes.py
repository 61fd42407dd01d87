"""Starting, watching and stopping the graph's node processes, each in an isolated domain
(`sinus_common.domains`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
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
    """One process of the graph (`nodes`: the nodes it holds, by default the one named
    `name`), its output in a log file."""

    name: str
    command: list[str]
    log_path: Path
    env: dict[str, str]
    nodes: tuple[str, ...] = ()
    process: subprocess.Popen[bytes] | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.nodes:
            self.nodes = (self.name,)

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


def network_namespace(pid: int) -> str:
    """The network namespace of process `pid` ("net:[inode]"), "" if unknown."""
    try:
        return os.readlink(f"/proc/{pid}/ns/net")
    except OSError:
        return ""
