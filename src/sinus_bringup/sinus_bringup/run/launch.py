"""Launching: the graph's node processes, started from the installed executables (what
`ros2 run` starts) with the run's parameter file, watched until the graph is connected."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sinus_bringup.run.graph import NODES
from sinus_bringup.run.graph_node import OrchestratorNode
from sinus_bringup.run.processes import (
    NodeProcess,
    OrchestrationError,
    executable,
    network_namespace,
    wait_until,
)

CONNECT_TIMEOUT_S = 60.0


def node_command(name: str, package: str, exe: str, params_file: Path) -> list[str]:
    """The command line of one node of the graph, named `name`, reading `params_file`."""
    return [
        str(executable(package, exe)),
        "--ros-args",
        "-r",
        f"__node:={name}",
        "--params-file",
        str(params_file),
    ]


class Launcher:
    """The run's node processes (each logging to LOGS/<name>.log) and their commands."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.env: dict[str, str] = {}
        self.processes: list[NodeProcess] = []
        self.commands: dict[str, list[str]] = {}

    def start_graph(self, env: dict[str, str], params_file: Path, master_netns: str | None) -> None:
        """Start every node of NODES, in order (the master in `master_netns` if given)."""
        self.env = env
        for name, package, exe in NODES:
            command = node_command(name, package, exe, params_file)
            if name == "master" and master_netns is not None:
                command = ["ip", "netns", "exec", master_netns, *command]
            self.commands[name] = command
            self.start(name, command, self.logs / f"{name}.log")

    def start(self, name: str, command: list[str], log: Path) -> NodeProcess:
        proc = NodeProcess(name, command, log, self.env)
        proc.start()
        self.processes.append(proc)
        return proc

    def restart(self, name: str) -> NodeProcess:
        """Start a killed node again, with its first command, logging to <name>.restarted.log."""
        return self.start(name, self.commands[name], self.logs / f"{name}.restarted.log")

    def kill(self, name: str) -> NodeProcess:
        """SIGKILL a node; from then on it is not one of the run's processes."""
        proc = next(p for p in self.processes if p.name == name)
        proc.kill()
        self.processes.remove(proc)
        return proc

    def kill_all(self) -> None:
        for proc in self.processes:
            proc.kill()

    def check_alive(self, started: bool) -> None:
        """OrchestrationError when a node exited: before the start (`started` False) a node
        that refused its configuration says why in one line; later, its log's tail."""
        for proc in self.processes:
            code = proc.poll()
            if code is None:
                continue
            tail = proc.log_tail()
            errors = [line for line in tail.splitlines() if line.startswith("error: ")]
            if not started and errors:
                # A node that refused its configuration (one line, naming what is wrong).
                raise OrchestrationError(f"node '{proc.name}' did not start: {errors[-1][7:]}")
            raise OrchestrationError(
                f"node '{proc.name}' exited early with code {code}; its log "
                f"({proc.log_path}) ends:\n{tail}"
            )

    def wait_connected(self, node: OrchestratorNode, say: Callable[[str], None]) -> None:
        """Until every expected endpoint of the graph is matched (or a node exited)."""

        def connected() -> bool:
            self.check_alive(started=False)
            return node.graph_missing() == []

        if not wait_until(connected, CONNECT_TIMEOUT_S, 0.1):
            raise OrchestrationError(
                "the graph did not connect within 60 s; missing: " + "; ".join(node.graph_missing())
            )
        say("[scenario] graph connected")

    def namespaces(self) -> dict[str, str]:
        """Each running node's network namespace."""
        return {
            p.name: network_namespace(p.process.pid)
            for p in self.processes
            if p.process is not None
        }
