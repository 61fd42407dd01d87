from __future__ import annotations

from pathlib import Path

import pytest

from sinus_bringup import scenario_files
from sinus_bringup.scenario_files import ScenarioError

# The catalogue lives with the bridge that injects its faults (sinus_robot_sim).
CATALOGUE = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "scenarios"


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
        ("trajectory: steps\nduration_s: 3\nfaults: 3\n", r"bad\.yaml: faults: must be a list"),
        (
            "trajectory: steps\nduration_s: 3\nfaults:\n"
            "  - {kind: encoder_bias, joint: rotation, onset_s: 1, magnitude: 0.1}\n"
            "  - {kind: encoder_bias, joint: rotation, onset_s: 1, magnitude: 0.1}\n"
            "  - {kind: encoder_bias, joint: rotation, onset_s: -1, magnitude: 0.1}\n",
            r"bad\.yaml: faults\[2\]\.onset_s: must be >= 0$",
        ),
        (
            "trajectory: steps\nduration_s: 3\nfaults:\n"
            "  - {kind: actuator_bias, joint: wrist, onset_s: 1, magnitude: 0.1}\n",
            r"bad\.yaml: faults\[0\]\.joint: unknown joint 'wrist'",
        ),
    ],
)
def test_bad_scenario_files_name_file_and_field(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        scenario_files.load(write(tmp_path, text))


def test_faults_are_parsed_into_specs() -> None:
    scenario = scenario_files.load(str(CATALOGUE / "actuator_sensor.yaml"))
    assert scenario.duration_s == pytest.approx(3.0)
    assert [(f.kind, f.joint, f.onset_s) for f in scenario.faults] == [
        ("actuator_bias", "deflection", 1.0),
        ("encoder_bias", "deflection", 1.0),
    ]
    assert scenario.path.is_absolute()


def test_installed_catalogue_is_sinus_robot_sim_s() -> None:
    pytest.importorskip("ament_index_python")
    directory = scenario_files.scenario_dir()
    assert directory.parts[-4:] == ("share", "sinus_robot_sim", "config", "scenarios")
    names = scenario_files.available()
    assert {p.stem for p in CATALOGUE.glob("*.yaml")} <= set(names)
    for name in names:
        scenario = scenario_files.load(name)
        assert scenario.path.parent == scenario_files.scenario_dir()


def test_missing_scenario_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"nothere\.yaml: no such scenario file"):
        scenario_files.load(str(tmp_path / "nothere.yaml"))
