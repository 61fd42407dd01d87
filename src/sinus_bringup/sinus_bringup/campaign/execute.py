"""One campaign run on an engine, as rows of the results table.

`run_batch(plan)` runs a `plan.RunPlan` on the batch engine (`engine.batch.run`, its
public entry point) and scores it there (`fdi_score.score`, through the engine's
summary); `run_ros(plan, workdir)` runs it through the graph (`python -m
sinus_bringup.scenario` in a process of its own, in a ROS domain of its own) and reads
the same summary from its summary.json. Both go through `rows`, so the table does not
depend on the engine. A run that raises gives its rows with `error` set: the task
never raises, so a campaign goes on past it.

The threshold scale is a diagnosis settings file (`sinus_fdi_observer/config/
diagnosis.yaml`, or the campaign's `settings_file`) with every threshold minimum times the
scale, written once per host into a cache directory named by its content.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from sinus_bringup.campaign.plan import FaultDraw, RunPlan, fault_class_of

#: Threshold minima of a diagnosis settings file: top level and per observer.
SHARED_THRESHOLDS = ("torque_threshold",)
OBSERVER_THRESHOLDS = ("position_threshold", "sensor_threshold", "fault_threshold")


def scaled_settings(scale: float, source: str = "") -> str:
    """The path of a settings file whose thresholds are `scale` times those of `source`
    (empty: the installed diagnosis.yaml); `source` itself for a scale of 1."""
    from sinus_fdi_observer.settings import default_settings_path, read_settings

    path = Path(source) if source else default_settings_path()
    if scale == 1.0:
        return source
    data = read_settings(path)
    for key in SHARED_THRESHOLDS:
        data[key] = [float(v) * scale for v in data[key]]
    for section in data.get("observers", {}).values():
        for key in OBSERVER_THRESHOLDS:
            if key in section:
                section[key] = [float(v) * scale for v in section[key]]
    text = (
        f"# {path} with every threshold minimum times {scale!r} (a campaign's "
        "threshold_scale)\n" + yaml.safe_dump(data, sort_keys=True)
    )
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    cache = Path(tempfile.gettempdir()) / "sinus_campaign_settings"
    cache.mkdir(parents=True, exist_ok=True)
    out = cache / f"diagnosis_{digest}.yaml"
    if not out.is_file():
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, out)  # several workers of a host may write it at once
    return str(out)


def diagnosis_overrides(plan: RunPlan) -> dict[str, Any]:
    """The diagnosis node's overrides of a run: the campaign's, with the scaled settings."""
    given = dict(plan.parameters.get("diagnosis", {}))
    settings = scaled_settings(plan.threshold_scale, str(given.get("settings_file", "")))
    if settings:
        given["settings_file"] = settings
    return given


def scenario_of(plan: RunPlan) -> Any:
    """The run as a `scenario_files.Scenario` (the engine's input)."""
    from sinus_bringup import scenario_files

    if plan.scenario != "sampled":
        sc = scenario_files.load(plan.scenario)
        return scenario_files.Scenario(
            **{
                **sc.__dict__,
                "trajectory": plan.trajectory,
                "duration_s": plan.duration_s,
            }
        )
    return scenario_files.Scenario(
        name=f"{plan.campaign}_run{plan.run_id}",
        path=Path(f"<campaign {plan.campaign} run {plan.run_id}>"),
        description=f"campaign {plan.campaign}, run {plan.run_id}",
        trajectory=plan.trajectory,
        duration_s=plan.duration_s,
        faults=plan.fault_specs(),
    )


def scenario_mapping(plan: RunPlan) -> dict[str, Any]:
    """The run as a scenario file's content (what `--engine ros` hands the graph)."""
    sc = scenario_of(plan)
    out: dict[str, Any] = {
        "description": sc.description,
        "trajectory": sc.trajectory,
        "duration_s": sc.duration_s,
        "faults": [f.to_mapping() for f in sc.faults],
    }
    if any(d != 0.0 for d in sc.dither_nm):
        out["dither_nm"] = list(sc.dither_nm)
    if sc.link:
        raise ValueError(f"{plan.scenario}: master-link faults are not campaign faults")
    return out


def check_parameters(plan: RunPlan) -> None:
    """Raise ValueError when the run's node parameters are refused (as the nodes would)."""
    from sinus_bringup.engine.nodes import node_parameters

    p = plan.parameters
    node_parameters(
        p.get("plant"),
        diagnosis_overrides(plan),
        p.get("control"),
        p.get("master"),
        controller=plan.controller,
        observer=plan.observer,
        seed=plan.seed,
        rate_hz=plan.rate_hz,
    )


#: The engine's names of the nodes (`engine.nodes`) -> the graph's (`run.parameters`).
GRAPH_NODE = {
    "plant": "plant",
    "diagnosis": "diagnosis",
    "control": "controller",
    "master": "master",
}


def graph_overrides(plan: RunPlan) -> dict[str, dict[str, Any]]:
    """The run's node-parameter overrides as the scenario command's `--params` file takes
    them (the graph names the control node `controller`)."""
    overrides = {GRAPH_NODE[k]: dict(v) for k, v in plan.parameters.items() if v}
    diagnosis = diagnosis_overrides(plan)
    if diagnosis:
        overrides["diagnosis"] = diagnosis
    return overrides


def run_batch(plan_dict: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The rows of one run on the batch engine (a Dask task: plain values in and out)."""
    plan = RunPlan.from_dict(plan_dict)
    start, cpu_start = time.monotonic(), time.process_time()
    try:
        from sinus_bringup.engine.batch import run

        p = plan.parameters
        result = run(
            scenario_of(plan),
            plan.controller,
            plan.observer,
            plan.seed,
            plan.duration_s,
            plan.rate_hz,
            plant=p.get("plant"),
            diagnosis=diagnosis_overrides(plan),
            control=p.get("control"),
            master=p.get("master"),
        )
        summary: dict[str, Any] | None = result.summary
        error = None
    except Exception as exc:  # a run that raises is a row, not the campaign's end
        summary, error = None, _error_text(exc)
    return rows(
        plan,
        summary,
        error,
        time.monotonic() - start,
        engine="batch",
        cpu_s=time.process_time() - cpu_start,
    )


def run_ros(plan_dict: Mapping[str, Any], workdir: str) -> list[dict[str, Any]]:
    """The rows of one run through the graph: `python -m sinus_bringup.scenario` on a
    scenario file written for the run, in lock-step, in a ROS domain of its own (the
    command holds one, `sinus_common.domains`); its summary.json is scored as the engine's."""
    plan = RunPlan.from_dict(plan_dict)
    start = time.monotonic()
    run_dir = Path(workdir) / f"run{plan.run_id:06d}"
    summary: dict[str, Any] | None = None
    error = None
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        scenario = run_dir / "scenario.yaml"
        scenario.write_text(yaml.safe_dump(scenario_mapping(plan), sort_keys=False))
        params = run_dir / "params.yaml"
        params.write_text(yaml.safe_dump(graph_overrides(plan)))
        out = run_dir / "graph"
        cmd = [
            sys.executable,
            "-m",
            "sinus_bringup.scenario",
            "--scenario",
            str(scenario),
            "--controller",
            plan.controller,
            "--observer",
            plan.observer,
            "--seed",
            str(plan.seed),
            "--rate",
            str(plan.rate_hz),
            "--duration",
            str(plan.duration_s),
            "--out",
            str(out),
            "--quiet",
        ]
        if params.read_text().strip() not in ("", "{}"):
            cmd += ["--params", str(params)]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        (run_dir / "scenario.log").write_text(done.stdout + done.stderr)
        if done.returncode != 0:
            tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
            error = f"scenario exited {done.returncode}: {tail}"
        else:
            summary = json.loads((out / "summary.json").read_text())
    except Exception as exc:
        error = _error_text(exc)
    return rows(plan, summary, error, time.monotonic() - start, engine="ros")


def _error_text(exc: BaseException) -> str:
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" (at {Path(where[0].filename).name}:{where[0].lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{at}".replace("\n", " ")


def rows(
    plan: RunPlan,
    summary: Mapping[str, Any] | None,
    error: str | None,
    wall_s: float,
    *,
    engine: str,
    cpu_s: float | None = None,
) -> list[dict[str, Any]]:
    """One row per fault of the run (one row for a run without faults), in the fields of
    `table.COLUMNS`; the scores are `fdi_score.score`'s, read from the summary."""
    base: dict[str, Any] = {
        "campaign": plan.campaign,
        "run_id": plan.run_id,
        "sample": plan.sample,
        "engine": engine,
        "scenario": plan.scenario,
        "controller": plan.controller,
        "observer": plan.observer,
        "seed": plan.seed,
        "threshold_scale": plan.threshold_scale,
        "duration_s": plan.duration_s,
        "trajectory": plan.trajectory,
        "n_faults": len(plan.faults),
        "fault_set": fault_class_of(plan),
        "parameters": json.dumps(plan.parameters, sort_keys=True),
        "error": error,
        "wall_time_s": float(wall_s),
        "cpu_time_s": None if cpu_s is None else float(cpu_s),
    }
    if summary is not None:
        tip = summary["tip_error_mm"]
        base.update(
            false_alarms=int(summary["false_alarms"]),
            tip_error_min_mm=float(tip["min"]),
            tip_error_mean_mm=float(tip["mean"]),
            tip_error_max_mm=float(tip["max"]),
            tip_error_rms_mm=float(tip["rms"]),
        )
    scored = {int(f["id"]): f for f in (summary or {}).get("faults", [])}
    out = []
    faults: list[tuple[int, FaultDraw | None]] = list(enumerate(plan.faults)) or [(-1, None)]
    for index, fault in faults:
        row = dict(base)
        row["fault"] = index
        if fault is None:
            row.update(kind="none", fault_class="none", joint="none", profile="none")
        else:
            from sinus_robot_sim.faults import FAULT_CLASS

            row.update(
                kind=fault.kind,
                fault_class=FAULT_CLASS[fault.kind],
                joint=fault.joint,
                profile=fault.profile,
                onset_s=fault.onset_s,
                magnitude_rel=fault.magnitude_rel,
                magnitude=fault.magnitude,
                ramp_s=fault.ramp_s,
                on_s=fault.on_s,
                off_s=fault.off_s,
            )
            s = scored.get(index)
            if summary is not None:
                # A fault never active in the run (onset past its end) is not detected.
                row["detected"] = s is not None and s["detection_delay_ms"] is not None
                if s is not None:
                    row.update(
                        detection_delay_ms=s["detection_delay_ms"],
                        identified_as=s["identified_as"],
                        identified_joint=s["identified_joint"],
                        expected_as=s["expected_as"],
                        correct=bool(s["identified_correctly"]),
                        identification_delay_ms=s["identification_delay_ms"],
                        estimate_nrmse=s.get("estimate_nrmse"),
                    )
                else:
                    row["correct"] = False
        out.append(row)
    return out
