"""sinus_bringup's side of the master link's faults (sinus_robot_sim.link): the scenario
loader, the orchestration and the batch engine, which does not model the link."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sinus_bringup import batch, scenario_files
from sinus_bringup.engine.batch import run
from sinus_robot_sim.link import LinkFault


def test_scenario_loader_names_file_and_field(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(
        "trajectory: sinus_access\nduration_s: 3\n"
        "link:\n  - {kind: drop, onset_s: 1, end_s: 2, probability: 1.5}\n"
    )
    with pytest.raises(scenario_files.ScenarioError) as info:
        scenario_files.load(str(path))
    assert str(info.value) == f"{path}: link[0].probability: must be in [0, 1], got 1.5"
    path.write_text(
        "trajectory: sinus_access\nduration_s: 3\n"
        "link:\n  - {kind: delay, onset_s: 1, end_s: 2, delay_s: 0.05}\n"
    )
    assert scenario_files.load(str(path)).link == (
        LinkFault(index=0, kind="delay", onset_s=1.0, end_s=2.0, delay_s=0.05),
    )


def test_the_orchestration_stops_on_a_bad_link_with_one_line(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(
        "trajectory: sinus_access\nduration_s: 3\nlink:\n  - {kind: delay, onset_s: 1}\n"
    )
    out = tmp_path / "run"
    command = [sys.executable, "-m", "sinus_bringup.scenario", "--scenario", str(path)]
    result = subprocess.run(
        [*command, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == [
        f"error: {path}: link[0].delay_s: missing (kind delay: its fields: "
        "kind, onset_s, end_s, delay_s)"
    ], result.stderr
    assert not out.exists()


def test_the_batch_engine_refuses_a_link_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(scenario_files.ScenarioError, match=r"link: the batch engine does not"):
        run(str(scenario_files.find("link_drop")))
    assert batch.main(["--scenario", "link_delay", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "link_delay.yaml: link:" in err[0]
