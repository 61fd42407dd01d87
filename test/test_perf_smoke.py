"""The speed benchmark end to end with tiny parameters, judged from the perf.json it writes.

Timing targets are not asserted (they depend on the machine and its load); what must
hold is that every measurement ran and produced finite figures, and that the two fuzzy
engines gave the same outputs.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from typing import Any

import pytest


def finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("perf")
    command = [
        sys.executable,
        "-m",
        "sinus_bringup.benchmark",
        "perf",
        "--out",
        str(out),
        *("--ring-laps", "200"),
        *("--lockstep-duration", "1"),
        *("--realtime-duration", "2", "--realtime-rates", "500"),
        *("--ftc-duration", "1.5"),
        *("--core-steps", "200"),
        *("--fuzzy-calls", "50", "--skfuzzy-calls", "3"),
        *("--batch-seeds", "1", "--batch-duration", "0.5", "--match-duration", "1"),
    ]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=600, env=dict(os.environ), check=False
    )
    assert result.returncode == 0, f"perf failed:\n{result.stdout}\n{result.stderr}"
    assert (out / "perf.md").is_file()
    return json.loads((out / "perf.json").read_text())  # type: ignore[no-any-return]


def test_every_headline_figure_is_there_and_finite(report: dict[str, Any]) -> None:
    steps = ("ring_floor_steps_per_s", "lockstep_steps_per_s", "lockstep_ratio")
    for key in (*steps, "core_step_us", "fuzzy_speedup_vs_skfuzzy"):
        assert finite(report[key]), key
    assert report["ring_floor_steps_per_s"] > 0
    assert report["ring"]["laps"] == 200
    from sinus_bringup.run.graph import LAYOUTS

    assert set(report["layouts"]) == set(LAYOUTS)  # every layout, by default
    for layout, section in report["layouts"].items():
        assert finite(section["lockstep"]["steps_per_s"]), layout
        rt = section["realtime"]["500"]
        for key in ("on_time_fraction", "answered_fraction"):
            assert 0.0 <= rt[key] <= 1.0, (layout, key)
        assert rt["states"] > 0 and rt["layout"] == layout
        assert isinstance(rt["lost"], int)
        if rt["answered"]:
            assert finite(rt["latency_ms"]["p50"])
            assert finite(rt["latency_ms"]["p99"])
        ftc = section["ftc_check"]
        assert finite(ftc["lockstep_tip_mean_mm"]) and finite(ftc["realtime_tip_mean_mm"])
        assert len(ftc["faults_lockstep"]) == 2  # actuator_sensor injects two faults
        assert isinstance(ftc["passed"], bool)
    assert isinstance(report["realtime_500_holds_in"], list)
    names = {t["name"] for t in report["targets"]}
    assert names >= {
        "layouts.per-node.lockstep.ratio",
        "layouts.per-node.realtime.500.on_time_fraction",
        "layouts.composed.realtime.1000.latency_ms.p99",
        "layouts.per-node.ftc_check.tip_ratio",
        "core_step_us",
        "fuzzy_speedup_vs_skfuzzy",
    }


def test_cpu_is_measured_for_every_process(report: dict[str, Any]) -> None:
    from sinus_bringup.run.graph import LAYOUTS

    for layout, section in report["layouts"].items():
        processes = {name for name, _nodes in LAYOUTS[layout]}
        for run in (section["lockstep"], section["realtime"]["500"]):
            cpu = run["cpu"]
            assert set(cpu) == processes, layout
            for name, figures in cpu.items():
                assert finite(figures["cpu_s_total"]), (layout, name)
                assert figures["cpu_s_total"] > 0.0, (layout, name)


def test_fuzzy_engines_agree(report: dict[str, Any]) -> None:
    fuzzy = report["fuzzy"]
    assert fuzzy["outputs_equal"] is True
    for kind in ("single", "batch_of_4"):
        assert fuzzy[kind]["outputs_equal"] is True
        assert fuzzy[kind]["max_difference_of_range"] <= fuzzy["tolerance_of_range"]
        assert finite(fuzzy[kind]["speedup"])


def test_the_batch_engine_ran_the_matrix_and_matches_the_graph(report: dict[str, Any]) -> None:
    batch = report["batch"]
    assert batch["runs"] == 4 * 3 * 1
    assert finite(report["batch_matrix_wall_s"]) and report["batch_matrix_wall_s"] > 0
    assert batch["match"]["max_abs_diff"] <= 1e-9
    assert batch["match"]["diagnosis_equal"]
    assert report["batch_matches_ros"] is True
