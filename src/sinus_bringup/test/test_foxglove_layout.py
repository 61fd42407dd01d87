"""The Foxglove layout in config/foxglove: every panel it places is configured, and every
topic and message field it plots exists in the node graph's contract."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from sinus_bringup.record.bag_io import message_class
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES

LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove" / "sinus_teleop_layout.json"
TOPICS = {t.name: t.msgtype for t in contract.ALL_TOPICS}
PATH = re.compile(r"^(?P<topic>/[\w/]+)\.(?P<field>\w+)\[(?P<index>\d+)\]$")


def _panels(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def _layout() -> dict[str, Any]:
    return json.loads(LAYOUT.read_text())  # type: ignore[no-any-return]


def test_every_placed_panel_is_configured_and_every_configured_one_is_placed() -> None:
    doc = _layout()
    placed = _panels(doc["layout"])
    assert len(placed) == len(set(placed))
    assert set(placed) == set(doc["configById"])


def test_plot_paths_name_real_topics_fields_and_joints() -> None:
    plots = {k: v for k, v in _layout()["configById"].items() if k.startswith("Plot!")}
    assert plots
    for panel, config in plots.items():
        for series in config["paths"]:
            match = PATH.match(series["value"])
            assert match, f"{panel}: {series['value']} is not topic.field[index]"
            topic = match["topic"]
            assert topic in TOPICS, f"{panel}: {topic} is not a graph topic"
            fields = message_class(TOPICS[topic]).get_fields_and_field_types()
            assert match["field"] in fields, f"{panel}: {TOPICS[topic]} has no {match['field']}"
            assert int(match["index"]) < len(JOINT_NAMES)


def test_three_d_and_diagnostics_panels_show_the_backbone_and_the_diagnosis() -> None:
    config = _layout()["configById"]
    three_d = next(v for k, v in config.items() if k.startswith("3D!"))
    assert contract.PLANT_BACKBONE.name in three_d["topics"]
    assert set(three_d["topics"]) <= set(TOPICS)
    assert three_d["followTf"] == contract.BASE_FRAME
    diagnostics = [v for k, v in config.items() if k.startswith("Diagnostic")]
    assert len(diagnostics) == 2
    assert all(v["topicToRender"] == contract.DIAGNOSTICS.name for v in diagnostics)
    detail = next(v for v in diagnostics if "selectedName" in v)
    assert detail["selectedName"] in {f"diagnosis: {j}" for j in JOINT_NAMES}
