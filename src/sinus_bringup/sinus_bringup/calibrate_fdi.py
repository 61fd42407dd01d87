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

import argparse
import copy
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sinus_bringup.benchmark import run_once
from sinus_bringup.fdi_score import load_recording
from sinus_fdi_observer.model import default_model_path, load_model
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.pipeline import build_core, replay
from sinus_fdi_observer.settings import default_settings_path, read_settings
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file

HUGE = 1e9
CHANNELS = ("position_threshold", "sensor_threshold", "fault_threshold")


def _write_settings(path: Path, data: dict[str, Any], header: str) -> None:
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.calibrate_fdi")
    parser.add_argument("--work", type=Path, required=True, help="directory of the healthy runs")
    parser.add_argument("--seeds", type=int, nargs="*", default=[100, 101, 102, 103, 104])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--margin", type=float, default=1.5)
    parser.add_argument("--out", type=Path, default=None, help="default: the source tree's file")
    parser.add_argument("--observers", nargs="*", default=list(OBSERVERS), choices=OBSERVERS)
    parser.add_argument("--model", type=Path, default=None, help="default: the installed model")
    parser.add_argument(
        "--settings", type=Path, default=None, help="settings to start from (default: installed)"
    )
    args = parser.parse_args(argv)
    source = args.settings or default_settings_path()
    out = args.out or (
        Path(__file__).resolve().parents[2] / "sinus_fdi_observer" / "config" / "diagnosis.yaml"
    )
    if not out.parent.is_dir():
        print(f"error: --out {out}: no such directory", file=sys.stderr)
        return 2
    recordings = []
    for seed in args.seeds:
        run_dir = args.work / f"normal_seed{seed}"
        print(f"[calibrate] healthy run, seed {seed} -> {run_dir}", flush=True)
        try:
            run_once("normal", seed, run_dir, args.duration, "flo")
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        recordings.append(load_recording(run_dir / "bag"))
    identified = load_model(args.model or default_model_path())
    data = copy.deepcopy(read_settings(source))
    tmp = out.with_suffix(".calibrating.yaml")
    torque_peak = np.zeros(4)
    for observer in args.observers:
        blind = peaks(recordings, source, observer, identified, blind=True)
        section = data["observers"][observer] = dict(data["observers"][observer])
        for key in CHANNELS:
            section[key] = [float(f"{v:.4g}") for v in args.margin * blind[key]]
        torque_peak = np.maximum(torque_peak, blind["torque_threshold"])
        # Second pass with those thresholds in place (the T-S rules read them).
        data["torque_threshold"] = [float(f"{v:.4g}") for v in args.margin * torque_peak]
        _write_settings(tmp, data, "")
        seen = peaks(recordings, tmp, observer, identified, blind=False)
        for key in CHANNELS:
            both = np.maximum(blind[key], seen[key])
            section[key] = [float(f"{v:.4g}") for v in args.margin * both]
        print(f"[calibrate] {observer}: " + "; ".join(f"{k} {section[k]}" for k in CHANNELS))
    tmp.unlink(missing_ok=True)
    data["torque_threshold"] = [float(f"{v:.4g}") for v in args.margin * torque_peak]
    header = (
        "# Diagnosis settings (sinus_fdi_observer.settings). SI units, joint order\n"
        "# [translation, rotation, deflection, gripper]; torques are motor-side N*m.\n"
        "# Threshold minimums (*_threshold) calibrated by\n"
        f"#   python -m sinus_bringup.calibrate_fdi --seeds {' '.join(map(str, args.seeds))} "
        f"--duration {args.duration:g} --margin {args.margin:g}\n"
        f"# on {datetime.now(UTC):%Y-%m-%d}: {args.margin:g} x the largest healthy magnitude "
        "of each channel\n"
        "# over normal-scenario runs with those seeds (FLC, lock-step, sensor noise, perturbed "
        "plant).\n"
        "# Everything else here is set by hand; see docs/architecture.md.\n"
    )
    _write_settings(out, data, header)
    print(f"[calibrate] wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
