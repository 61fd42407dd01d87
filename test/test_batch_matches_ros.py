"""The batch engine computes what the lock-step graph computes: one short graph run per
control law family, the same scenario, controller, observer and seed in the batch engine,
compared stream by stream (sinus_bringup.engine.compare.compare_with_bag)."""

from __future__ import annotations

from typing import Any

import pytest
from scenario_runs import SEED, finished_run

from sinus_bringup.engine import batch
from sinus_bringup.engine.compare import compare_with_bag

SCENARIO = "actuator_sensor"  # both faults from 1 s: detection, identification, estimates
OBSERVER = "ts_rflo"
DURATION_S = 3.0
TOLERANCE = 1e-9


@pytest.fixture(scope="module", params=["adaptive", "flc"])
def graph_and_batch(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[dict[str, Any], batch.BatchResult, dict[str, Any]]:
    controller = request.param
    out = tmp_path_factory.mktemp("batch_vs_ros") / f"{SCENARIO}_{controller}"
    summary = finished_run(
        out,
        *("--scenario", SCENARIO, "--controller", controller, "--observer", OBSERVER),
        *("--duration", str(DURATION_S), "--seed", str(SEED)),
    )
    result = batch.run(SCENARIO, controller, OBSERVER, SEED, DURATION_S)
    return summary, result, compare_with_bag(result, out / "bag")


def test_every_stream_matches_the_graph(
    graph_and_batch: tuple[dict[str, Any], batch.BatchResult, dict[str, Any]],
) -> None:
    summary, result, report = graph_and_batch
    assert summary["lost"] == 0
    # A graph controller that answered a state without its estimates (they came later
    # than its wall-clock wait, e.g. on a machine far too busy) ran another loop.
    assert report["graph_fallback_steps"] == 0, "the graph run fell back to the FLC"
    stamps = report["stamps"]
    assert stamps["batch"] == stamps["bag"] == stamps["common"] == result.summary["steps"] + 1
    assert stamps["missing_in_batch"] == 0
    assert all(n == 0 for n in stamps["missing_in_bag"].values()), stamps["missing_in_bag"]
    worst = {k: v for k, v in report["max_abs_diff"].items() if not v <= TOLERANCE}
    assert not worst, f"streams differing by more than {TOLERANCE}: {worst}"
    # and in fact to the bit: the same cores on the same float64 values, in the same order
    assert report["all_bit_identical"], [k for k, v in report["bit_identical"].items() if not v]


def test_the_diagnoses_match_the_graph(
    graph_and_batch: tuple[dict[str, Any], batch.BatchResult, dict[str, Any]],
) -> None:
    summary, result, report = graph_and_batch
    diagnosis = report["diagnosis"]
    assert diagnosis["equal"], (diagnosis["batch"], diagnosis["bag"])
    assert diagnosis["batch"]["deflection"]["identified_as"] == "actuator_sensor"
    assert result.summary["faults"] == summary["faults"]
    assert result.summary["false_alarms"] == summary["false_alarms"]
    assert result.summary["tip_error_mm"] == pytest.approx(summary["tip_error_mm"], abs=1e-12)
