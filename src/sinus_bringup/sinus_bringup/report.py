"""Figures of recorded runs in the style of the paper's Figs. 8-24, and an index page.

    ./env.sh python -m sinus_bringup.report RUN_DIR [RUN_DIR ...] --out DIR \
        [--observers flo rflo ...] [--horizon 25] [--model FILE]

The command; which figures are drawn from which topics is `sinus_bringup.reports.report`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from sinus_bringup.analysis.reanalyze import InputError, error_line
from sinus_bringup.record.bag_io import BagError
from sinus_bringup.reports.report import build_report
from sinus_fdi_observer.model import DEFAULT_HORIZON
from sinus_fdi_observer.plugins import observer_names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.report", description=__doc__.split("\n")[0]
    )
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR")
    parser.add_argument(
        "--observers",
        nargs="*",
        default=[],
        choices=observer_names(),
        help="also replay these observers on each run and draw them beside the recorded one",
    )
    parser.add_argument(
        "--horizon",
        type=int,
        default=DEFAULT_HORIZON,
        help=f"steps of the models' prediction in model_fit.png (default {DEFAULT_HORIZON})",
    )
    parser.add_argument(
        "--model", type=Path, default=None, metavar="FILE", help="identified model YAML"
    )
    args = parser.parse_args(argv)
    if args.horizon < 1:
        parser.error("--horizon must be >= 1")
    try:
        index = build_report(args.runs, args.out, args.observers, args.horizon, args.model)
    except (BagError, InputError, OSError, ValueError, yaml.YAMLError) as exc:
        print(f"report: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"index: {index}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
