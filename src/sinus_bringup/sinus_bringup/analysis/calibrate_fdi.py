"""Calibrate the diagnosis thresholds on healthy runs.

    ./env.sh python -m sinus_bringup.calibrate_fdi --work DIR [--seeds 100 101 ...] \
        [--duration 20] [--margin 1.5] [--out src/sinus_fdi_observer/config/diagnosis.yaml]

Runs the normal scenario (FLC in the loop, lock-step) once per seed, or reuses runs already
in DIR, replays every observer on the recorded measurements and commands, and sets each
channel's threshold minimum to `margin` times the largest magnitude it reached while
healthy, per joint. The seeds default to 100-104: never the benchmark's (0-9), so the
benchmark judges thresholds on runs they were not fitted to. The other settings of the
file (noise levels, timing) are kept.
"""

from __future__ import annotations

import copy
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sinus_bringup.analysis.fdi_score import Recording, load_recording
from sinus_bringup.bench.benchmark import run_once
from sinus_fdi_observer.pipeline import build_core, replay
from sinus_fdi_observer.settings import read_settings
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file

HUGE = 1e9
CHANNELS = ("position_threshold", "sensor_threshold", "fault_threshold")


def write_settings(path: Path, data: dict[str, Any], header: str) -> None:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    path.write_text(header + text)


def peaks(
    recordings: list[Any], settings: Path, observer: str, identified: Any, blind: bool
) -> dict[str, np.ndarray]:
    """Largest healthy magnitude per channel and joint over the recordings."""
    nominal = load_plant_params(default_plant_file())
    out = {k: np.zeros(4) for k in (*CHANNELS, "torque_threshold")}
    for rec in recordings:
        core = build_core(observer, settings, None, nominal, identified=identified)
        if blind:  # no decisions, no T-S switching: the observers' raw healthy behaviour
            for th in (core.th_torque, core.th_position, core.th_sensor, core.th_fault):
                th.minimum = np.full(4, HUGE)
            for obs in (core.obs_u, core.obs_tau):
                obs.residual_scale = np.full(4, HUGE)
        steps = replay(
            core, rec.stamps, rec.measured, rec.measured_velocity, rec.measured_effort, rec.commands
        )
        skip = 10  # the first steps start the observers from the first measurement
        for s in steps[skip:]:
            out["position_threshold"] = np.maximum(
                out["position_threshold"], np.abs(s.residual_position)
            )
            out["sensor_threshold"] = np.maximum(out["sensor_threshold"], np.abs(s.residual_sensor))
            out["fault_threshold"] = np.maximum(
                out["fault_threshold"],
                np.maximum(np.abs(s.actuator_fault), np.abs(s.sensor_fault_estimate)),
            )
            out["torque_threshold"] = np.maximum(out["torque_threshold"], np.abs(s.residual_torque))
    return out


def healthy_recordings(work: Path, seeds: list[int], duration_s: float) -> list[Recording]:
    """The normal scenario (FLC, lock-step) once per seed under WORK/normal_seed<N>/, or the
    run already there; RuntimeError when a run fails."""
    recordings = []
    for seed in seeds:
        run_dir = work / f"normal_seed{seed}"
        print(f"[calibrate] healthy run, seed {seed} -> {run_dir}", flush=True)
        run_once("normal", seed, run_dir, duration_s, "flo")
        recordings.append(load_recording(run_dir / "bag"))
    return recordings


def _rounded(values: np.ndarray) -> list[float]:
    return [float(f"{v:.4g}") for v in values]


def calibrate(
    recordings: list[Recording],
    source: Path,
    observers: list[str],
    identified: Any,
    margin: float,
    scratch: Path,
) -> dict[str, Any]:
    """The settings of `source` with every observer's threshold minimums set to `margin`
    times the largest healthy magnitude (two passes: blind, then with those thresholds in
    place, as the T-S rules read them); `scratch` holds the first pass's file."""
    data = copy.deepcopy(read_settings(source))
    torque_peak = np.zeros(4)
    for observer in observers:
        blind = peaks(recordings, source, observer, identified, blind=True)
        section = data["observers"][observer] = dict(data["observers"][observer])
        for key in CHANNELS:
            section[key] = _rounded(margin * blind[key])
        torque_peak = np.maximum(torque_peak, blind["torque_threshold"])
        # Second pass with those thresholds in place (the T-S rules read them).
        data["torque_threshold"] = _rounded(margin * torque_peak)
        write_settings(scratch, data, "")
        seen = peaks(recordings, scratch, observer, identified, blind=False)
        for key in CHANNELS:
            both = np.maximum(blind[key], seen[key])
            section[key] = _rounded(margin * both)
        print(f"[calibrate] {observer}: " + "; ".join(f"{k} {section[k]}" for k in CHANNELS))
    scratch.unlink(missing_ok=True)
    data["torque_threshold"] = _rounded(margin * torque_peak)
    return data


def settings_header(seeds: list[int], duration_s: float, margin: float) -> str:
    """The comment that opens a calibrated settings file: how and when it was made."""
    return (
        "# Diagnosis settings (sinus_fdi_observer.settings). SI units, joint order\n"
        "# [translation, rotation, deflection, gripper]; torques are motor-side N*m.\n"
        "# Threshold minimums (*_threshold) calibrated by\n"
        f"#   python -m sinus_bringup.calibrate_fdi --seeds {' '.join(map(str, seeds))} "
        f"--duration {duration_s:g} --margin {margin:g}\n"
        f"# on {datetime.now(UTC):%Y-%m-%d}: {margin:g} x the largest healthy magnitude "
        "of each channel\n"
        "# over normal-scenario runs with those seeds (FLC, lock-step, sensor noise, perturbed "
        "plant).\n"
        "# Everything else here is set by hand; see docs/architecture.md.\n"
    )
