"""Fault injection and diagnosis through the real graph, judged from the bag."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scenario_runs import SEED, run_fixture, run_scenario

from sinus_bringup.analysis.rundir import header_stamp as stamp
from sinus_bringup.record.bag_io import read_messages
from sinus_common.joints import JOINT_NAMES

OBSERVER = "ts_rflo"


fault_run = run_fixture(
    "fdi",
    "actuator_sensor",
    *("--scenario", "actuator_sensor", "--controller", "flc", "--observer", OBSERVER),
    *("--seed", str(SEED)),
    scope="session",
)


def test_only_the_recorder_reads_the_ground_truth(fault_run: tuple[Path, dict[str, Any]]) -> None:
    graph = fault_run[1]["graph"]
    assert graph["/fault/truth"]["publishers"] == ["bridge"]
    assert graph["/fault/truth"]["subscribers"] == ["recorder"]
    for topic, ends in graph.items():
        if topic.startswith("/slave/plant/") or topic == "/fault/truth":
            assert "diagnosis" not in ends["subscribers"], topic
            assert "controller" not in ends["subscribers"], topic
    assert "diagnosis" in graph["/slave/measured_js"]["subscribers"]
    assert "diagnosis" in graph["/slave/servo_jf"]["subscribers"]


def test_both_injected_faults_are_in_the_summary_and_detected_after_onset(
    fault_run: tuple[Path, dict[str, Any]],
) -> None:
    summary = fault_run[1]
    faults = summary["faults"]
    assert sorted(f["kind"] for f in faults) == ["actuator_bias", "encoder_bias"]
    for f in faults:
        assert f["joint"] == "deflection"
        assert f["onset_s"] == pytest.approx(1.0)
        assert f["detected_s"] is not None and f["detected_s"] >= f["onset_s"]
        assert f["identified_s"] is not None and f["identified_s"] >= f["detected_s"]
        assert f["expected_as"] == "actuator_sensor"
        assert f["identified_joint"] == "deflection"
        assert f["identified_as"] == "actuator_sensor"
        assert f["identified_correctly"] is True
    assert summary["false_alarms"] == 0


def test_fdi_streams_have_one_message_per_state(fault_run: tuple[Path, dict[str, Any]]) -> None:
    bag = fault_run[0] / "bag"
    stamps: dict[str, list[int]] = {}
    topics = ["/slave/measured_js", "/fdi/state_estimate", "/fdi/residuals", "/fdi/thresholds"]
    topics.append("/fdi/sensor_fault_estimate")
    for topic, _t, msg in read_messages(bag, topics=topics):
        stamps.setdefault(topic, []).append(stamp(msg))
        if topic != "/slave/measured_js":
            assert list(msg.name) == list(JOINT_NAMES)
    reference = sorted(stamps["/slave/measured_js"])
    for topic in topics[1:]:
        assert sorted(stamps[topic]) == reference, topic


def test_diagnostics_has_one_status_per_joint_steadily_and_on_change(
    fault_run: tuple[Path, dict[str, Any]],
) -> None:
    bag = fault_run[0] / "bag"
    levels: dict[str, list[tuple[int, int]]] = {name: [] for name in JOINT_NAMES}
    inputs: list[int] = []
    for _topic, _t, msg in read_messages(bag, topics=["/diagnostics"]):
        for status in msg.status:
            if status.name == "diagnosis: input":
                inputs.append(int(status.level))
            elif status.name.startswith("diagnosis: "):
                joint = status.name.removeprefix("diagnosis: ")
                assert status.hardware_id == joint
                levels[joint].append((stamp(msg), int(status.level)))
    duration_ns = int(fault_run[1]["duration_s"] * 1e9)
    for joint, series in levels.items():
        times = [t for t, _ in series]
        assert len(series) >= duration_ns // 100_000_000, joint  # at least every 0.1 s
        assert max(np.diff(times)) <= 100_000_000, joint
    deflection = levels["deflection"]
    assert deflection[0][1] == 0  # OK before the faults
    assert deflection[-1][1] == 2  # ERROR once identified
    assert any(level == 1 for _, level in deflection)  # WARN: detected before identified
    assert all(
        level == 0 for joint in JOINT_NAMES if joint != "deflection" for _, level in levels[joint]
    )
    # The faulty sensors' readings stay inside the input gates' physical range: nothing
    # the diagnosis received was dropped (the input status goes with every array).
    assert len(inputs) == len(deflection) and all(level == 0 for level in inputs)


def test_the_graph_computes_what_the_core_computes(
    fault_run: tuple[Path, dict[str, Any]],
) -> None:
    """The bag's /fdi streams and diagnoses are the core's on the bag's inputs, to the
    last bit. The replay runs in a fresh process, as the node did: numba runs a call on
    whichever compiled variant of a kernel its process has loaded that the arguments
    convert to (readonly or writable arrays), and in this process earlier tests had
    loaded others, which round the last bit differently (CI: 1 ulp apart)."""
    bag = fault_run[0] / "bag"
    result = subprocess.run(
        [sys.executable, "-c", "import sys, fdi_replay; fdi_replay.check(sys.argv[1])", str(bag)],
        cwd=Path(__file__).parent,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip().startswith("steps ")


def test_a_bad_fault_file_names_the_file_and_the_field(tmp_path: Path) -> None:
    scenario = tmp_path / "broken.yaml"
    scenario.write_text(
        "trajectory: sinus_access\nduration_s: 1.0\n"
        "faults:\n  - kind: actuator_bias\n    joint: elbow\n"
        "    onset_s: 0.5\n    magnitude: 0.001\n"
    )
    out = tmp_path / "run"
    result = run_scenario(out, "--scenario", str(scenario), "--controller", "flc")
    assert result.returncode == 2
    assert str(scenario) in result.stderr
    assert "faults[0].joint" in result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists()
