"""The one reader of scenario files both fault lists use, and each loader's errors."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sinus_common.joints import ConfigError
from sinus_robot_sim.faults import FaultScenarioError, load_scenario_faults
from sinus_robot_sim.link import LinkScenarioError, load_scenario_link
from sinus_robot_sim.scenario_yaml import entries, number, read_scenario_mapping

LOADERS = [
    pytest.param(load_scenario_faults, FaultScenarioError, "faults", id="faults"),
    pytest.param(load_scenario_link, LinkScenarioError, "link", id="link"),
]


def test_the_reader_gives_the_top_level_mapping(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("trajectory: steps\nfaults: []\n")
    assert read_scenario_mapping(path, ConfigError) == (
        str(path),
        {"trajectory": "steps", "faults": []},
    )
    path.write_text("")
    assert read_scenario_mapping(path, ConfigError) == (str(path), {})


@pytest.mark.parametrize(("load", "error", "name"), LOADERS)
def test_each_loader_names_the_file_with_its_error_class(
    tmp_path: Path, load: Callable[[Path], tuple[Any, ...]], error: type[ConfigError], name: str
) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text(f"trajectory: steps\n{name}: [\n")
    with pytest.raises(error, match=rf"^{path}: <yaml>: not valid YAML: line 3"):
        load(path)
    path.write_text("- 1\n")
    with pytest.raises(error, match=r"broken\.yaml: <top level>: must be a mapping"):
        load(path)
    with pytest.raises(error, match=r"nothere\.yaml: <file>: cannot read"):
        load(tmp_path / "nothere.yaml")
    path.write_text(f"description: no {name} field\n")
    assert load(path) == ()


def test_entries_check_the_list_shape_before_each_entry_is_used() -> None:
    def listed(items: object) -> list[tuple[int, str]]:
        return [
            (i, where)
            for i, where, _ in entries(
                items,
                "s.yaml",
                name="link",
                what="link faults",
                known=("kind", "onset_s"),
                required=("kind",),
                error=ConfigError,
            )
        ]

    assert listed(None) == [] and listed([]) == []
    assert listed([{"kind": "a"}, {"kind": "b", "onset_s": 1}]) == [(0, "link[0]"), (1, "link[1]")]
    with pytest.raises(ConfigError, match=r"^s\.yaml: link: must be a list of link faults, got 3$"):
        listed(3)
    with pytest.raises(ConfigError, match=r"^s\.yaml: link\[1\]: must be a mapping of fields"):
        listed([{"kind": "a"}, 5])
    with pytest.raises(ConfigError, match=r"link\[0\]\.x: unknown field \(fields: kind, onset_s\)"):
        listed([{"kind": "a", "x": 1}])
    with pytest.raises(ConfigError, match=r"^s\.yaml: link\[0\]\.kind: missing$"):
        listed([{"onset_s": 1}])


@pytest.mark.parametrize(
    ("value", "ok"),
    [
        (1, True),
        (0.5, True),
        (True, False),
        (float("nan"), False),
        (float("inf"), False),
        ("1", False),
        (None, False),
    ],
)
def test_a_number_is_a_finite_int_or_float(value: object, ok: bool) -> None:
    assert number(value) is ok
