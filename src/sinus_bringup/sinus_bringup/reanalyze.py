"""Offline re-analysis of a recorded run: the diagnosis core replayed on the bag's inputs.

    ./env.sh python -m sinus_bringup.reanalyze BAG [--observer NAME] [--params FILE] --out DIR

The command; what it computes and writes is `sinus_bringup.analysis.reanalyze`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from sinus_bringup.analysis.reanalyze import InputError, error_line, print_summary, reanalyze
from sinus_bringup.record.bag_io import BagError
from sinus_fdi_observer.plugins import observer_names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.reanalyze", description=__doc__.split("\n")[0]
    )
    parser.add_argument("bag", type=Path, metavar="BAG", help="bag or run directory")
    parser.add_argument(
        "--observer", choices=observer_names(), default=None, help="default: the one the run used"
    )
    parser.add_argument(
        "--params",
        type=Path,
        default=None,
        metavar="FILE",
        help="ROS parameter file (diagnosis section) or diagnosis settings YAML "
        "(default: the run's params.yaml)",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR")
    args = parser.parse_args(argv)
    try:
        summary = reanalyze(args.bag, args.out, args.observer, args.params)
    except (BagError, InputError, OSError, ValueError, yaml.YAMLError) as exc:
        print(f"reanalyze: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    if summary["truncated"]:
        print(f"{summary['bag']}: {summary['recovery_note']}")
    print_summary(summary, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
