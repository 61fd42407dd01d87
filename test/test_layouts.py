"""The process layouts (`--layout`, run.graph.LAYOUTS): the same nodes, names and topics
whether each node has a process of its own or several share one, and in lock-step the
same recorded run, message for message."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_typestore
from scenario_runs import run_fixture, run_scenario

from sinus_bringup.record.bag_io import read_raw_messages
from sinus_bringup.run.graph import LAYOUTS, NODE_NAMES
from sinus_common import contract

RUN = (
    *("--scenario", "actuator_sensor", "--controller", "adaptive"),
    *("--duration", "1.5", "--seed", "3"),
)
per_node_run = run_fixture("layouts", "per_node", *RUN, "--layout", "per-node")
composed_run = run_fixture("layouts", "composed", *RUN, "--layout", "composed")
loop_run = run_fixture("layouts", "loop", *RUN, "--layout", "loop")

_TYPES = get_typestore(Stores.ROS2_JAZZY)


def payloads(bag: Path) -> dict[str, list[bytes]]:
    """Every topic's messages, in recorded order, as CDR re-serialised by rosbags: the
    middleware leaves the alignment padding after strings uninitialised, so two equal
    messages can differ in those bytes as sent."""
    msgtypes = {t.name: t.msgtype for t in contract.ALL_TOPICS}
    out: dict[str, list[bytes]] = {}
    for m in read_raw_messages(bag):
        msgtype = msgtypes[m.topic]
        msg = _TYPES.deserialize_cdr(m.data, msgtype)
        out.setdefault(m.topic, []).append(bytes(_TYPES.serialize_cdr(msg, msgtype)))
    return out


def test_every_layout_holds_every_node_once() -> None:
    for layout, groups in LAYOUTS.items():
        nodes = [n for _, group in groups for n in group]
        assert sorted(nodes) == sorted(NODE_NAMES), layout
        assert ("recorder", ("recorder",)) in groups, layout  # stopped last, alone


def test_composed_runs_the_graph_in_fewer_processes(
    composed_run: tuple[Path, dict[str, Any]],
) -> None:
    out, summary = composed_run
    logs = sorted(p.stem for p in (out / "logs").glob("*.log"))
    assert logs == sorted(name for name, _ in LAYOUTS["composed"])
    # every node still reports as itself, under its own name
    assert sorted(p.stem for p in (out / "stats").glob("*.json")) == sorted(NODE_NAMES)
    assert summary["lost"] == 0
    assert summary["options"]["layout"] == "composed"
    # the graph as the orchestration saw it names every node as itself
    seen = {
        name
        for endpoints in summary["graph"].values()
        for names in endpoints.values()
        for name in names
    }
    assert seen >= set(NODE_NAMES)


def assert_same_run(
    first_run: tuple[Path, dict[str, Any]], second_run: tuple[Path, dict[str, Any]]
) -> None:
    first = payloads(first_run[0] / "bag")
    second = payloads(second_run[0] / "bag")
    assert first.keys() == second.keys()
    for topic in first:
        if topic == contract.DIAGNOSTICS.name:
            # several publishers: how their streams interleave on arrival is not a
            # property of the run, each one's messages are
            assert sorted(first[topic]) == sorted(second[topic]), topic
        else:
            assert first[topic] == second[topic], topic
    assert first_run[1]["tip_error_mm"] == second_run[1]["tip_error_mm"]


def test_lockstep_bags_are_the_same_in_both_layouts(
    per_node_run: tuple[Path, dict[str, Any]], composed_run: tuple[Path, dict[str, Any]]
) -> None:
    assert_same_run(per_node_run, composed_run)


def test_lockstep_bags_are_the_same_with_the_loop_handed_over_in_process(
    per_node_run: tuple[Path, dict[str, Any]], loop_run: tuple[Path, dict[str, Any]]
) -> None:
    """In `--layout loop` the loop's messages go from node to node by direct call
    (`sinus_common.node.link_local`); the recorder still gets every one over DDS, and
    the run is the same, message for message."""
    assert_same_run(per_node_run, loop_run)
    stats = json.loads((loop_run[0] / "stats" / "controller.json").read_text())
    assert contract.MEASURED_JS.name in stats["local_inputs"]
    assert loop_run[1]["lost"] == 0


def test_a_kill_takes_down_the_nodes_sharing_the_process(tmp_path: Path) -> None:
    result = run_scenario(
        tmp_path / "run",
        *("--scenario", "normal", "--controller", "oflc", "--duration", "2"),
        *("--layout", "composed", "--kill", "diagnosis@0.5"),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    actions = [(i["node"], i["action"]) for i in summary["interventions"]]
    assert actions == [("diagnosis", "SIGKILL"), ("controller", "SIGKILL")]
    # without its controller the slave is braked, and the run still ends and records
    assert summary["lost"] == 0
