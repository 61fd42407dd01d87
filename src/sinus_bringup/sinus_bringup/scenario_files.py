"""Scenario files: which master trajectory and which faults a run uses.

A scenario is a YAML file `config/scenarios/<name>.yaml` of sinus_robot_sim (the bridge
that injects the faults owns the catalogue), or any path: `description` (text),
`trajectory` (master_node trajectory name), `duration_s` (> 0), `faults` (a list,
validated by `sinus_robot_sim.faults.parse_faults`) and `link` (the master link's
communication faults, validated by `sinus_robot_sim.link.parse_link`); the bridge reads
the same file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from sinus_common.yaml_errors import describe
from sinus_robot_sim.faults import FaultScenarioError, FaultSpec, parse_faults
from sinus_robot_sim.link import LinkFault, parse_link

TRAJECTORIES = ("sinus_access", "multisine", "steps", "hold")


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path
    description: str
    trajectory: str
    duration_s: float
    faults: tuple[FaultSpec, ...]
    # Torque dither the controller adds (identification runs): PRBS amplitude per joint.
    dither_nm: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    # Communication faults of the master link (the bridge applies them to the setpoints).
    link: tuple[LinkFault, ...] = ()


def scenario_dir() -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("sinus_robot_sim")) / "config" / "scenarios"


def available() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def find(name_or_path: str) -> Path:
    """The file of a catalogued scenario name, or a path to a scenario file."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml"):
        if not candidate.is_file():
            raise ScenarioError(f"{candidate}: no such scenario file")
        # Absolute: the bridge reads the same file, from a process with its own cwd.
        return candidate.resolve()
    path = scenario_dir() / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ScenarioError(
            f"unknown scenario '{name_or_path}'; catalogued: {', '.join(available())}"
        )
    return path


def load(name_or_path: str) -> Scenario:
    path = find(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {describe(exc)}") from exc
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping of fields at the top level")
    known = {"description", "trajectory", "duration_s", "faults", "dither_nm", "link"}
    for key in data:
        if key not in known:
            raise ScenarioError(f"{path}: unknown field '{key}' (fields: {sorted(known)})")
    for key in ("trajectory", "duration_s"):
        if key not in data:
            raise ScenarioError(f"{path}: missing field '{key}'")
    trajectory = data["trajectory"]
    if trajectory not in TRAJECTORIES:
        raise ScenarioError(
            f"{path}: field 'trajectory': '{trajectory}' is not one of {TRAJECTORIES}"
        )
    duration = data["duration_s"]
    if isinstance(duration, bool) or not isinstance(duration, int | float) or duration <= 0:
        raise ScenarioError(f"{path}: field 'duration_s': must be a positive number of seconds")
    dither = data.get("dither_nm", [0.0] * 4)
    if (
        not isinstance(dither, list)
        or len(dither) != 4
        or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and v >= 0 for v in dither
        )
    ):
        raise ScenarioError(
            f"{path}: field 'dither_nm': expected four non-negative torques [N*m], got {dither!r}"
        )
    try:
        faults = parse_faults(data.get("faults"), path)
        link = parse_link(data.get("link"), path)
    except FaultScenarioError as exc:
        raise ScenarioError(str(exc)) from exc
    return Scenario(
        name=path.stem,
        path=path,
        description=str(data.get("description", "")),
        trajectory=str(trajectory),
        duration_s=float(duration),
        faults=faults,
        dither_nm=tuple(float(v) for v in dither),
        link=link,
    )
