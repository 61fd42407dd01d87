"""The pure parts of the speed benchmark (sinus_bringup.perf): pairing, rates, agreement."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from sinus_bringup.analysis.realtime import answer_stats, percentile
from sinus_bringup.bench.perf import (
    cpu_seconds,
    lookup,
    markdown,
    outputs_agree,
    rate_from_progress,
    target_met,
)

MS = 1_000_000  # ns
PERIOD = 1 * MS  # 1 kHz


def test_every_state_answered_within_the_period_is_on_time() -> None:
    # States stamped k ms, received 0.1 ms after their stamp; commands 0.4 ms later.
    states = {k * MS: k * MS + 100_000 for k in range(100)}
    commands = {s: t + 400_000 for s, t in states.items()}
    stats = answer_stats(states, commands, PERIOD)
    assert (stats.states, stats.answered, stats.on_time) == (100, 100, 100)
    assert stats.on_time_fraction == 1.0
    assert stats.latency_ms["p50"] == pytest.approx(0.4)
    assert stats.latency_ms["p99"] == pytest.approx(0.4)
    assert stats.latency_ms["max"] == pytest.approx(0.4)


def test_late_and_missing_answers_count_against_on_time() -> None:
    states = {k * MS: k * MS for k in range(10)}
    commands = {
        0: 500_000,  # 0.5 ms: on time
        1 * MS: 2 * MS,  # exactly one period: on time
        2 * MS: 3 * MS + 1,  # a nanosecond over: late
        3 * MS: 8 * MS,  # 5 ms: late
        4 * MS: 4 * MS - 200_000,  # received before its state (recorder order): on time
        # 5..9 never answered
        42 * MS: 43 * MS,  # a command for no recorded state is ignored
    }
    stats = answer_stats(states, commands, PERIOD)
    assert (stats.states, stats.answered, stats.on_time) == (10, 5, 3)
    assert stats.on_time_fraction == pytest.approx(0.3)
    assert stats.answered_fraction == pytest.approx(0.5)
    assert stats.latency_ms["max"] == pytest.approx(5.0)
    assert stats.latency_ms["p50"] == pytest.approx(1.0)  # median of -0.2, 0.5, 1, 1+, 5


def test_no_states_or_no_answers() -> None:
    empty = answer_stats({}, {}, PERIOD)
    assert (empty.states, empty.on_time_fraction, empty.latency_ms["p99"]) == (0, 0.0, None)
    silent = answer_stats({0: 0, MS: MS}, {}, PERIOD)
    assert (silent.answered, silent.on_time_fraction, silent.latency_ms["p50"]) == (0, 0.0, None)


def test_percentile_interpolates() -> None:
    assert percentile([], 50.0) is None
    assert percentile([3.0], 99.0) == 3.0
    assert percentile([float(i) for i in range(101)], 99.0) == pytest.approx(99.0)


def test_progress_rate_leaves_out_the_start_and_the_end() -> None:
    # 200 steps/s from t = 5 s on (after a start-up of 5 s), samples every 0.2 s.
    final = 1001
    samples = [(int(4.8e9), 0), (int(5.0e9), 0)]
    samples += [(int((5.0 + 0.2 * i) * 1e9), 40 * i) for i in range(1, 25)]
    samples += [(int(10.4e9), final), (int(11.0e9), final)]  # reached, then the stop
    assert rate_from_progress(samples, final) == pytest.approx(200.0)
    # repeated samples (polled twice between two writes) change nothing
    assert rate_from_progress(samples + samples[3:6], final) == pytest.approx(200.0)


def test_progress_rate_needs_two_samples_while_stepping() -> None:
    assert rate_from_progress([], 11) is None
    assert rate_from_progress([(0, 0), (10, 5), (20, 11)], 11) is None
    assert rate_from_progress([(10, 5), (10, 5)], 11) is None


def test_outputs_agree_within_the_tolerance_of_the_range() -> None:
    ours = np.array([0.5, 1.0, 1.9])
    span = 1.9  # Table 4's output universe [0.1, 2]
    assert outputs_agree(ours, ours + 0.5e-4 * span, span, 1e-4) == (True, pytest.approx(0.5e-4))
    ok, worst = outputs_agree(ours, ours + np.array([0.0, 2e-4 * span, 0.0]), span, 1e-4)
    assert not ok
    assert worst == pytest.approx(2e-4)
    assert outputs_agree(np.zeros((0,)), np.zeros((0,)), span, 1e-4) == (True, 0.0)


def test_outputs_agree_rejects_nan_and_shape_mismatch() -> None:
    ok, worst = outputs_agree([1.0, math.nan], [1.0, 1.0], 1.0, 1e-3)
    assert not ok
    assert math.isinf(worst)
    with pytest.raises(ValueError, match="shapes differ"):
        outputs_agree(np.zeros(4), np.zeros((1, 4)), 1.0, 1e-3)


def test_targets_and_lookup() -> None:
    report = {"realtime": {"latency_ms": {"p99": 0.7}, "lost": 0}, "core_step_us": 80.0}
    assert lookup(report, "realtime.latency_ms.p99") == 0.7
    assert lookup(report, "realtime.missing.p99") is None
    assert target_met(0.7, "<", 1.0) is True
    assert target_met(80.0, "<=", 50.0) is False
    assert target_met(0, "==", 0) is True
    assert target_met(None, ">=", 0.8) is None
    assert target_met(math.nan, ">=", 0.8) is None


def test_cpu_seconds_of_this_process() -> None:
    spent = cpu_seconds(os.getpid())
    assert spent is not None
    assert spent > 0.0
    assert cpu_seconds(2**22 + 12345) is None  # beyond pid_max: no such process


def test_markdown_of_a_partial_report() -> None:
    report = {
        "machine": {
            "started_utc": "now",
            "cpus": 2,
            "load_1min_start": 1.0,
            "load_1min_end": 1.5,
            "executor": "single",
        },
        "targets": [
            {"name": "core_step_us", "value": 42.0, "op": "<=", "bound": 50.0, "met": True}
        ],
        "core": {
            "core_step_us": 42.0,
            "observer_step_us": 30.0,
            "controller_step_us": 12.0,
            "core_step_us_p90": 50.0,
            "steps": 10,
            "load_1min_before": 1.0,
        },
    }
    text = markdown(report)
    assert "| core_step_us | 42 | <= 50 | yes |" in text
    assert "core step: 42 us median" in text


def test_real_time_holds_only_on_time_without_losses_and_with_the_ftc_check() -> None:
    from sinus_bringup.bench.perf import realtime_holds

    def section(on_time: float, p99: float | None, lost: int, passed: bool) -> dict:
        rt = {"on_time_fraction": on_time, "latency_ms": {"p99": p99}, "lost": lost}
        return {"realtime": {"500": rt}, "ftc_check": {"passed": passed}}

    assert realtime_holds(section(0.995, 1.5, 0, True))
    assert not realtime_holds(section(0.98, 1.5, 0, True))  # late
    assert not realtime_holds(section(0.995, 2.5, 0, True))  # p99 too long
    assert not realtime_holds(section(0.995, None, 0, True))  # nothing answered
    assert not realtime_holds(section(0.995, 1.5, 3, True))  # lost messages
    assert not realtime_holds(section(0.995, 1.5, 0, False))  # tracking or diagnosis off
    assert not realtime_holds({"realtime": {}})  # not measured
