"""The campaign command: run, summary, report (see the package docstring)."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from sinus_bringup.campaign import figures, runner, spec, summary, table


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.campaign",
        description="Fault campaigns: run a campaign file, summarise or plot its table.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run (or resume) a campaign into DIR")
    run.add_argument("file", type=Path, metavar="FILE", help="campaign YAML")
    run.add_argument("--out", type=Path, required=True, metavar="DIR")
    run.add_argument("--engine", default="batch", choices=runner.ENGINES)
    run.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster here)",
    )
    run.add_argument(
        "--workers", type=int, default=2, help="LocalCluster worker processes (default 2)"
    )
    run.add_argument(
        "--domains", type=int, default=2, help="--engine ros: graph runs at once (default 2)"
    )
    run.add_argument(
        "--limit", type=int, default=None, metavar="N", help="run at most N of the runs left"
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    plan = sub.add_parser("plan", help="check a campaign file and print what it would run")
    plan.add_argument("file", type=Path, metavar="FILE")
    s = sub.add_parser("summary", help="rates by kind, joint, profile and observer")
    s.add_argument("dir", type=Path, metavar="DIR", help="campaign directory or results.parquet")
    rep = sub.add_parser("report", help="figures and index.html of a campaign's table")
    rep.add_argument("dir", type=Path, metavar="DIR")
    rep.add_argument("--out", type=Path, required=True, metavar="FIG_DIR")
    return parser


def _terminate(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    # SIGTERM (a batch system, CI, `kill`) takes Ctrl-C's path: the cluster is closed,
    # the table written from the journal, and a rerun resumes.
    signal.signal(signal.SIGTERM, _terminate)
    try:
        if a.command == "run":
            if a.workers < 1 or a.domains < 1:
                parser.error("--workers and --domains must be >= 1")
            outcome = runner.run_campaign(
                a.file,
                a.out,
                engine=a.engine,
                scheduler=a.scheduler,
                workers=a.workers,
                domains=a.domains,
                limit=a.limit,
                stream=None if a.quiet else sys.stderr,
            )
            print(
                f"{outcome.planned} runs planned, {outcome.skipped} done before, "
                f"{outcome.ran} run now, {outcome.failed} failed; "
                f"{outcome.table_rows} rows in {a.out / table.RESULTS}"
            )
        elif a.command == "plan":
            _, plans = runner.plan_campaign(a.file)
            from sinus_bringup.campaign.plan import describe, plan_hash

            print(f"{describe(plans)}; plan {plan_hash(plans)}")
        elif a.command == "summary":
            rows = table.read_results(a.dir).to_pylist()
            print("\n".join(summary.lines(rows)))
        else:
            rows = table.read_results(a.dir).to_pylist()
            print(f"index: {figures.build_report(rows, a.out)}")
    except (spec.CampaignError, runner.CampaignDirError, FileNotFoundError) as exc:
        print(f"campaign: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a scheduler that cannot be reached, a directory not writable
        print(f"campaign: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            "interrupted; finished runs are in the journal (run again to resume)", file=sys.stderr
        )
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
