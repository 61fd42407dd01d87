"""What the launcher asks of each process (real-time priority) and what the orchestration
expects of the graph in each layout (in-process inputs have no DDS subscription)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest

from sinus_bringup.run.graph import EXPECTED_GRAPH, LAYOUTS, expected_graph, in_process_readers
from sinus_bringup.run.launch import process_priority
from sinus_bringup.run.options import RunOptions, add_rt_priority_argument
from sinus_common import contract


def test_real_time_priorities_by_process() -> None:
    assert process_priority(("plant",), 40) == 40
    assert process_priority(("plant", "bridge", "diagnosis", "controller"), 40) == 40
    assert process_priority(("master",), 40) == 41
    assert process_priority(("recorder",), 40) == 30
    assert process_priority(("recorder",), 5) == 1
    for nodes in (("plant",), ("master",), ("recorder",)):
        assert process_priority(nodes, 0) == 0  # off: normal scheduling for all


def test_rt_priority_argument_refuses_what_is_not_a_priority() -> None:
    parser = argparse.ArgumentParser()
    add_rt_priority_argument(parser)
    assert parser.parse_args([]).rt_priority is None
    assert parser.parse_args(["--rt-priority", "0"]).rt_priority == 0
    for bad in ("-1", "98", "high"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--rt-priority", bad])


def test_real_time_scheduling_is_the_default_only_where_the_loop_fits_one_core() -> None:
    def opts(**kw: Any) -> RunOptions:
        return RunOptions(scenario="normal", controller="flc", duration_s=1.0, out=Path("x"), **kw)

    assert opts(mode="realtime", layout="loop").effective_rt_priority == 40
    assert opts(mode="realtime", layout="per-node").effective_rt_priority == 0
    assert opts(mode="realtime", layout="per-node", rt_priority=30).effective_rt_priority == 30
    assert opts(mode="lockstep", layout="loop", rt_priority=30).effective_rt_priority == 0


def test_the_expected_graph_leaves_out_what_is_read_in_process() -> None:
    per_node = expected_graph(lockstep=True, observer_based=True, layout="per-node")
    loop = expected_graph(lockstep=True, observer_based=True, layout="loop")
    composed = expected_graph(lockstep=True, observer_based=True, layout="composed")
    for layout in LAYOUTS:
        assert in_process_readers(layout, contract.MASTER_SETPOINT_JS.name) == ()
    assert in_process_readers("per-node", contract.MEASURED_JS.name) == ()
    assert in_process_readers("loop", contract.MEASURED_JS.name) == ("diagnosis", "controller")
    assert in_process_readers("composed", contract.SERVO_JF.name) == ("diagnosis",)
    # per node nothing changes; in the loop only the recorder reads the loop's streams
    assert per_node[contract.MEASURED_JS.name] == EXPECTED_GRAPH[contract.MEASURED_JS.name]
    for topic in (contract.MEASURED_JS, contract.SERVO_JF, contract.PLANT_SERVO_JF):
        assert loop[topic.name] == (1, 1)
    # composed: the bridge (slave side) still reads the controller's commands over DDS
    assert composed[contract.SERVO_JF.name] == (1, 2)
    assert composed[contract.MASTER_SETPOINT_JS.name] == per_node[contract.MASTER_SETPOINT_JS.name]
    assert loop[contract.FDI_STATE_ESTIMATE.name] == (1, 1)
    assert per_node[contract.FDI_STATE_ESTIMATE.name] == (1, 2)
