"""Launching: the graph's node processes, started from the installed executables (what
`ros2 run` starts) with the run's parameter file, watched until the graph is connected."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sinus_bringup.run.graph import DEFAULT_LAYOUT, LAYOUTS, NODES
from sinus_bringup.run.graph_node import OrchestratorNode
from sinus_bringup.run.options import RT_PRIORITY_MAX
from sinus_bringup.run.processes import (
    NodeProcess,
    OrchestrationError,
    executable,
    network_namespace,
    wait_until,
)
from sinus_common.node import RT_PRIORITY_ENV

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


def compose_command(nodes: tuple[str, ...], params_file: Path) -> list[str]:
    """The command line of one process holding `nodes`, reading `params_file`."""
    return [
        str(executable("sinus_bringup", "compose")),
        *nodes,
        "--ros-args",
        "--params-file",
        str(params_file),
    ]


def process_priority(nodes: tuple[str, ...], base: int) -> int:
    """The SCHED_FIFO priority of a process holding `nodes` (0: normal scheduling) when
    the loop runs at `base`.

    The loop's nodes run at `base`. The master runs one above: it is light (a setpoint a
    period) and the loop can keep both cores busy for a while (its executor thread and
    the middleware's threads, which inherit its priority), so one below it missed its
    ticks for 30-50 ms at a time and the controller held on stale setpoints. The
    recorder runs ten below: it must keep up with all the graph publishes (normally
    scheduled beside a busy machine it lost thousands of messages), but a late recording
    misses no deadline. Processes the orchestration starts otherwise (injectors, rogue
    publishers) stay normal. All real-time threads together must stay under the
    kernel's budget per CPU (sched_rt_runtime_us, 950 ms a second; "sched: RT throttling
    activated" otherwise): the orchestrator itself never runs real-time."""
    if base <= 0:
        return 0
    if "recorder" in nodes:
        return max(1, base - 10)
    if "master" in nodes:
        return min(RT_PRIORITY_MAX, base + 1)
    return base


class Launcher:
    """The run's processes (each logging to LOGS/<process>.log) and their commands, in a
    process layout of `run.graph.LAYOUTS`: one process per node, or composed."""

    def __init__(self, logs: Path, layout: str = DEFAULT_LAYOUT, rt_priority: int = 0) -> None:
        self.logs = logs
        self.layout = layout
        self.rt_priority = rt_priority
        self.env: dict[str, str] = {}
        self.processes: list[NodeProcess] = []
        self.commands: dict[str, list[str]] = {}
        self.groups: dict[str, tuple[str, ...]] = dict(LAYOUTS[layout])

    def start_graph(self, env: dict[str, str], params_file: Path, master_netns: str | None) -> None:
        """Start every process of the layout, in order (the master's in `master_netns`
        if given)."""
        self.env = env
        executables = {name: (package, exe) for name, package, exe in NODES}
        for process, nodes in LAYOUTS[self.layout]:
            if len(nodes) == 1:
                command = node_command(nodes[0], *executables[nodes[0]], params_file)
            else:
                command = compose_command(nodes, params_file)
            if "master" in nodes and master_netns is not None:
                command = ["ip", "netns", "exec", master_netns, *command]
            self.commands[process] = command
            self.start(process, command, self.logs / f"{process}.log")

    def start(self, name: str, command: list[str], log: Path) -> NodeProcess:
        nodes = self.groups.get(name, (name,))
        env = self.env
        priority = process_priority(nodes, self.rt_priority)
        if priority:
            env = {**env, RT_PRIORITY_ENV: str(priority)}
        proc = NodeProcess(name, command, log, env, nodes=nodes)
        proc.start()
        self.processes.append(proc)
        return proc

    def process_name(self, node: str) -> str:
        """The name of the process that holds `node`."""
        return next(p for p, nodes in self.groups.items() if node in nodes)

    def restart(self, node: str) -> NodeProcess:
        """Start the killed process of `node` again, with its first command, logging to
        <process>.restarted.log."""
        name = self.process_name(node)
        return self.start(name, self.commands[name], self.logs / f"{name}.restarted.log")

    def kill(self, node: str) -> NodeProcess:
        """SIGKILL the process of `node` (and so every node it holds); from then on it is
        not one of the run's processes."""
        name = self.process_name(node)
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
            node: network_namespace(p.process.pid)
            for p in self.processes
            if p.process is not None
            for node in p.nodes
        }
