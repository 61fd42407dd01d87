"""Benchmarks that write JSON (and a readable Markdown table).

    ./env.sh python -m sinus_bringup.benchmark fdi --out DIR [--seeds N] [--jobs J]

`fdi`: every fault scenario of the catalogue and the normal scenario, over N seeds, in
lock-step. Each scenario and seed runs through the whole graph once (FLC in the loop, the
diagnosis node with the default observer); every observer is then scored on the same
recorded inputs by replaying the diagnosis core on the bag (the observers are not in the
control loop, so what they would have computed in the graph is exactly this, and the
benchmark checks that for the in-graph observer). Runs already in DIR are reused, so an
interrupted benchmark resumes. Writes DIR/fdi.json and DIR/fdi.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from sinus_fdi_observer.model import load_model
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.pipeline import build_core, replay
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.plant_node import default_plant_file

from sinus_bringup import scenario_files
from sinus_bringup.fdi_score import (
    estimates_from_steps,
    events_from_steps,
    load_recording,
    score,
)

NORMAL = "normal"
NOT_FDI = ("multisine", "identification_access", "steps")  # identification, step response


def fdi_scenarios() -> list[str]:
    return [s for s in scenario_files.available() if s not in NOT_FDI]


def run_once(
    scenario: str, seed: int, out: Path, duration: float | None, observer: str
) -> dict[str, Any]:
    """One graph run (a subprocess of the orchestration script), or the one already there."""
    summary_file = out / "summary.json"
    if summary_file.is_file():
        summary = dict(json.loads(summary_file.read_text()))
        if summary.get("lost", 1) == 0:
            return summary
        # A run that lost messages is not a measurement: run it again.
    if out.exists():
        shutil.rmtree(out)  # an interrupted or damaged run: start it again
    command = [
        sys.executable,
        "-m",
        "sinus_bringup.scenario",
        "--scenario",
        scenario,
        "--controller",
        "flc",
        "--observer",
        observer,
        "--seed",
        str(seed),
        "--out",
        str(out),
        "--quiet",
    ]
    if duration is not None:
        command += ["--duration", str(duration)]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0 or not summary_file.is_file():
        raise RuntimeError(
            f"run {scenario} seed {seed} failed (exit {result.returncode}):\n"
            + (result.stderr or result.stdout)[-2000:]
        )
    summary = dict(json.loads(summary_file.read_text()))
    if summary["lost"] != 0:
        raise RuntimeError(
            f"run {scenario} seed {seed} lost {summary['lost']} messages "
            f"({summary['lost_per_topic']}); see {out / 'logs'}"
        )
    return summary


def score_observers(bag: Path, observers: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    rec = load_recording(bag)
    nominal = load_plant_params(default_plant_file())
    settings = default_settings_path()
    identified = load_model_default()
    results = {}
    for name in observers:
        core = build_core(name, settings, None, nominal, identified=identified)
        steps = replay(
            core, rec.stamps, rec.measured, rec.measured_velocity, rec.measured_effort, rec.commands
        )
        results[name] = score(rec, events_from_steps(steps), estimates_from_steps(steps))
    if rec.diagnostics is not None:
        results["_graph"] = score(rec, rec.diagnostics, rec.estimates)
    return results


_MODEL_CACHE: dict[str, Any] = {}


def load_model_default() -> Any:
    from sinus_fdi_observer.model import default_model_path

    if "model" not in _MODEL_CACHE:
        _MODEL_CACHE["model"] = load_model(default_model_path())
    return _MODEL_CACHE["model"]


def _median(values: list[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def aggregate(per_run: list[dict[str, Any]], observer: str) -> dict[str, Any]:
    faults = [f for r in per_run for f in r["observers"][observer]["faults"]]
    normal = [r for r in per_run if r["scenario"] == NORMAL]
    detected = [f for f in faults if f["detected_s"] is not None]
    abrupt = [f for f in detected if f["profile"] == "abrupt"]
    delays = [f["detection_delay_ms"] for f in detected]
    abrupt_delays = [f["detection_delay_ms"] for f in abrupt]
    ident_delays = [
        f["identification_delay_ms"] for f in faults if f["identification_delay_ms"] is not None
    ]
    nrmse = [f["estimate_nrmse"] for f in faults if f.get("estimate_nrmse") is not None]
    by_kind: dict[str, dict[str, int]] = {}
    for f in faults:
        k = by_kind.setdefault(f["kind"], {"faults": 0, "detected": 0, "identified_correctly": 0})
        k["faults"] += 1
        k["detected"] += f["detected_s"] is not None
        k["identified_correctly"] += bool(f["identified_correctly"])
    return {
        "faults": len(faults),
        "detected": len(detected),
        "identified_correctly": sum(bool(f["identified_correctly"]) for f in faults),
        "detection_delay_ms": {
            "median": _median(delays),
            "max": max(delays) if delays else None,
        },
        "abrupt_detection_delay_ms": {
            "median": _median(abrupt_delays),
            "max": max(abrupt_delays) if abrupt_delays else None,
            "faults": len([f for f in faults if f["profile"] == "abrupt"]),
        },
        "identification_delay_ms": {
            "median": _median(ident_delays),
            "max": max(ident_delays) if ident_delays else None,
        },
        "false_alarms": sum(r["observers"][observer]["false_alarms"] for r in normal),
        "false_alarms_all_runs": sum(r["observers"][observer]["false_alarms"] for r in per_run),
        "normal_runs": len(normal),
        "fault_estimate_rmse": (sum(nrmse) / len(nrmse)) if nrmse else None,
        "fault_estimate_rmse_definition": (
            "mean over faults (noise kinds excluded) of RMS(estimate - truth) / RMS(truth) "
            "on the faulty joint's channel from onset to the end of the run"
        ),
        "by_kind": by_kind,
    }


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown(report: dict[str, Any]) -> str:
    lines = [
        "# FDI benchmark",
        "",
        f"{report['runs']} runs: scenarios {', '.join(report['scenarios'])}; "
        f"seeds {report['seeds']}; lock-step; FLC in the loop; "
        f"{report['runs_reused']} runs reused from an earlier invocation, the others took "
        f"{report['wall_time_s']:.0f} s of wall time.",
        "",
        "| observer | faults | detected | identified correctly | delay median / max [ms] "
        "| abrupt delay median / max [ms] | identification delay median / max [ms] "
        "| false alarms (normal runs) | false alarms (all runs) | fault estimate NRMSE |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, o in report["observers"].items():
        d, a, i = (
            o["detection_delay_ms"],
            o["abrupt_detection_delay_ms"],
            o["identification_delay_ms"],
        )
        lines.append(
            f"| {name} | {o['faults']} | {o['detected']} | {o['identified_correctly']} "
            f"| {_fmt(d['median'])} / {_fmt(d['max'])} | {_fmt(a['median'])} / {_fmt(a['max'])} "
            f"| {_fmt(i['median'])} / {_fmt(i['max'])} "
            f"| {o['false_alarms']} in {o['normal_runs']} | {o['false_alarms_all_runs']} "
            f"| {_fmt(o['fault_estimate_rmse'], 3)} |"
        )
    lines += ["", "Per fault kind (detected / identified correctly / injected):", ""]
    kinds = sorted({k for o in report["observers"].values() for k in o["by_kind"]})
    lines.append("| kind | " + " | ".join(report["observers"]) + " |")
    lines.append("|---|" + "---|" * len(report["observers"]))
    for kind in kinds:
        cells = []
        for o in report["observers"].values():
            k = o["by_kind"].get(kind, {"faults": 0, "detected": 0, "identified_correctly": 0})
            cells.append(f"{k['detected']} / {k['identified_correctly']} / {k['faults']}")
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"The in-graph observer ({report['graph_observer']}) scored from the bag's "
        f"/diagnostics equals its offline replay in {report['graph_consistent_runs']} of "
        f"{report['runs']} runs.",
        "",
        report["observers"][next(iter(report["observers"]))]["fault_estimate_rmse_definition"],
        "",
    ]
    return "\n".join(lines)


def _profiles(scenario: str) -> dict[int, str]:
    sc = scenario_files.load(scenario)
    return {i: str(f.profile) for i, f in enumerate(sc.faults)}


def benchmark_fdi(args: argparse.Namespace) -> int:
    out: Path = args.out
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    scenarios = args.scenarios or fdi_scenarios()
    for name in scenarios:
        scenario_files.load(name)  # a bad scenario stops here, before any run
    matrix = [(s, seed) for s in scenarios for seed in range(args.seeds)]
    observers = tuple(args.observers)
    print(
        f"[fdi] {len(matrix)} runs ({len(scenarios)} scenarios x {args.seeds} seeds), "
        f"{args.jobs} at a time; observers {', '.join(observers)}",
        flush=True,
    )
    start = time.monotonic()
    done = 0
    results: dict[tuple[str, int], dict[str, Any]] = {}

    reused = 0

    def one(item: tuple[str, int]) -> tuple[tuple[str, int], dict[str, Any]]:
        nonlocal reused
        scenario, seed = item
        duration = args.normal_duration if scenario == NORMAL else None
        run_dir = runs_dir / f"{scenario}_seed{seed}"
        if (run_dir / "summary.json").is_file():
            reused += 1
        summary = run_once(scenario, seed, run_dir, duration, args.graph_observer)
        return item, {"summary": summary, "bag": run_dir / "bag"}

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for item, res in pool.map(one, matrix):
            results[item] = res
            done += 1
            elapsed = time.monotonic() - start
            eta = elapsed / done * (len(matrix) - done)
            print(
                f"[fdi] graph {done}/{len(matrix)} {item[0]} seed {item[1]} "
                f"({elapsed:.0f} s, about {eta:.0f} s left)",
                flush=True,
            )
    graph_wall = time.monotonic() - start
    per_run = []
    consistent = 0
    for k, (scenario, seed) in enumerate(matrix):
        res = results[(scenario, seed)]
        scored = score_observers(res["bag"], observers)
        profiles = _profiles(scenario)
        for name in observers:
            for f in scored[name]["faults"]:
                f["profile"] = profiles.get(f["id"], "abrupt")
        graph = scored.pop("_graph", None)
        mine = scored.get(args.graph_observer)
        if graph is not None and mine is not None:
            keys = ("detected_s", "identified_s", "identified_as", "identified_joint")
            same = [[f[x] for x in keys] for f in graph["faults"]] == [
                [f[x] for x in keys] for f in mine["faults"]
            ] and graph["false_alarms"] == mine["false_alarms"]
            consistent += same
        per_run.append(
            {
                "scenario": scenario,
                "seed": seed,
                "tip_error_mm": res["summary"]["tip_error_mm"],
                "observers": scored,
            }
        )
        print(f"[fdi] scored {k + 1}/{len(matrix)} {scenario} seed {seed}", flush=True)
    report = {
        "benchmark": "fdi",
        "scenarios": scenarios,
        "seeds": args.seeds,
        "runs": len(matrix),
        "graph_observer": args.graph_observer,
        "graph_consistent_runs": consistent,
        "wall_time_s": graph_wall,
        "runs_reused": reused,
        "observers": {name: aggregate(per_run, name) for name in observers},
        "per_run": per_run,
    }
    (out / "fdi.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "fdi.md").write_text(markdown(report))
    print((out / "fdi.md").read_text())
    print(f"[fdi] wrote {out / 'fdi.json'} and {out / 'fdi.md'}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.benchmark")
    sub = parser.add_subparsers(dest="which", required=True)
    fdi = sub.add_parser("fdi", help="fault detection and identification over the catalogue")
    fdi.add_argument("--out", type=Path, required=True)
    fdi.add_argument("--seeds", type=int, default=10)
    fdi.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    fdi.add_argument("--scenarios", nargs="*", default=None, help="default: the catalogue")
    fdi.add_argument("--observers", nargs="*", default=list(OBSERVERS), choices=OBSERVERS)
    fdi.add_argument("--graph-observer", default="ts_rflo", choices=OBSERVERS)
    fdi.add_argument(
        "--normal-duration",
        type=float,
        default=6.0,
        help="simulated seconds of each normal run [s] (default 6)",
    )
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    try:
        return benchmark_fdi(args)
    except (scenario_files.ScenarioError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; finished runs are kept and reused next time", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
