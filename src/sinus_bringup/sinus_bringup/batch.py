"""The batch engine: a lock-step run in one process, without ROS, for sweeps and Monte Carlo.

    ./env.sh python -m sinus_bringup.batch --scenario actuator_sensor --controller adaptive \\
        [--observer ts_rflo] [--seed N] [--duration T] [--rate HZ] --out DIR

runs the cores the graph's nodes run, in the order the lock-step graph runs them
(`sinus_bringup.engine`: `engine.step.Ring` is one step, `engine.batch.run` a run), and
writes DIR/summary.json (shaped like a graph run's, `engine: batch`) and DIR/arrays.npz
(`engine.batch.ARRAYS`). `--seeds K` runs seeds SEED..SEED+K-1 on `--jobs` processes
into DIR/seed<N>/ and DIR/runs.json; `--compare BAG` writes DIR/compare.json, how far the
run is from a lock-step graph run's bag (`engine.compare.compare_with_bag`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sinus_bringup import scenario_files
from sinus_bringup.analysis.fdi_score import fault_lines
from sinus_bringup.engine.batch import (
    ENGINE,
    BatchResult,
    RunSpec,
    default_jobs,
    refuse_link,
    run,
    run_many,
)
from sinus_bringup.engine.compare import compare_with_bag
from sinus_common.params import ParameterError
from sinus_common.plugins import PluginError
from sinus_fdi_observer.plugins import observer_names
from sinus_ftc_controller.plugins import law_names


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.batch", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--scenario", required=True, help="catalogued name or a YAML path")
    parser.add_argument("--controller", default="flc", choices=law_names())
    parser.add_argument("--observer", default="ts_rflo", choices=observer_names())
    parser.add_argument("--seed", type=int, default=0, help="seed (the first one with --seeds)")
    parser.add_argument(
        "--seeds",
        type=int,
        default=1,
        metavar="K",
        help="Monte Carlo: K runs on seeds SEED..SEED+K-1, into DIR/seed<N>/",
    )
    parser.add_argument(
        "--jobs", type=int, default=default_jobs(), help="processes for --seeds (default 2)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated seconds (default: the scenario's)"
    )
    parser.add_argument("--rate", type=float, default=500.0, help="control rate [Hz]")
    parser.add_argument("--out", type=Path, required=True, help="directory for the results")
    parser.add_argument(
        "--compare", type=Path, default=None, help="a graph run's bag to compare with"
    )
    a = parser.parse_args(argv)
    if a.seeds < 1 or a.jobs < 1:
        parser.error("--seeds and --jobs must be >= 1")
    if a.compare is not None and a.seeds != 1:
        parser.error("--compare needs a single run (no --seeds)")
    if a.duration is not None and a.duration <= 0:
        parser.error("--duration must be positive")
    if not 10.0 <= a.rate <= 5000.0:
        parser.error("--rate must be within 10..5000 Hz")
    return a


def summary_lines(s: Mapping[str, Any], where: Path) -> list[str]:
    """What the command says of a run written to `where`: its tip error, steps and wall
    time, then its faults (`fdi_score.fault_lines`)."""
    tip = s["tip_error_mm"]
    return [
        f"tip error [mm]: min {tip['min']:.3f}  mean {tip['mean']:.3f}  max {tip['max']:.3f}"
        f"  rms {tip['rms']:.3f}; {s['steps']} steps in {s['wall_time_s']:.1f} s; "
        f"wrote {where / 'summary.json'}",
        *fault_lines(s),
    ]


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        refuse_link(scenario_files.load(a.scenario))  # a bad scenario stops here
        if a.seeds > 1:
            return _monte_carlo(a)
        result = run(a.scenario, a.controller, a.observer, a.seed, a.duration, a.rate)
    except (scenario_files.ScenarioError, PluginError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result.save(a.out)
    print("\n".join(summary_lines(result.summary, a.out)))
    if a.compare is not None:
        report = compare_with_bag(result, a.compare)
        (a.out / "compare.json").write_text(json.dumps(report, indent=2) + "\n")
        print(
            f"against {a.compare}: max abs difference {report['max_abs_diff_all']:.3g}, "
            f"bit-identical: {report['all_bit_identical']}, "
            f"diagnoses equal: {report['diagnosis']['equal']}"
        )
    return 0


def _monte_carlo(a: argparse.Namespace) -> int:
    seeds = range(a.seed, a.seed + a.seeds)
    specs = [
        RunSpec(
            a.scenario,
            a.controller,
            a.observer,
            seed,
            a.duration,
            a.rate,
            out=a.out / f"seed{seed}",
        )
        for seed in seeds
    ]
    start = time.monotonic()

    def done(i: int, spec: RunSpec, result: BatchResult) -> None:
        tip = result.summary["tip_error_mm"]
        print(
            f"[batch] seed {spec.seed}: tip error mean {tip['mean']:.3f} mm, max "
            f"{tip['max']:.3f} mm, false alarms {result.summary['false_alarms']} "
            f"({time.monotonic() - start:.0f} s)",
            flush=True,
        )

    results = run_many(specs, a.jobs, on_done=done)
    means = np.array([r.summary["tip_error_mm"]["mean"] for r in results])
    report = {
        "engine": ENGINE,
        "scenario": results[0].summary["scenario"],
        "controller": a.controller,
        "observer": a.observer,
        "seeds": list(seeds),
        "jobs": a.jobs,
        "wall_time_s": time.monotonic() - start,
        "tip_error_mm_mean": {
            "mean": float(means.mean()),
            "min": float(means.min()),
            "max": float(means.max()),
        },
        "runs": [r.summary for r in results],
    }
    (a.out / "runs.json").write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"[batch] {len(results)} runs in {report['wall_time_s']:.1f} s on {a.jobs} processes; "
        f"mean tip error over seeds {means.mean():.3f} mm; wrote {a.out / 'runs.json'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
