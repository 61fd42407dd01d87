from __future__ import annotations

from pathlib import Path

import pytest
from sinus_bringup.scenario_files import ScenarioError

from sinus_bringup import scenario_files

CATALOGUE = Path(__file__).resolve().parents[1] / "config" / "scenarios"


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return str(path)


def test_catalogued_normal_scenario_loads() -> None:
    scenario = scenario_files.load(str(CATALOGUE / "normal.yaml"))
    assert scenario.name == "normal"
    assert scenario.trajectory == "sinus_access"
    assert scenario.duration_s == pytest.approx(20.0)
    assert scenario.faults == ()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("trajectory: sinus_access\n", r"bad\.yaml: missing field 'duration_s'"),
        ("trajectory: spiral\nduration_s: 3\n", r"bad\.yaml: field 'trajectory': 'spiral'"),
        ("trajectory: steps\nduration_s: -1\n", r"bad\.yaml: field 'duration_s'"),
        ("trajectory: steps\nduration_s: 3\nfault: []\n", r"bad\.yaml: unknown field 'fault'"),
        ("- a\n- b\n", r"bad\.yaml: expected a mapping"),
        ("trajectory: [\n", r"bad\.yaml: not valid YAML"),
    ],
)
def test_bad_scenario_files_name_file_and_field(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        scenario_files.load(write(tmp_path, text))


def test_missing_scenario_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"nothere\.yaml: no such scenario file"):
        scenario_files.load(str(tmp_path / "nothere.yaml"))
