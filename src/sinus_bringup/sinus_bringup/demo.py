"""`make demo`: the sinus-access manoeuvre under classical FLC, in lock-step, recorded.

Prints a short table of the run and the bag's path, then writes the run's report
(`sinus_bringup.report`: the paper-style figures and RUN_DIR/report/index.html) and
says where its index is.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from sinus_bringup.analysis.reanalyze import error_line
from sinus_bringup.record.bag_io import BagError
from sinus_bringup.record.live import add_live_argument
from sinus_bringup.reports.report import build_report
from sinus_bringup.run.coordinator import run_scenario
from sinus_bringup.run.options import RunOptions, add_layout_argument
from sinus_bringup.run.processes import OrchestrationError


def table(summary: dict[str, Any]) -> str:
    tip = summary["tip_error_mm"]
    messages = sum(summary["messages"].values())
    rows = [
        (
            "scenario / controller / mode",
            f"{summary['scenario']} / {summary['controller']} / {summary['mode']}",
        ),
        (
            "tip error min / mean / max [mm]",
            f"{tip['min']:.3f} / {tip['mean']:.3f} / {tip['max']:.3f}",
        ),
        ("tip error RMS [mm]", f"{tip['rms']:.3f}"),
        (
            "simulated time [s]",
            f"{summary['duration_s']:.2f} ({summary['steps']} steps at {summary['rate_hz']:g} Hz)",
        ),
        ("wall time [s]", f"{summary['wall_time_s']:.2f}"),
        ("messages recorded", f"{messages} on {len(summary['messages'])} topics"),
        ("messages lost", str(summary["lost"])),
        ("bag", summary["bag"]),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k.ljust(width)}  {v}" for k, v in rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.demo", description=__doc__)
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds")
    parser.add_argument("--out", type=Path, default=None, help="run directory")
    add_layout_argument(parser)
    add_live_argument(parser, "the run live")
    args = parser.parse_args(argv)
    workspace = Path(os.environ.get("SINUS_WS", "."))
    out = args.out or workspace / "bags" / time.strftime("demo_%Y%m%d_%H%M%S")
    opts = RunOptions(
        scenario="normal",
        controller="flc",
        duration_s=args.duration,
        out=out,
        layout=args.layout,
        live_port=args.live,
    )
    if args.live:
        print(f"live view: ws://localhost:{args.live} (Foxglove: Open connection)", flush=True)
    try:
        summary = run_scenario(opts)
    except OrchestrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print("\nsinus-access manoeuvre, classical feedback-linearization control (eq. 33)")
    print(table(summary))
    print(f"\nsummary: {out / 'summary.json'}")
    print("writing the run's report (figures in the paper's style) ...", flush=True)
    try:
        index = build_report([out], out / "report", say=lambda _text: None)
    except (BagError, OSError, ValueError, yaml.YAMLError) as exc:
        print(f"error: the run's report: {error_line(exc)}", file=sys.stderr)
        return 1
    print(f"report: {index} (open it in a browser)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
