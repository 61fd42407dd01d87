"""Run one scenario: every node as its own process, recorded to an MCAP bag.

    ./env.sh python -m sinus_bringup.scenario --scenario normal --controller flc \
        --duration 20 --out bags/normal_flc [--mode lockstep|realtime] [--seed N] [--rate HZ]

Starts the recorder and the nodes (the executables `ros2 run` starts) in a ROS domain of
their own, waits until the graph is connected, runs, stops every process with SIGINT,
checks their exit codes, and writes DIR/bag/ and DIR/summary.json. The command; the run
itself is `sinus_bringup.run.coordinator.Run`.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from sinus_bringup import scenario_files
from sinus_bringup.analysis.fdi_score import fault_lines
from sinus_bringup.analysis.realtime import realtime_line
from sinus_bringup.analysis.summary import tip_error_text
from sinus_bringup.record.live import add_live_argument
from sinus_bringup.run.coordinator import Run, discard_unstarted
from sinus_bringup.run.options import (
    INJECTOR_NAMES,
    KILLABLE,
    MODES,
    RESTARTABLE,
    RunOptions,
    add_layout_argument,
    add_rt_priority_argument,
)
from sinus_bringup.run.processes import OrchestrationError
from sinus_common import contract
from sinus_fdi_observer.plugins import observer_names
from sinus_ftc_controller.plugins import law_names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.scenario", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--scenario", required=True, help="catalogued name or a YAML path")
    parser.add_argument(
        "--controller",
        default="flc",
        choices=law_names(),
        help="the control law (built-in or an installed plug-in)",
    )
    parser.add_argument(
        "--observer",
        default="ts_rflo",
        choices=observer_names(),
        help="the diagnosis node's observer (built-in or an installed plug-in)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds (default: the scenario's duration_s)",
    )
    parser.add_argument("--out", type=Path, required=True, help="run directory to create")
    parser.add_argument("--mode", default="lockstep", choices=MODES)
    add_layout_argument(parser)
    add_rt_priority_argument(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=500.0, help="control rate [Hz]")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument(
        "--params",
        type=Path,
        default=None,
        metavar="FILE",
        help="YAML of per-node parameter overrides, {node: {parameter: value}}",
    )
    parser.add_argument(
        "--master-netns",
        metavar="NS",
        default=None,
        help="run the master console in network namespace NS (ip netns), the rest here; "
        "DDS then discovers over the subnet (see sinus_bringup.run.two_hosts)",
    )
    parser.add_argument(
        "--kill",
        metavar="NODE@T",
        default=None,
        help=f"SIGKILL node NODE ({', '.join(KILLABLE)}) at T s of run time "
        "(simulated in lock-step); with its process, so in --layout composed with the "
        "nodes it shares a process with",
    )
    parser.add_argument(
        "--inject",
        metavar="KIND:TOPIC@T[+D]",
        action="append",
        default=[],
        help="from T s of run time (for D s), a node publishes on TOPIC: KIND rogue "
        "(plausible messages from an unexpected node) or bad (malformed ones); "
        "may be given more than once",
    )
    add_live_argument(parser, "every recorded topic, live, as the recorder receives it")
    parser.add_argument(
        "--restart-after",
        metavar="S",
        type=float,
        default=None,
        help="start the killed node again S s of run time after the kill",
    )
    return parser


def parse_args(argv: list[str] | None) -> RunOptions:
    parser = build_parser()
    a = parser.parse_args(argv)
    kill_node, kill_at = _parse_kill(parser, a.kill) if a.kill is not None else (None, None)
    if a.restart_after is not None and (kill_node is None or not a.restart_after > 0.0):
        parser.error("--restart-after needs --kill and a positive number of seconds")
    if a.restart_after is not None and kill_node not in RESTARTABLE:
        parser.error(
            f"--restart-after: '{kill_node}' is not restarted (only {', '.join(RESTARTABLE)})"
        )
    injections = tuple(_parse_injection(parser, text) for text in a.inject)
    if a.duration is not None and a.duration <= 0:
        parser.error("--duration must be positive")
    if not 10.0 <= a.rate <= 5000.0:
        parser.error("--rate must be within 10..5000 Hz")
    return RunOptions(
        scenario=a.scenario,
        controller=a.controller,
        observer=a.observer,
        duration_s=a.duration,
        out=a.out,
        mode=a.mode,
        layout=a.layout,
        rt_priority=a.rt_priority,
        seed=a.seed,
        rate_hz=a.rate,
        quiet=a.quiet,
        params_file=a.params,
        master_netns=a.master_netns,
        kill_node=kill_node,
        kill_at_s=kill_at,
        restart_after_s=a.restart_after,
        injections=injections,
        live_port=a.live,
    )


def _parse_injection(
    parser: argparse.ArgumentParser, text: str
) -> tuple[str, str, float, float | None]:
    kind, sep, rest = text.partition(":")
    topic, at_sep, when = rest.partition("@")
    if not sep or not at_sep or kind not in INJECTOR_NAMES:
        parser.error(
            f"--inject {text}: expected KIND:TOPIC@T[+D] with KIND one of "
            f"{', '.join(INJECTOR_NAMES)}, e.g. rogue:/slave/servo_jf@1.0+0.5"
        )
    joints = [t.name for t in contract.ALL_TOPICS if t.msgtype == "sensor_msgs/msg/JointState"]
    if topic not in joints:
        parser.error(f"--inject {text}: {topic} is not a JointState topic ({', '.join(joints)})")
    at_text, plus, for_text = when.partition("+")
    try:
        at_s = float(at_text)
        for_s = float(for_text) if plus else None
    except ValueError:
        parser.error(f"--inject {text}: T and D must be numbers of seconds")
    if not at_s >= 0.0 or (for_s is not None and not for_s > 0.0):
        parser.error(f"--inject {text}: T must not be negative and D must be positive")
    return kind, topic, at_s, for_s


def _parse_kill(parser: argparse.ArgumentParser, text: str) -> tuple[str, float]:
    name, _, at = text.partition("@")
    if name not in KILLABLE:
        parser.error(f"--kill {text}: '{name}' cannot be killed; one of: {', '.join(KILLABLE)}")
    try:
        kill_at = float(at)
    except ValueError:
        parser.error(f"--kill {text}: T must be a number of seconds, e.g. {name}@1.5")
    if not kill_at >= 0.0:
        parser.error(f"--kill {text}: T must not be negative")
    return name, kill_at


def _terminate(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    opts = parse_args(argv)
    created = not opts.out.exists()
    # SIGTERM (a benchmark or CI stopping us) takes the same path as Ctrl-C, so the
    # processes of the run are stopped and none is left behind in the run's domain.
    signal.signal(signal.SIGTERM, _terminate)
    run: Run | None = None
    try:
        run = Run(opts)
        summary = run.execute()
    except scenario_files.ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        discard_unstarted(run, opts.out, created)
        return 2
    except OrchestrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        discard_unstarted(run, opts.out, created)
        return 2 if run is not None and not run.started else 1
    except KeyboardInterrupt:
        print("interrupted; the processes were stopped", file=sys.stderr)
        discard_unstarted(run, opts.out, created)
        return 130
    print(
        f"tip error [mm]: {tip_error_text(summary['tip_error_mm'])}; lost {summary['lost']}; "
        f"bag {summary['bag']}"
    )
    if "realtime" in summary:
        print(realtime_line(summary["realtime"]))
    for line in fault_lines(summary):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
