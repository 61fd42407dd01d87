"""Running a campaign: its runs as Dask tasks on the batch engine, or through the graph.

`run_campaign` plans the campaign (`plan.build`), checks its node parameters once per
combination, prepares the directory (or finds the same campaign there and resumes it:
the runs in its journal are not redone), then executes what is left:

- `engine="batch"`: each run is one task, `execute.run_batch`, on a Dask cluster: a
  `LocalCluster` of `workers` processes (one thread each) on this machine, or the
  scheduler at `scheduler` (``tcp://HOST:8786``; workers started with ``dask worker``
  from a shell where the workspace is installed, `./env.sh dask worker tcp://...`);
- `engine="ros"`: each run through the graph (`execute.run_ros`), `domains` at a time,
  each in a ROS domain of its own.

Every finished run goes to the journal at once, so a kill loses only the runs in
flight. A run that raised is recorded with its error (as is a task Dask lost, e.g. a
worker that died) and the campaign goes on. The table is written when it stops.
"""

from __future__ import annotations

import concurrent.futures
import json
import logging
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from sinus_bringup.campaign import execute, spec, table
from sinus_bringup.campaign.plan import RunPlan, build, describe, plan_hash

ENGINES = ("batch", "ros")


class CampaignDirError(RuntimeError):
    """A directory that holds another campaign's runs."""


@dataclass
class Outcome:
    planned: int
    skipped: int  # done before (resumed)
    ran: int
    failed: int  # runs recorded with an error, this time and before
    wall_s: float
    table_rows: int


class Progress:
    """A bar of runs done, failures and the time left, on `stream` (redrawn in place on a
    terminal, a line every 5 % or 30 s otherwise)."""

    def __init__(self, total: int, done: int, failed: int, stream: TextIO | None) -> None:
        self.total, self.done, self.failed = total, done, failed
        self.start_done = done
        self.stream = stream
        self.start = time.monotonic()
        self.last_line = 0.0
        self.tty = bool(stream is not None and stream.isatty())

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self.draw()

    def text(self) -> str:
        elapsed = time.monotonic() - self.start
        ran = self.done - self.start_done
        left = "?" if ran == 0 else _clock(elapsed / ran * (self.total - self.done))
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        return (
            f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs, "
            f"{self.failed} failed, {_clock(elapsed)} elapsed, {left} left"
        )

    def draw(self, *, final: bool = False) -> None:
        if self.stream is None:
            return
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + self.text() + ("\n" if final else ""))
        elif final or now - self.last_line > 30.0 or self.done % max(1, self.total // 20) == 0:
            self.stream.write(self.text() + "\n")
            self.last_line = now
        self.stream.flush()


def _clock(seconds: float) -> str:
    s = round(seconds)
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


def plan_campaign(path: Path) -> tuple[spec.Campaign, list[RunPlan]]:
    """The campaign of a file and its runs; CampaignError for a bad file or a node
    parameter the nodes would refuse (checked once per controller, observer, scale)."""
    campaign = spec.load(path)
    plans = build(campaign)
    seen = set()
    for p in plans:
        key = (p.controller, p.observer, p.threshold_scale)
        if key in seen:
            continue
        seen.add(key)
        try:
            execute.check_parameters(p)
        except (ValueError, OSError) as exc:
            raise spec.CampaignError(campaign.source, "parameters", str(exc)) from exc
    return campaign, plans


def prepare(out: Path, source: Path, plans: Sequence[RunPlan]) -> None:
    """Create DIR with the campaign's file and plan, or check it holds the same plan."""
    digest = plan_hash(plans)
    plan_file = out / "plan.json"
    if plan_file.is_file():
        held = json.loads(plan_file.read_text()).get("hash")
        if held != digest:
            raise CampaignDirError(
                f"{out}: holds the runs of another campaign (plan {held}, this one {digest}); "
                "use another --out"
            )
        return
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, out / "campaign.yaml")
    tmp = out / "plan.json.tmp"
    tmp.write_text(
        json.dumps({"hash": digest, "runs": [p.to_dict() for p in plans]}, indent=1) + "\n"
    )
    tmp.replace(plan_file)


def run_campaign(
    path: Path,
    out: Path,
    *,
    engine: str = "batch",
    scheduler: str | None = None,
    workers: int = 2,
    domains: int = 2,
    limit: int | None = None,
    stream: TextIO | None = sys.stderr,
) -> Outcome:
    """Run (or resume) the campaign of `path` into `out`; see the module docstring.
    `limit`: run at most this many of the runs left (a partial campaign, resumable)."""
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    start = time.monotonic()
    campaign, plans = plan_campaign(path)
    prepare(out, path, plans)
    done = table.done_runs(out)
    todo = [p for p in plans if p.run_id not in done]
    if limit is not None:
        todo = todo[: max(0, limit)]
    failed_before = sum(1 for rows in done.values() if rows and rows[0].get("error"))
    say = (lambda text: print(text, file=stream, flush=True)) if stream else (lambda _t: None)
    say(
        f"[campaign] {campaign.name}: {describe(plans)}; {len(done)} done before, "
        f"{len(todo)} to run on the {engine} engine"
    )
    bar = Progress(len(done) + len(todo), len(done), failed_before, stream)
    failed_now = 0

    def finished(plan: RunPlan, rows: list[dict[str, Any]]) -> None:
        nonlocal failed_now
        journal.add(plan.run_id, rows)
        bad = rows[0].get("error") is not None
        failed_now += int(bad)
        bar.update(bad)

    with table.Journal(out) as journal:
        try:
            if todo and engine == "batch":
                _on_dask(
                    todo,
                    finished,
                    scheduler=scheduler,
                    workers=workers,
                    prefix=f"campaign-{plan_hash(plans)}",
                )
            elif todo:
                _on_graph(todo, finished, out / "ros", domains=domains)
        finally:
            bar.draw(final=True)
            written = table.write_results(out)
    outcome = Outcome(
        planned=len(plans),
        skipped=len(done),
        ran=len(todo),
        failed=failed_before + failed_now,
        wall_s=time.monotonic() - start,
        table_rows=written.num_rows,
    )
    say(
        f"[campaign] {outcome.ran} runs in {outcome.wall_s:.1f} s, {outcome.failed} failed "
        f"in all; {written.num_rows} rows in {out / table.RESULTS}"
    )
    return outcome


def _lost(plan: RunPlan, exc: BaseException) -> list[dict[str, Any]]:
    """The rows of a run whose task Dask lost (its worker died, it was cancelled)."""
    text = f"{type(exc).__name__}: {exc}".replace("\n", " ")
    return execute.rows(plan, None, f"task lost: {text}", 0.0, engine="batch")


def _on_dask(
    todo: Sequence[RunPlan],
    finished: Callable[[RunPlan, list[dict[str, Any]]], None],
    *,
    scheduler: str | None,
    workers: int,
    prefix: str,
) -> None:
    from distributed import Client, LocalCluster, as_completed

    logging.getLogger("distributed").setLevel(logging.ERROR)
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=max(1, workers),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=30)
    try:
        by_key = {}
        futures = []
        for plan in todo:
            future = client.submit(
                execute.run_batch, plan.to_dict(), pure=False, key=f"{prefix}-run-{plan.run_id}"
            )
            by_key[future.key] = plan
            futures.append(future)
        for future in as_completed(futures):
            plan = by_key[future.key]
            try:
                rows = future.result()
            except Exception as exc:  # the task itself never raises: Dask lost it
                rows = _lost(plan, exc)
            future.release()
            finished(plan, rows)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _on_graph(
    todo: Sequence[RunPlan],
    finished: Callable[[RunPlan, list[dict[str, Any]]], None],
    workdir: Path,
    *,
    domains: int,
) -> None:
    workdir.mkdir(parents=True, exist_ok=True)
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, domains)) as pool:
        futures = {pool.submit(execute.run_ros, p.to_dict(), str(workdir)): p for p in todo}
        for future in concurrent.futures.as_completed(futures):
            finished(futures[future], future.result())
