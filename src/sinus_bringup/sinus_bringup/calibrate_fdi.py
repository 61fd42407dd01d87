"""Calibrate the diagnosis thresholds on healthy runs.

    ./env.sh python -m sinus_bringup.calibrate_fdi --work DIR [--seeds 100 101 ...] \
        [--duration 20] [--margin 1.5] [--out src/sinus_fdi_observer/config/diagnosis.yaml]

The command; how the thresholds are set is `sinus_bringup.analysis.calibrate_fdi`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sinus_bringup.analysis.calibrate_fdi import (
    calibrate,
    healthy_recordings,
    settings_header,
    write_settings,
)
from sinus_fdi_observer.model import default_model_path, load_model
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.plugins import observer_names
from sinus_fdi_observer.settings import default_settings_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.calibrate_fdi")
    parser.add_argument("--work", type=Path, required=True, help="directory of the healthy runs")
    parser.add_argument("--seeds", type=int, nargs="*", default=[100, 101, 102, 103, 104])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--margin", type=float, default=1.5)
    parser.add_argument("--out", type=Path, default=None, help="default: the source tree's file")
    # default: the built-ins, whose sections the shipped settings file holds
    parser.add_argument("--observers", nargs="*", default=list(OBSERVERS), choices=observer_names())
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
    try:
        recordings = healthy_recordings(args.work, args.seeds, args.duration)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    identified = load_model(args.model or default_model_path())
    scratch = out.with_suffix(".calibrating.yaml")
    data = calibrate(recordings, source, args.observers, identified, args.margin, scratch)
    write_settings(out, data, settings_header(args.seeds, args.duration, args.margin))
    print(f"[calibrate] wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
