"""What a run is asked to be: `RunOptions`, and the names the command line accepts."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

CONTROLLERS = ("flc", "oflc", "adaptive")  # sinus_ftc_controller.controller_node.CONTROLLERS
MODES = ("lockstep", "realtime")
# Nodes --kill may take down, and those --restart-after may start again. The loop is
# built to go on safely without each: the controller falls back to the FLC without the
# observer and holds without the master; the plant brakes without the controller; the
# others report STALE without the plant; a killed recorder leaves a recoverable bag.
# A restarted plant would start the robot over and a restarted recorder would need a
# second bag, so those two stay down.
KILLABLE = ("diagnosis", "controller", "master", "plant", "recorder")
RESTARTABLE = ("diagnosis", "controller", "master")
# --inject KIND:TOPIC@T[+D]: the injector node's name per kind (sinus_bringup.run.injector).
INJECTOR_NAMES = {"rogue": "rogue", "bad": "fuzzer"}


@dataclass(frozen=True)
class RunOptions:
    scenario: str
    controller: str
    duration_s: float | None
    out: Path
    mode: str = "lockstep"
    observer: str = "ts_rflo"
    seed: int = 0
    rate_hz: float = 500.0
    quiet: bool = False
    params_file: Path | None = None  # per-node parameter overrides (YAML)
    master_netns: str | None = None  # run the master console in this network namespace
    kill_node: str | None = None  # SIGKILL this node at kill_at_s of run time
    kill_at_s: float | None = None
    restart_after_s: float | None = None  # and start it again this much later
    # --inject: (kind, topic, at_s, for_s or None) each; see sinus_bringup.run.injector
    injections: tuple[tuple[str, str, float, float | None], ...] = ()
    layout: str = "per-node"  # run.graph.LAYOUTS: which nodes share a process
    # Real time: the loop's processes run SCHED_FIFO at this priority (the master's one
    # above, the recorder's ten below: run.launch.process_priority); 0: normal
    # scheduling; None: DEFAULT_RT_PRIORITY in the layouts of RT_LAYOUTS, else 0.
    rt_priority: int | None = None
    live_port: int = 0  # serve the recorded topics at ws://localhost:PORT (0: no live view)

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"

    @property
    def effective_rt_priority(self) -> int:
        """The SCHED_FIFO priority the loop's processes ask for (0: normal scheduling)."""
        if self.lockstep:
            return 0
        if self.rt_priority is not None:
            return self.rt_priority
        return DEFAULT_RT_PRIORITY if self.layout in RT_LAYOUTS else 0

    @property
    def observer_based(self) -> bool:
        """The controller reads the diagnosis node's estimates (oflc, adaptive, a plug-in
        law that says so)."""
        from sinus_ftc_controller.plugins import uses_estimates

        return uses_estimates(self.controller)


RT_PRIORITY_MAX = 98  # SCHED_FIFO is 1-99; the kernel's own threads keep 99
DEFAULT_RT_PRIORITY = 40
# Where real-time scheduling is the default: the layouts whose loop fits one core. Per
# node or composed, the graph needs about two cores at 500 Hz; at a real-time priority
# it then starved the recorder (benchmark perf, per-node: 40,341 messages lost).
RT_LAYOUTS = ("loop",)


def rt_priority(text: str) -> int:
    """An --rt-priority value: 0 (off) to RT_PRIORITY_MAX - 1 (the master runs one above)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value < RT_PRIORITY_MAX:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0 .. {RT_PRIORITY_MAX - 1}")
    return value


def add_rt_priority_argument(parser: argparse.ArgumentParser) -> None:
    """`--rt-priority`, as every command that runs the graph in real time takes it."""
    parser.add_argument(
        "--rt-priority",
        type=rt_priority,
        default=None,
        metavar="N",
        help="real time: run the loop's processes SCHED_FIFO at priority N (the master "
        "N+1, the recorder N-10), as a control loop's thread is; 0: normal scheduling. "
        "Needs CAP_SYS_NICE (root or an rtprio limit); without it the nodes say so and "
        f"run normally (default {DEFAULT_RT_PRIORITY} in --layout "
        f"{', '.join(RT_LAYOUTS)}, where the loop fits one core; 0 otherwise)",
    )


def add_layout_argument(parser: argparse.ArgumentParser) -> None:
    """`--layout`, as every command that runs the graph takes it."""
    from sinus_bringup.run.graph import DEFAULT_LAYOUT, LAYOUTS

    groups = "; ".join(
        f"{layout}: " + " ".join("+".join(nodes) for _, nodes in LAYOUTS[layout])
        for layout in LAYOUTS
    )
    parser.add_argument(
        "--layout",
        default=DEFAULT_LAYOUT,
        choices=tuple(LAYOUTS),
        help=f"which nodes share a process ({groups}); the same nodes and topics in each",
    )
