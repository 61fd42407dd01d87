"""Configuration errors: a malformed scenario, parameter or model file stops a run with
one line naming the file and the field, a non-zero exit, and no run directory left."""

from __future__ import annotations

from pathlib import Path

import pytest
from scenario_runs import run_scenario

CASES = {
    # name: (file name, text, what the one line must say)
    "yaml": ("p.yaml", "controller: {kp: [1, 2}\n", "not valid YAML: line 1, column"),
    "node": ("p.yaml", "controler:\n  kp: [1.0, 1.0, 1.0, 1.0]\n", "controler: not a node"),
    "managed": ("p.yaml", "controller:\n  controller: oflc\n", "controller.controller: set by"),
    "value": ("p.yaml", "controller:\n  kd: [1, 'a']\n", "controller.kd: [1, 'a'] is not"),
    "unknown": (
        "p.yaml",
        "controller:\n  kp_typo: 3.0\n",
        "controller.kp_typo: node controller has no parameter kp_typo",
    ),
    "range": (
        "p.yaml",
        "diagnosis:\n  diagnostics_period_s: -1.0\n",
        "diagnosis.diagnostics_period_s: -1.0 out of range",
    ),
    "type": (
        "p.yaml",
        "controller:\n  dither_hold_steps: abc\n",
        "controller.dither_hold_steps: expected an int, got 'abc'",
    ),
    "rule": (  # a cross-field rule of the struct, once the overrides are merged
        "p.yaml",
        "plant:\n  initial_position: [0.0, 0.0]\n",
        "plant: initial_position, encoder_noise_std and torque_noise_std need 4 values each",
    ),
}


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in stderr
    return lines[0]


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_parameters_file_is_named_and_leaves_no_run(tmp_path: Path, case: str) -> None:
    name, text, expected = CASES[case]
    params = tmp_path / name
    params.write_text(text)
    out = tmp_path / "run"
    result = run_scenario(out, "--scenario", "normal", "--duration", "0.2", "--params", str(params))
    assert result.returncode == 2, result.stderr
    line = _one_error_line(result.stderr)
    assert expected in line
    assert str(params) in line  # checked before anything started: the file is named
    assert not out.exists()


def test_a_bad_model_file_is_named_and_leaves_no_run(tmp_path: Path) -> None:
    model = tmp_path / "model.yaml"
    model.write_text("format: sinus_fdi_observer/model\narx: {a: 3}\n")
    params = tmp_path / "p.yaml"
    params.write_text(f"diagnosis:\n  model_file: {model}\n")
    out = tmp_path / "run"
    result = run_scenario(out, "--scenario", "normal", "--duration", "0.2", "--params", str(params))
    assert result.returncode == 2
    line = _one_error_line(result.stderr)
    assert line.startswith(f"error: diagnosis.model_file: {model}: ")
    assert not out.exists()


def test_a_bad_scenario_file_is_named_and_leaves_no_run(tmp_path: Path) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text("name: s\ntrajectory: sinus_access\nduration_s: -3\n")
    out = tmp_path / "run"
    result = run_scenario(out, "--scenario", str(scenario))
    assert result.returncode == 2
    line = _one_error_line(result.stderr)
    assert str(scenario) in line and "duration_s" in line
    assert not out.exists()


def test_good_overrides_reach_the_node_and_are_recorded(tmp_path: Path) -> None:
    import yaml

    params = tmp_path / "p.yaml"
    params.write_text("controller:\n  ros__parameters:\n    dither_hold_steps: 7\n")
    out = tmp_path / "run"
    result = run_scenario(out, "--scenario", "normal", "--duration", "0.2", "--params", str(params))
    assert result.returncode == 0, result.stderr
    recorded = yaml.safe_load((out / "params.yaml").read_text())
    assert recorded["controller"]["ros__parameters"]["dither_hold_steps"] == 7
