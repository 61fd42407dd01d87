"""Interventions: what a run does to its own graph as run time passes.

`--kill NODE@T` SIGKILLs a node, `--restart-after S` starts it again, and each
`--inject KIND:TOPIC@T[+D]` starts an injector node (`sinus_bringup.run.injector`) that
publishes on TOPIC for D s from its first message. Every action is logged (summary.json
"interventions") with the run time it was taken at (simulated in lock-step).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sinus_bringup.run.injector import PUBLISHING_MESSAGE
from sinus_bringup.run.launch import Launcher
from sinus_bringup.run.options import INJECTOR_NAMES, RunOptions
from sinus_bringup.run.processes import NodeProcess, OrchestrationError, executable

INJECTOR_STOP_TIMEOUT_S = 10.0


class Interventions:
    """--kill / --restart-after and --inject of one run (see the module docstring)."""

    def __init__(
        self,
        opts: RunOptions,
        launcher: Launcher,
        run_dir: Path,
        say: Callable[[str], None],
        run_time_s: Callable[[], float],
    ) -> None:
        self.opts = opts
        self.launcher = launcher
        self.dir = run_dir
        self.say = say
        self.run_time_s = run_time_s
        self.log: list[dict[str, Any]] = []  # what was done, at what run time [s]
        self.killed = False
        self.killed_nodes: tuple[str, ...] = ()  # the nodes the killed process held
        self.restarted = False
        self.killed_wall: float | None = None
        self._injectors: dict[int, NodeProcess] = {}  # running, by index into injections
        self._done: set[int] = set()
        self._up: dict[int, float] = {}  # index -> run time it came up
        self.injectors: list[NodeProcess] = []  # every one started

    def _note(self, node: str, action: str, at_s: float, **more: Any) -> None:
        self.log.append(
            {"node": node, "action": action, **more, "at_s": at_s, "wall_time": time.time()}
        )

    def apply(self, t_s: float) -> None:
        """--kill, --restart-after and --inject, at run time t_s (simulated in lock-step)."""
        self.inject(t_s)
        self.kill_and_restart(t_s)

    def kill_and_restart(self, t_s: float) -> None:
        opts = self.opts
        if opts.kill_node is None or opts.kill_at_s is None:
            return
        if not self.killed and t_s >= opts.kill_at_s:
            proc = self.launcher.kill(opts.kill_node)
            self.killed = True
            self.killed_nodes = proc.nodes
            self.killed_wall = time.monotonic()
            for node in proc.nodes:
                self._note(node, "SIGKILL", t_s)
            self.say(f"[scenario] t = {t_s:6.2f} s: killed {_process(proc)} (SIGKILL)")
        restart = opts.restart_after_s
        due = restart is not None and t_s >= opts.kill_at_s + restart
        if self.killed and not self.restarted and due:
            proc = self.launcher.restart(opts.kill_node)
            self.restarted = True
            for node in proc.nodes:
                self._note(node, "restart", t_s)
            self.say(f"[scenario] t = {t_s:6.2f} s: restarted {_process(proc)}")

    def plant_gone(self) -> bool:
        return self.killed and "plant" in self.killed_nodes

    def recorder_gone(self) -> bool:
        return self.killed and "recorder" in self.killed_nodes

    def injector_command(self, index: int) -> tuple[str, list[str]]:
        kind, topic, _, _ = self.opts.injections[index]
        name = INJECTOR_NAMES[kind]
        if sum(1 for k, *_ in self.opts.injections if k == kind) > 1:
            name = f"{name}{index}"
        lockstep = "true" if self.opts.mode == "lockstep" else "false"
        command = [
            str(executable("sinus_bringup", "injector")),
            *("--kind", kind, "--topic", topic),
            *("--ros-args", "-r", f"__node:={name}"),
            *("-p", f"use_sim_time:={lockstep}"),
            *("-p", f"stats_dir:={self.dir / 'stats'}"),
            *("-p", "stop_flush_s:=5.0"),
        ]
        return name, command

    def inject(self, t_s: float) -> None:
        """Start each --inject's node when its time comes, stop it after its duration."""
        for i, (kind, topic, at_s, for_s) in enumerate(self.opts.injections):
            if i not in self._injectors and i not in self._done and t_s >= at_s:
                self._start_injector(i, kind, topic, t_s)
            proc = self._injectors.get(i)
            if proc is None:
                continue
            if i not in self._up and PUBLISHING_MESSAGE in proc.log_text():
                # It takes the injector a second or two of wall time to come up; its
                # duration counts from its first message.
                self._up[i] = t_s
                self._note(proc.name, "up", t_s)
            up_s = self._up.get(i)
            if for_s is not None and up_s is not None and t_s >= up_s + for_s:
                self._note(proc.name, "stop", t_s)
                self._stop_injector(i)
                self._note(proc.name, "stopped", self.run_time_s())
                self.say(f"[scenario] t = {t_s:6.2f} s: stopped the {kind} injection")

    def _start_injector(self, index: int, kind: str, topic: str, t_s: float) -> None:
        name, command = self.injector_command(index)
        proc = NodeProcess(name, command, self.dir / "logs" / f"{name}.log", self.launcher.env)
        proc.start()
        self._injectors[index] = proc
        self.injectors.append(proc)
        self._note(name, "inject", t_s, kind=kind, topic=topic)
        self.say(f"[scenario] t = {t_s:6.2f} s: {name} publishes {kind} on {topic}")

    def _stop_injector(self, index: int) -> None:
        proc = self._injectors.pop(index)
        self._done.add(index)
        proc.interrupt()
        code = proc.wait(INJECTOR_STOP_TIMEOUT_S)
        if code != 0:
            raise OrchestrationError(
                f"injector {proc.name} exited with {code} (log {proc.log_path}):\n"
                + proc.log_tail()
            )

    def stop_injectors(self) -> None:
        for index in list(self._injectors):
            self._stop_injector(index)

    def kill_all(self) -> None:
        for proc in self._injectors.values():
            proc.kill()


def _process(proc: NodeProcess) -> str:
    """A process as the run's messages name it: its node, or its name and its nodes."""
    if proc.nodes == (proc.name,):
        return proc.name
    return f"{proc.name} ({', '.join(proc.nodes)})"
