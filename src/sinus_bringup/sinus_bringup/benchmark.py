"""Benchmarks that write JSON (and a readable Markdown table).

    ./env.sh python -m sinus_bringup.benchmark fdi --out DIR [--seeds N] [--jobs J]
    ./env.sh python -m sinus_bringup.benchmark ftc --out DIR [--seeds N] [--jobs J]
    ./env.sh python -m sinus_bringup.benchmark perf --out DIR [...]
    ./env.sh python -m sinus_bringup.benchmark reliability --out DIR [--cases C ...]

The command; the benchmarks are `sinus_bringup.bench.benchmark` (fdi, ftc),
`sinus_bringup.bench.perf` and `sinus_bringup.bench.reliability`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from sinus_bringup import scenario_files
from sinus_bringup.bench import perf, reliability
from sinus_bringup.bench.benchmark import ENGINE_HELP, ENGINES, benchmark_fdi, benchmark_ftc
from sinus_fdi_observer.plugins import observer_names
from sinus_ftc_controller.plugins import law_names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.benchmark")
    sub = parser.add_subparsers(dest="which", required=True)
    fdi = sub.add_parser("fdi", help="fault detection and identification over the catalogue")
    fdi.add_argument("--out", type=Path, required=True)
    fdi.add_argument("--seeds", type=int, default=10)
    fdi.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    fdi.add_argument("--scenarios", nargs="*", default=None, help="default: the catalogue")
    observers = observer_names()  # the built-ins and the installed plug-ins
    fdi.add_argument("--observers", nargs="*", default=list(observers), choices=observers)
    fdi.add_argument("--graph-observer", default="ts_rflo", choices=observers)
    fdi.add_argument(
        "--normal-duration",
        type=float,
        default=6.0,
        help="simulated seconds of each normal run [s] (default 6)",
    )
    fdi.add_argument("--engine", default="ros", choices=ENGINES, help=ENGINE_HELP)
    ftc = sub.add_parser("ftc", help="the paper's Fig. 24: tip error by controller")
    ftc.add_argument("--out", type=Path, required=True)
    ftc.add_argument("--seeds", type=int, default=10)
    ftc.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    ftc.add_argument("--observer", default="ts_rflo", choices=observers)
    ftc.add_argument(
        "--controllers",
        nargs="*",
        default=None,
        choices=law_names(),
        help="on the faulty scenarios (default: flc, oflc, adaptive and every installed "
        "control-law plug-in)",
    )
    ftc.add_argument("--normal-duration", type=float, default=6.0)
    ftc.add_argument("--engine", default="ros", choices=ENGINES, help=ENGINE_HELP)
    perf.add_arguments(sub.add_parser("perf", help="speed: DDS floor, graph rates, core step"))
    reliability.add_arguments(
        sub.add_parser("reliability", help="safety: kills, intruders, bad input, link faults")
    )
    args = parser.parse_args(argv)
    if args.which == "perf":
        return perf.benchmark_perf(args)
    if args.which == "reliability":
        try:
            return reliability.benchmark_reliability(args)
        except KeyboardInterrupt:
            print("interrupted; the runs so far are in DIR/runs", file=sys.stderr)
            return 130
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    try:
        if args.which == "ftc":
            return benchmark_ftc(args)
        return benchmark_fdi(args)
    except (scenario_files.ScenarioError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; finished runs are kept and reused next time", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
