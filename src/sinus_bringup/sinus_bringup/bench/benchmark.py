"""Benchmarks that write JSON (and a readable Markdown table).

    ./env.sh python -m sinus_bringup.benchmark fdi --out DIR [--seeds N] [--jobs J]
    ./env.sh python -m sinus_bringup.benchmark ftc --out DIR [--seeds N] [--jobs J]
    ./env.sh python -m sinus_bringup.benchmark reliability --out DIR [--cases C ...]

`fdi`: every fault scenario of the catalogue and the normal scenario, over N seeds, in
lock-step. Each scenario and seed runs through the whole graph once (FLC in the loop, the
diagnosis node with the default observer); every observer is then scored on the same
recorded inputs by replaying the diagnosis core on the bag (the observers are not in the
control loop, so what they would have computed in the graph is exactly this, and the
benchmark checks that for the in-graph observer). Runs already in DIR are reused, so an
interrupted benchmark resumes. Writes DIR/fdi.json and DIR/fdi.md.

`--engine batch` (fdi, ftc): the same matrix on the in-process batch engine
(`sinus_bringup.batch`, `--jobs` processes), which computes what the lock-step graph
computes without ROS or bags; the reports say which engine made them (`engine`), and the
runs' summaries go to DIR/batch_runs/.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from sinus_bringup import scenario_files
from sinus_bringup.analysis.fdi_score import (
    Recording,
    estimates_from_steps,
    events_from_steps,
    load_recording,
    score,
)
from sinus_bringup.analysis.summary import tip_errors_of_bag
from sinus_bringup.engine import batch
from sinus_bringup.reports.cells import cell, table_head, table_row
from sinus_fdi_observer.model import load_model
from sinus_fdi_observer.pipeline import build_core, replay
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file

NORMAL = "normal"
#: fdi / ftc --engine: the lock-step graph (a subprocess per run, bags) or the batch
#: engine (sinus_bringup.batch: the same cores in process, the same numbers).
ENGINES = ("ros", "batch")
ENGINE_HELP = "ros: the lock-step graph, recorded (default); batch: the in-process engine"
NOT_FDI = ("multisine", "identification_access", "steps")  # identification, step response


def fdi_scenarios() -> list[str]:
    """The catalogue's diagnosis scenarios: not the identification runs, and not the
    master-link cases (communication faults, judged by the reliability report; the batch
    engine does not model the link, so `fdi --engine batch` stopped at link_delay)."""
    return [
        s
        for s in scenario_files.available()
        if s not in NOT_FDI and not scenario_files.load(s).link
    ]


def run_once(
    scenario: str,
    seed: int,
    out: Path,
    duration: float | None,
    observer: str,
    *,
    controller: str = "flc",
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
        controller,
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
    return score_recording(load_recording(bag), observers)


def score_recording(
    rec: Recording, observers: tuple[str, ...], *, in_loop: str | None = None
) -> dict[str, dict[str, Any]]:
    """Every observer scored on a run's recorded inputs (a replay of its diagnosis core),
    and the run's own diagnosis as "_graph". `in_loop`: the observer that ran in the
    loop of a batch run, scored from the run itself (its replay computes the same)."""
    nominal = load_plant_params(default_plant_file())
    settings = default_settings_path()
    identified = load_model_default()
    results = {}
    for name in observers:
        if name == in_loop and rec.diagnostics is not None:
            results[name] = score(rec, rec.diagnostics, rec.estimates)
            continue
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
    return cell(value, digits, bools=False)


def markdown(report: dict[str, Any]) -> str:
    lines = [
        "# FDI benchmark",
        "",
        f"{report['runs']} runs: scenarios {', '.join(report['scenarios'])}; "
        f"seeds {report['seeds']}; lock-step ({report.get('engine', 'ros')} engine); "
        "FLC in the loop; "
        f"{report['runs_reused']} runs reused from an earlier invocation, the others took "
        f"{report['wall_time_s']:.0f} s of wall time.",
        "",
        *table_head(
            "observer",
            "faults",
            "detected",
            "identified correctly",
            "delay median / max [ms]",
            "abrupt delay median / max [ms]",
            "identification delay median / max [ms]",
            "false alarms (normal runs)",
            "false alarms (all runs)",
            "fault estimate NRMSE",
        ),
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
    lines += table_head("kind", *report["observers"])
    for kind in kinds:
        cells = []
        for o in report["observers"].values():
            k = o["by_kind"].get(kind, {"faults": 0, "detected": 0, "identified_correctly": 0})
            cells.append(f"{k['detected']} / {k['identified_correctly']} / {k['faults']}")
        lines.append(table_row(kind, *cells))
    consistency = (
        f"The in-graph observer ({report['graph_observer']}) scored from the bag's "
        f"/diagnostics equals its offline replay in {report['graph_consistent_runs']} of "
        f"{report['runs']} runs."
    )
    if report.get("engine") == "batch":
        consistency = (
            f"Batch engine: the in-loop observer ({report['graph_observer']}) is scored "
            "from its own runs, the others on replays of their recorded inputs."
        )
    lines += [
        "",
        consistency,
        "",
        report["observers"][next(iter(report["observers"]))]["fault_estimate_rmse_definition"],
        "",
    ]
    return "\n".join(lines)


def _batch_spec(
    args: argparse.Namespace, scenario: str, controller: str, observer: str, seed: int, name: str
) -> batch.RunSpec:
    """A benchmark's batch run: the scenario's own duration (but --normal-duration for the
    normal one), its summary in DIR/batch_runs/NAME, no arrays saved."""
    duration = args.normal_duration if scenario == NORMAL else None
    out = args.out / "batch_runs" / name
    return batch.RunSpec(scenario, controller, observer, seed, duration, out=out, save_arrays=False)


def _batch_progress(
    tag: str, specs: list[batch.RunSpec], *, controllers: bool = False
) -> Callable[..., None]:
    """`run_many`'s on_done: "[TAG] batch I/N SCENARIO [CONTROLLER] seed S (T s)", the
    controller named if `controllers` (where it varies), T from now."""
    start = time.monotonic()

    def done(i: int, spec: batch.RunSpec, _result: batch.BatchResult) -> None:
        what = f"{spec.scenario} {spec.controller}" if controllers else spec.scenario
        print(
            f"[{tag}] batch {i + 1}/{len(specs)} {what} seed {spec.seed} "
            f"({time.monotonic() - start:.0f} s)",
            flush=True,
        )

    return done


def _batch_scores(
    result: batch.BatchResult, observers: tuple[str, ...], in_loop: str
) -> dict[str, dict[str, Any]]:
    """`score_recording` of a batch run (in its worker process)."""
    return score_recording(result.recording(), observers, in_loop=in_loop)


def fdi_batch_runs(
    args: argparse.Namespace, matrix: list[tuple[str, int]], observers: tuple[str, ...]
) -> dict[tuple[str, int], dict[str, Any]]:
    """The FDI matrix on the batch engine (`batch.run_many`, `args.jobs` processes): per
    run its summary (also in DIR/batch_runs/) and every observer's scores."""
    specs = [
        _batch_spec(args, scenario, "flc", args.graph_observer, seed, f"{scenario}_seed{seed}")
        for scenario, seed in matrix
    ]
    analyse = functools.partial(_batch_scores, observers=observers, in_loop=args.graph_observer)
    runs = batch.run_many(specs, args.jobs, analyse=analyse, on_done=_batch_progress("fdi", specs))
    return {
        item: {"summary": r.summary, "scored": r.extra}
        for item, r in zip(matrix, runs, strict=True)
    }


def _profiles(scenario: str) -> dict[int, str]:
    sc = scenario_files.load(scenario)
    return {i: str(f.profile) for i, f in enumerate(sc.faults)}


def score_matrix(
    matrix: list[tuple[str, int]],
    results: dict[tuple[str, int], dict[str, Any]],
    observers: tuple[str, ...],
    graph_observer: str,
) -> tuple[list[dict[str, Any]], int]:
    """Every run of the FDI matrix scored for every observer (each fault with its onset
    profile), and how many runs' in-graph diagnosis the replay of `graph_observer` matched."""
    per_run = []
    consistent = 0
    for k, (scenario, seed) in enumerate(matrix):
        res = results[(scenario, seed)]
        scored = res["scored"] if "scored" in res else score_observers(res["bag"], observers)
        profiles = _profiles(scenario)
        for name in observers:
            for f in scored[name]["faults"]:
                f["profile"] = profiles.get(f["id"], "abrupt")
        graph = scored.pop("_graph", None)
        mine = scored.get(graph_observer)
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
    return per_run, consistent


def benchmark_fdi(args: argparse.Namespace) -> int:
    out: Path = args.out
    runs_dir = out / "runs"
    (runs_dir if args.engine == "ros" else out).mkdir(parents=True, exist_ok=True)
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

    if args.engine == "batch":
        results = fdi_batch_runs(args, matrix, observers)
    else:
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
    per_run, consistent = score_matrix(matrix, results, observers, args.graph_observer)
    report = {
        "benchmark": "fdi",
        "engine": args.engine,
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


# The paper's Fig. 24: tip position error min / mean / max [mm].
PAPER_FIG24 = {
    ("normal", "adaptive"): (1.8, 2.3, 3.6),
    ("faulty", "adaptive"): (0.8, 2.45, 7.1),
    ("faulty", "oflc"): (6.0, 8.4, 20.0),
    ("faulty", "flc"): (7.3, 35.0, 72.0),
}
FTC_FAULTY = ("actuator", "sensor", "actuator_sensor")
FTC_CONTROLLERS = ("flc", "oflc", "adaptive")


def ftc_controllers() -> tuple[str, ...]:
    """The FTC benchmark's controllers by default: the built-ins and every installed
    control-law plug-in (scored beside them)."""
    from sinus_ftc_controller.plugins import law_names

    return FTC_CONTROLLERS + tuple(c for c in law_names() if c not in FTC_CONTROLLERS)


def ftc_figure(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['scenario']}\n{r['controller']}" for r in rows]
    means = [r["tip_error_mm"]["mean"] for r in rows]
    lows = [r["tip_error_mm"]["mean"] - r["tip_error_mm"]["min"] for r in rows]
    highs = [r["tip_error_mm"]["max"] - r["tip_error_mm"]["mean"] for r in rows]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    colors = {"flc": "tab:red", "oflc": "tab:orange", "adaptive": "tab:green"}
    ax.bar(
        range(len(rows)),
        means,
        yerr=[lows, highs],
        capsize=4,
        color=[colors.get(r["controller"], "tab:blue") for r in rows],
    )
    ax.set_xticks(range(len(rows)), labels, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("tip position error [mm] (bar: mean; whiskers: min, max)")
    ax.set_title("Tip error by condition and controller (cf. the paper's Fig. 24)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _batch_tip_errors(result: batch.BatchResult) -> Any:
    """A batch run's per-step tip error [m] (in its worker process)."""
    return result.arrays["tip_error"]


def ftc_batch_runs(
    args: argparse.Namespace, matrix: list[tuple[str, str, int]]
) -> dict[tuple[str, str, int], Any]:
    """The FTC matrix on the batch engine (`batch.run_many`, `args.jobs` processes): per
    run the per-step tip error [m] (the summaries in DIR/batch_runs/)."""
    specs = [
        _batch_spec(
            args, scenario, controller, args.observer, seed, f"{scenario}_{controller}_seed{seed}"
        )
        for scenario, controller, seed in matrix
    ]
    progress = _batch_progress("ftc", specs, controllers=True)
    runs = batch.run_many(specs, args.jobs, analyse=_batch_tip_errors, on_done=progress)
    return {item: r.extra for item, r in zip(matrix, runs, strict=True)}


def ftc_rows(
    cells: list[tuple[str, str]], tip_errors: dict[tuple[str, str, int], Any], seeds: int
) -> list[dict[str, Any]]:
    """Per (scenario, controller): the tip error [mm] over seeds and time, beside the
    paper's Fig. 24."""
    import numpy as np

    rows = []
    for scenario, controller in cells:
        errors = np.concatenate(
            [1000.0 * tip_errors[(scenario, controller, seed)] for seed in range(seeds)]
        )
        condition = "normal" if scenario == NORMAL else "faulty"
        paper = PAPER_FIG24.get((condition, controller))
        rows.append(
            {
                "condition": condition,
                "scenario": scenario,
                "controller": controller,
                "tip_error_mm": {
                    "min": float(errors.min()),
                    "mean": float(errors.mean()),
                    "max": float(errors.max()),
                },
                "paper_fig24_mm": (
                    None if paper is None else dict(zip(("min", "mean", "max"), paper, strict=True))
                ),
                "samples": int(errors.size),
            }
        )
    return rows


def ftc_markdown(report: dict[str, Any]) -> str:
    """ftc.md: the rows of the FTC report as a table."""
    intro = (
        f"Lock-step ({report['engine']} engine), seeds 0-{report['seeds'] - 1}, observer "
        f"{report['observer']}; tip error over seeds and time, mm."
    )
    lines = ["# FTC benchmark (the paper's Fig. 24)", "", intro, ""]
    lines += table_head(
        "condition", "scenario", "controller", "min", "mean", "max", "paper min / mean / max"
    )
    for r in report["rows"]:
        t, p = r["tip_error_mm"], r["paper_fig24_mm"]
        paper_text = "-" if p is None else f"{p['min']} / {p['mean']} / {p['max']}"
        minimum, mean, maximum = (f"{t[k]:.3f}" for k in ("min", "mean", "max"))
        row = (r["condition"], r["scenario"], r["controller"], minimum, mean, maximum, paper_text)
        lines.append(table_row(*row))
    return "\n".join(lines) + "\n"


def benchmark_ftc(args: argparse.Namespace) -> int:
    out: Path = args.out
    runs_dir = out / "runs"
    (runs_dir if args.engine == "ros" else out).mkdir(parents=True, exist_ok=True)
    controllers = tuple(getattr(args, "controllers", None) or ftc_controllers())
    cells = [("normal", "adaptive")] + [(s, c) for s in FTC_FAULTY for c in controllers]
    matrix = [(s, c, seed) for s, c in cells for seed in range(args.seeds)]
    print(f"[ftc] {len(matrix)} runs, {args.jobs} at a time", flush=True)
    start = time.monotonic()

    def one(item: tuple[str, str, int]) -> tuple[tuple[str, str, int], Path]:
        scenario, controller, seed = item
        run_dir = runs_dir / f"{scenario}_{controller}_seed{seed}"
        duration = args.normal_duration if scenario == NORMAL else None
        run_once(scenario, seed, run_dir, duration, args.observer, controller=controller)
        return item, run_dir / "bag"

    if args.engine == "batch":
        tip_errors = ftc_batch_runs(args, matrix)
    else:
        bags: dict[tuple[str, str, int], Path] = {}
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for done, (item, bag) in enumerate(pool.map(one, matrix), start=1):
                bags[item] = bag
                print(
                    f"[ftc] {done}/{len(matrix)} {item[0]} {item[1]} seed {item[2]} "
                    f"({time.monotonic() - start:.0f} s)",
                    flush=True,
                )
        tip_errors = {item: tip_errors_of_bag(bag) for item, bag in bags.items()}
    rows = ftc_rows(cells, tip_errors, args.seeds)
    report = {
        "benchmark": "ftc",
        "engine": args.engine,
        "seeds": args.seeds,
        "observer": args.observer,
        "controllers": list(controllers),
        "rows": rows,
        "wall_time_s": time.monotonic() - start,
    }
    (out / "ftc.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "ftc.md").write_text(ftc_markdown(report))
    ftc_figure(rows, out / "ftc.png")
    print((out / "ftc.md").read_text())
    print(f"[ftc] wrote {out / 'ftc.json'}, {out / 'ftc.md'} and {out / 'ftc.png'}", flush=True)
    return 0
