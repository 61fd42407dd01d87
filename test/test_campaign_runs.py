"""Campaigns run for real: on a LocalCluster and on a scheduler with two `dask worker`
processes over TCP on localhost (the same table), resumed after a kill (no run redone,
the same table), a failing run recorded while the others go on, the summary and report
commands on the result, and a run through the graph (`--engine ros`) against the same
run on the batch engine.

Every process a test starts is started in a session of its own and its whole process
group is ended before the test returns. The batch engine uses no ROS; the graph run
holds a ROS domain of its own (`sinus_common.domains`, via the scenario command).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa
import pytest

from sinus_bringup.campaign import runner, table

CAMPAIGN = """
name: small
seed: 11
samples: 5
healthy: 1
duration_s: 1.5
controller: [flc, adaptive]
observer: [ts_rflo, gmo]
run_seed: [0, 1, 2]
threshold_scale: [1.0, 0.6]
faults:
  count: [1, 2]
  kind: [actuator_bias, encoder_bias, torque_stuck]
  joint: [rotation, deflection]
  profile: [abrupt, incipient, intermittent]
  onset_s: {low: 0.4, high: 1.2}
  ramp_s: 0.3
  on_s: 0.1
  off_s: 0.1
  magnitude:
    actuator_bias: {low: 0.05, high: 0.5, scale: log, sign: both}
    encoder_bias: {low: 0.002, high: 0.02, scale: log}
"""
N_RUNS = 6


def results(out: Path) -> pa.Table:
    """The table's result columns (wall time is a measurement of the machine)."""
    return table.read_results(out).select(list(table.RESULT_COLUMNS))


@contextlib.contextmanager
def started(cmd: list[str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """A process in a session of its own; its whole group ended on the way out."""
    with log.open("wb") as handle:
        proc = subprocess.Popen(
            cmd, stdout=handle, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            yield proc
        finally:
            end_group(proc)


def end_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM the process group, then SIGKILL what is left after 10 s; wait for all."""
    for sig, grace in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            if proc.poll() is not None and not group_alive(proc.pid):
                return
            time.sleep(0.05)
    proc.wait(timeout=5)


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def wait_for(condition, deadline_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {deadline_s} s waiting for {what}")


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("campaign") / "small.yaml"
    path.write_text(CAMPAIGN)
    return path


@pytest.fixture(scope="module")
def local_run(campaign_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "out"
    outcome = runner.run_campaign(campaign_file, out, workers=2, stream=None)
    assert (outcome.planned, outcome.ran, outcome.failed) == (N_RUNS, N_RUNS, 0)
    return out


def test_local_cluster_runs_every_run_into_one_row_per_fault(local_run: Path) -> None:
    rows = table.read_results(local_run).to_pylist()
    plan = json.loads((local_run / "plan.json").read_text())["runs"]
    expected = sorted((p["run_id"], i) for p in plan for i in range(len(p["faults"]) or 1))
    assert [(r["run_id"], r["fault"] if r["fault"] >= 0 else 0) for r in rows] == expected
    assert all(r["error"] is None and r["tip_error_mean_mm"] is not None for r in rows)
    faulty = [r for r in rows if r["fault"] >= 0]
    assert faulty and all(r["detected"] is not None for r in faulty)
    assert any(r["detected"] for r in faulty)  # the faults are not all invisible
    # polars and pandas read the file as pyarrow wrote it (pyarrow's own reader here)
    assert table.read_results(local_run / table.RESULTS).num_rows == len(rows)


def test_a_scheduler_and_two_dask_workers_over_tcp_give_the_same_table(
    campaign_file: Path, local_run: Path, tmp_path: Path
) -> None:
    scheduler_file = tmp_path / "scheduler.json"
    cmd = [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0"]
    cmd += ["--no-dashboard", "--scheduler-file", str(scheduler_file)]
    with started(cmd, tmp_path / "scheduler.log") as scheduler:
        wait_for(scheduler_file.is_file, 60.0, "the scheduler's address")
        wait_for(lambda: "address" in scheduler_file.read_text(), 10.0, "the address")
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = [sys.executable, "-m", "dask", "worker", address, "--nworkers", "1"]
        worker += ["--nthreads", "1", "--no-dashboard"]
        with (
            started(worker, tmp_path / "worker1.log") as w1,
            started(worker, tmp_path / "worker2.log") as w2,
        ):
            from distributed import Client

            with Client(address, timeout=30) as client:
                client.wait_for_workers(2, timeout=120)
                assert len(client.scheduler_info()["workers"]) == 2
            out = tmp_path / "tcp"
            outcome = runner.run_campaign(campaign_file, out, scheduler=address, stream=None)
            assert scheduler.poll() is None and w1.poll() is None and w2.poll() is None
    assert (outcome.ran, outcome.failed) == (N_RUNS, 0)
    assert results(out).equals(results(local_run))


def test_a_killed_campaign_resumes_without_redoing_its_finished_runs(
    campaign_file: Path, local_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    journal = out / table.JOURNAL
    cmd = [sys.executable, "-m", "sinus_bringup.campaign", "run", str(campaign_file)]
    cmd += ["--out", str(out), "--workers", "1", "--quiet"]

    def finished() -> int:
        return len(list(table.journal_lines(out)))

    with started(cmd, tmp_path / "first.log") as first:
        wait_for(lambda: journal.is_file() and finished() >= 1, 180.0, "a finished run")
        os.killpg(first.pid, signal.SIGKILL)  # the client, its cluster and its workers
        first.wait(timeout=30)
        wait_for(lambda: not group_alive(first.pid), 30.0, "the killed processes")
    before = {e["run_id"] for e in table.journal_lines(out)}
    assert 1 <= len(before) < N_RUNS, "the kill came after the end: nothing to resume"
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert second.returncode == 0, second.stderr
    assert f"{len(before)} done before, {N_RUNS - len(before)} run now" in second.stdout
    ids = [e["run_id"] for e in table.journal_lines(out)]
    assert sorted(ids) == list(range(N_RUNS))  # each run once: none redone
    assert results(out).equals(results(local_run))


def test_a_run_that_raises_is_recorded_and_the_others_go_on(tmp_path: Path) -> None:
    # The batch engine refuses a scenario with master-link faults (it does not model the
    # link): that run raises in its worker; the other runs.
    path = tmp_path / "mixed.yaml"
    path.write_text(
        "name: mixed\nseed: 0\nduration_s: 1.5\nscenarios: [link_delay, sensor]\ngrid: [scenario]\n"
    )
    outcome = runner.run_campaign(path, tmp_path / "out", workers=1, stream=None)
    assert (outcome.planned, outcome.ran, outcome.failed) == (2, 2, 1)
    rows = {r["scenario"]: r for r in table.read_results(tmp_path / "out").to_pylist()}
    assert "ScenarioError" in rows["link_delay"]["error"]
    assert "master link" in rows["link_delay"]["error"]
    assert rows["link_delay"]["detected"] is None
    assert rows["sensor"]["error"] is None and rows["sensor"]["detected"] is True


def test_summary_and_report_commands(local_run: Path, tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "sinus_bringup.campaign"]
    s = subprocess.run(
        [*cmd, "summary", str(local_run)], capture_output=True, text=True, timeout=120, check=False
    )
    assert s.returncode == 0, s.stderr
    for heading in ("by kind:", "by joint:", "by profile:", "by observer:"):
        assert heading in s.stdout
    assert f"campaign small: {N_RUNS} runs" in s.stdout
    r = subprocess.run(
        [*cmd, "report", str(local_run), "--out", str(tmp_path / "fig")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    for name in ("roc", "delays", "detectability", "tip_error"):
        assert (tmp_path / "fig" / f"{name}.png").stat().st_size > 1000
    assert (tmp_path / "fig" / "index.html").is_file()
    bad = subprocess.run(
        [*cmd, "summary", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert bad.returncode == 2 and "no results table" in bad.stderr


def test_another_campaign_in_the_same_directory_is_refused(
    campaign_file: Path, local_run: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other.yaml"
    other.write_text(CAMPAIGN.replace("seed: 11", "seed: 12"))
    with pytest.raises(runner.CampaignDirError, match="holds the runs of another campaign"):
        runner.run_campaign(other, local_run, stream=None)
    # the same campaign again: nothing left to run
    again = runner.run_campaign(campaign_file, local_run, stream=None)
    assert (again.skipped, again.ran) == (N_RUNS, 0)


def test_a_run_through_the_graph_gives_the_batch_engine_s_rows(tmp_path: Path) -> None:
    # FLC: the controller does not wait for the diagnosis' estimates, so the lock-step
    # graph and the engine compute the same numbers (test_batch_matches_ros).
    path = tmp_path / "spot.yaml"
    path.write_text(
        "name: spot\nseed: 5\nsamples: 1\nduration_s: 1.5\ncontroller: [flc]\n"
        "observer: [ts_rflo]\nrun_seed: [3]\nthreshold_scale: [1.4]\nfaults:\n"
        "  kind: [actuator_bias]\n"
        "  joint: [deflection]\n  onset_s: 0.6\n  magnitude: {actuator_bias: 0.3}\n"
    )
    graph = runner.run_campaign(path, tmp_path / "ros", engine="ros", domains=1, stream=None)
    batch = runner.run_campaign(path, tmp_path / "batch", workers=1, stream=None)
    assert (graph.failed, batch.failed) == (0, 0)
    ros_rows = table.read_results(tmp_path / "ros").to_pylist()
    batch_rows = table.read_results(tmp_path / "batch").to_pylist()
    assert [r["engine"] for r in ros_rows] == ["ros"]
    assert len(ros_rows) == len(batch_rows) == 1
    # The NRMSE is a mean over arrays the two summaries gather differently (from the bag
    # by stamp, from the engine's arrays): the same numbers, summed in another order, so
    # the last bit may differ (seen: 1 ulp). Every other column is equal exactly.
    differ = {
        c: (ros_rows[0][c], batch_rows[0][c])
        for c in table.RESULT_COLUMNS
        if c not in ("engine", "estimate_nrmse") and ros_rows[0][c] != batch_rows[0][c]
    }
    assert differ == {}, f"graph vs batch: {differ}"
    assert ros_rows[0]["estimate_nrmse"] == pytest.approx(
        batch_rows[0]["estimate_nrmse"], rel=1e-12
    )
    assert (tmp_path / "ros" / "ros" / "run000000" / "graph" / "bag").is_dir()
