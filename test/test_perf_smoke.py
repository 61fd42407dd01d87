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
        *("--realtime-duration", "2"),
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
    rt = report["realtime"]
    for key in ("on_time_fraction", "answered_fraction"):
        assert 0.0 <= rt[key] <= 1.0, key
    assert rt["states"] > 0
    assert isinstance(rt["lost"], int)
    if rt["answered"]:
        assert finite(rt["latency_ms"]["p50"])
        assert finite(rt["latency_ms"]["p99"])
    assert {t["name"] for t in report["targets"]} >= {
        "lockstep_ratio",
        "realtime.on_time_fraction",
        "realtime.latency_ms.p99",
        "realtime.lost",
        "core_step_us",
        "fuzzy_speedup_vs_skfuzzy",
    }


def test_cpu_is_measured_for_every_node(report: dict[str, Any]) -> None:
    nodes = {"recorder", "plant", "bridge", "diagnosis", "controller", "master"}
    for section in ("lockstep", "realtime"):
        cpu = report[section]["cpu"]
        assert set(cpu) == nodes, section
        for name, figures in cpu.items():
            assert finite(figures["cpu_s_total"]), (section, name)
            assert figures["cpu_s_total"] > 0.0, (section, name)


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
