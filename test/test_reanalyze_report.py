"""Bags as the researcher's record: re-analysis and the report on a real recorded run.

One short lock-step run with the paper's simultaneous faults under the adaptive fuzzy
OFLC is recorded through the whole graph (its own ROS domain, the orchestration's); the
commands then run on it as a researcher runs them, as subprocesses, and are judged from
what they write: summary.json, estimates.npz, PNG files, index.html, exit status and
stderr. Neither command touches ROS, so nothing else needs isolating.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scenario_runs import SEED, run_fixture

from sinus_bringup.analysis.rundir import header_stamp as stamp
from sinus_bringup.record.bag_io import BagWriter, read_messages, read_raw_messages
from sinus_common import contract

OBSERVER = "ts_rflo"
OTHER_OBSERVER = "gmo"
TOLERANCE = 1e-9
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RUN_FIGURES = ("model_fit", "fault_estimates", "residuals", "tip_path", "tip_error")
# The recorded streams and the estimates.npz arrays that must equal them.
STREAMS = {
    "/fdi/state_estimate": {
        "position": "position",
        "velocity": "velocity",
        "effort": "actuator_fault",
    },
    "/fdi/sensor_fault_estimate": {"position": "encoder_fault", "effort": "torque_sensor_fault"},
    "/fdi/residuals": {
        "position": "residual_position",
        "velocity": "residual_sensor",
        "effort": "residual_torque",
    },
    "/fdi/thresholds": {
        "position": "threshold_position",
        "velocity": "threshold_sensor",
        "effort": "threshold_torque",
    },
}


def command(module: str, *args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", f"sinus_bringup.{module}", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ),
        check=False,
    )


def assert_one_line_error(result: subprocess.CompletedProcess[str], *phrases: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for phrase in phrases:
        assert phrase in lines[0], lines[0]


def recorded_streams(bag: Path) -> dict[str, dict[int, np.ndarray]]:
    """The bag's /fdi/* streams by estimates.npz array name, then by stamp."""
    out: dict[str, dict[int, np.ndarray]] = {}
    for topic, _t, msg in read_messages(bag, topics=list(STREAMS)):
        for channel, name in STREAMS[topic].items():
            out.setdefault(name, {})[stamp(msg)] = np.asarray(getattr(msg, channel), float)
    return out


def assert_reproduces(estimates: Path, bag: Path, *, complete: bool = True) -> int:
    """Every recorded /fdi/* value equals the recomputed one within TOLERANCE; the steps.

    A complete bag has one recorded message per recomputed step on every stream; a cut
    one may lack the last step's messages on some of them.
    """
    arrays = np.load(estimates)
    row = {int(t): k for k, t in enumerate(arrays["stamps"])}
    streams = recorded_streams(bag)
    assert set(streams) == {n for m in STREAMS.values() for n in m.values()}
    for name, by_stamp in streams.items():
        if complete:
            assert set(by_stamp) == set(row), name  # one recomputed step per recorded one
        else:
            assert set(by_stamp) <= set(row) and len(row) - len(by_stamp) <= 2, name
        recorded = np.array([by_stamp[t] for t in sorted(by_stamp)])
        mine = arrays[name][[row[t] for t in sorted(by_stamp)]]
        np.testing.assert_allclose(mine, recorded, rtol=0.0, atol=TOLERANCE, err_msg=name)
    return len(row)


recorded_run = run_fixture(
    "record",
    "actuator_sensor_adaptive",
    *("--scenario", "actuator_sensor", "--controller", "adaptive"),
    *("--observer", OBSERVER, "--duration", "3", "--seed", str(SEED)),
)


def test_reanalysis_with_the_recorded_parameters_reproduces_the_graph(
    recorded_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run, recorded = recorded_run
    result = command("reanalyze", run / "bag", "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    assert "reproduces the recorded /fdi/* streams" in result.stdout
    steps = assert_reproduces(tmp_path / "estimates.npz", run / "bag")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == steps == recorded["steps"] + 1
    assert summary["observer"] == summary["recorded_observer"] == OBSERVER
    assert str(run / "params.yaml") in summary["parameters"]["source"]
    assert summary["recovery_note"] == "" and summary["truncated"] is False
    assert summary["recorded_comparison"]["reproduced"] is True
    keys = ("kind", "joint", "onset_s", "detected_s", "identified_s", "identified_as")
    assert [[f[k] for k in keys] for f in summary["faults"]] == [
        [f[k] for k in keys] for f in recorded["faults"]
    ]
    assert summary["false_alarms"] == recorded["false_alarms"] == 0
    assert summary["tip_error_mm"] == pytest.approx(recorded["tip_error_mm"])
    assert (summary["scenario"], summary["controller"]) == ("actuator_sensor", "adaptive")


def test_another_observer_gives_another_valid_summary(
    recorded_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run, recorded = recorded_run
    result = command("reanalyze", run, "--observer", OTHER_OBSERVER, "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["observer"] == OTHER_OBSERVER
    assert summary["recorded_observer"] == OBSERVER
    assert [(f["kind"], f["joint"], f["onset_s"]) for f in summary["faults"]] == [
        (f["kind"], f["joint"], f["onset_s"]) for f in recorded["faults"]
    ]
    for fault in summary["faults"]:
        assert fault["detected_s"] is not None and fault["detected_s"] >= fault["onset_s"]
        assert fault["estimate_nrmse"] is None or np.isfinite(fault["estimate_nrmse"])
    assert isinstance(summary["false_alarms"], int)
    # The momentum observer cannot see the encoder bias: it judges the run otherwise.
    assert [f["identified_as"] for f in summary["faults"]] != [
        f["identified_as"] for f in recorded["faults"]
    ]
    assert summary["recorded_comparison"]["reproduced"] is False
    arrays = np.load(tmp_path / "estimates.npz")
    streams = recorded_streams(run / "bag")
    recorded_actuator = np.array([streams["actuator_fault"][int(t)] for t in arrays["stamps"]])
    assert np.max(np.abs(arrays["actuator_fault"] - recorded_actuator)) > 1e-6
    assert np.all(np.isfinite(arrays["actuator_fault"]))


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    width, height = struct.unpack(">II", data[16:24])  # the IHDR chunk
    assert width > 300 and height > 200, (path, width, height)
    assert len(data) > 20_000, (path, len(data))


def test_the_report_draws_every_figure_and_an_index_with_the_summary(
    recorded_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run, recorded = recorded_run
    out = tmp_path / "report"
    result = command("report", run, "--observers", "flo", "--out", out)
    assert result.returncode == 0, result.stderr
    index = out / "index.html"
    assert f"index: {index}" in result.stdout
    assert "[report] 1/1" in result.stdout and "skipped" not in result.stdout
    figures = [f"run01_{run.name}/{name}.png" for name in RUN_FIGURES] + ["tip_error_bars.png"]
    text = index.read_text()
    for rel in figures:
        assert_png(out / rel)
        assert f"src='{rel}'" in text
    pngs = {p.relative_to(out).as_posix() for p in out.rglob("*.png")}
    assert pngs == set(figures)
    tip = recorded["tip_error_mm"]
    assert f"{tip['min']:.3f} / {tip['mean']:.3f} / {tip['max']:.3f}" in text
    for value in ("actuator_sensor", "adaptive", OBSERVER, "actuator_bias", "encoder_bias"):
        assert value in text
    assert "Skipped" not in text


def test_a_truncated_bag_is_analysed_on_what_it_holds(
    recorded_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run, recorded = recorded_run
    cut = tmp_path / "killed_run"
    (cut / "bag").mkdir(parents=True)
    shutil.copy(run / "params.yaml", cut / "params.yaml")
    data = next((run / "bag").glob("*.mcap")).read_bytes()
    (cut / "bag" / "bag.mcap").write_bytes(data[: int(len(data) * 0.6)])  # no metadata.yaml
    result = command("reanalyze", cut, "--out", tmp_path / "re")
    assert result.returncode == 0, result.stderr
    assert "truncated bag: recovered" in result.stdout
    summary = json.loads((tmp_path / "re" / "summary.json").read_text())
    assert summary["truncated"] is True
    assert summary["recovery_note"].startswith("truncated bag: recovered")
    assert 0 < summary["steps"] < recorded["steps"]
    assert summary["observer"] == OBSERVER  # the recorded parameters, beside the bag
    steps = assert_reproduces(tmp_path / "re" / "estimates.npz", cut / "bag", complete=False)
    assert steps == summary["steps"]
    result = command("report", cut, "--out", tmp_path / "rep")
    assert result.returncode == 0, result.stderr
    assert "truncated bag: recovered" in result.stdout
    assert "truncated bag: recovered" in (tmp_path / "rep" / "index.html").read_text()


def copy_topics(run: Path, out: Path, topics: list[Any]) -> Path:
    """A bag of `run`'s messages on `topics` only (contract.Topic entries)."""
    with BagWriter(out / "bag") as writer:
        for topic in topics:
            writer.add_topic(topic.name, topic.msgtype, [topic.qos])
        for m in read_raw_messages(run / "bag", [t.name for t in topics]):
            writer.write(m.topic, m.log_time_ns, m.data)
    return out


def test_bad_input_is_one_line_and_exit_status_2(
    recorded_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run, _ = recorded_run
    not_a_bag = tmp_path / "notes"
    not_a_bag.mkdir()
    (not_a_bag / "readme.txt").write_text("this is not a bag\n")
    for module in ("reanalyze", "report"):
        assert_one_line_error(
            command(module, not_a_bag, "--out", tmp_path / "o"), str(not_a_bag), "not a bag"
        )
    inputs_only = copy_topics(
        run, tmp_path / "inputs_only", [contract.MEASURED_JS, contract.SERVO_JF]
    )
    assert_one_line_error(
        command("reanalyze", inputs_only, "--out", tmp_path / "o"),
        "lacks topics /slave/plant/measured_js, /fault/truth",
    )
    result = command("report", inputs_only, "--out", tmp_path / "partial")
    assert result.returncode == 0, result.stderr
    assert "skipped residuals (the bag has no /fdi/residuals, /fdi/thresholds)" in result.stdout
    assert "skipped tip_error_bars" in result.stdout
    assert {p.name for p in (tmp_path / "partial").rglob("*.png")} == {"model_fit.png"}
    clock_only = copy_topics(run, tmp_path / "clock_only", [contract.CLOCK])
    assert_one_line_error(
        command("report", clock_only, "--out", tmp_path / "o"), "none of the figures"
    )
    bad_params = tmp_path / "diagnosis.yaml"
    bad_params.write_text("dt: 0.002\nobservers: {ts_rflo: {encoder_std: [1, 2]}}\n")
    assert_one_line_error(
        command("reanalyze", run, "--params", bad_params, "--out", tmp_path / "o"),
        str(bad_params),
    )
    assert not (tmp_path / "o").exists()
