"""`benchmark reliability` end to end on two of its cases (the full report is a benchmark,
run by `make bench-reliability`): it writes reliability.json and .md with each case's
verdict and the totals the issue asks for."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_reliability_report_on_two_cases(tmp_path: Path) -> None:
    out = tmp_path / "rel"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "sinus_bringup.benchmark",
            "reliability",
            "--out",
            str(out),
            "--cases",
            "recorder_killed",
            "config_error",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "reliability.json").read_text())
    cases = {c["case"]: c for c in report["cases"]}
    assert set(cases) == {"recorder_killed", "config_error"}
    killed = cases["recorder_killed"]
    assert killed["survived"] and killed["held"], killed
    assert killed["lost_outside_last_chunk"] == 0
    assert killed["recovered_messages"] > 0
    config = cases["config_error"]
    assert config["held"] and config["exit_code"] == 2, config
    assert "kp_typo" in config["message"]
    totals = report["totals"]
    assert totals == {
        "cases": 2,
        "survived": 2,
        "held": 2,
        "bad_inputs_tried": 0,
        "torques_from_bad_input": 0,
        "messages_lost": 0,
    }
    md = (out / "reliability.md").read_text()
    assert "| recorder_killed |" in md and "2 of 2 cases survived" in md
