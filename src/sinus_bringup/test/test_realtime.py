"""The real-time figures of a run (analysis.realtime), on streams made by hand."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from sinus_bringup.analysis.realtime import realtime_figures, realtime_line
from sinus_bringup.analysis.rundir import Streams, _joint_stream
from sinus_common import contract

PERIOD = 2_000_000  # 500 Hz
MS = 1_000_000


def stream(rows: list[tuple[int, int]]):  # type: ignore[no-untyped-def]
    """A JointStream of (stamp, recorder receive time) rows."""
    msg = SimpleNamespace(position=[0.0] * 4, velocity=[0.0] * 4, effort=[0.0] * 4)
    return _joint_stream([s for s, _ in rows], [t for _, t in rows], [msg] * len(rows))


def test_states_answered_within_a_period_and_late_and_never() -> None:
    stamps = [k * PERIOD for k in range(4)]
    states = [(s, s + MS // 10) for s in stamps]  # relayed 0.1 ms after the sample
    # step 0 answered 0.5 ms after the state, step 1 after 3 ms (late), step 2 twice
    # (the first counts), step 3 never
    commands = [
        (stamps[0], states[0][1] + MS // 2),
        (stamps[1], states[1][1] + 3 * MS),
        (stamps[2], states[2][1] + MS),
        (stamps[2], states[2][1] + 5 * MS),
    ]
    streams = Streams(
        joints={
            contract.MEASURED_JS.name: stream(states),
            contract.SERVO_JF.name: stream(commands),
            contract.PLANT_MEASURED_JS.name: stream([(s, s) for s in stamps]),
        }
    )
    fig = realtime_figures(streams, 500.0)
    assert (fig["states"], fig["answered"], fig["on_time"]) == (4, 3, 2)
    assert fig["on_time_fraction"] == 0.5
    assert fig["answered_fraction"] == 0.75
    assert fig["latency_ms"]["max"] == pytest.approx(3.0)
    assert fig["latency_ms"]["p50"] == pytest.approx(1.0)
    # from the sample time, step 2's answer (1.1 ms) is still within the period
    assert fig["from_sample"]["on_time_fraction"] == 0.5
    assert fig["plant"]["steps"] == 4
    assert fig["plant"]["steps_per_s"] == pytest.approx(500.0)
    assert fig["plant"]["period_ms"]["max"] == pytest.approx(2.0)
    line = realtime_line(fig)
    assert "50.0 % of states answered within a period" in line
    assert "plant 500 steps/s" in line


def test_a_run_without_answers_says_so() -> None:
    streams = Streams(joints={contract.MEASURED_JS.name: stream([(0, 10), (PERIOD, PERIOD)])})
    fig = realtime_figures(streams, 500.0)
    assert (fig["states"], fig["answered"], fig["on_time_fraction"]) == (2, 0, 0.0)
    assert fig["latency_ms"]["p99"] is None
    assert fig["plant"]["steps_per_s"] is None
    assert "latency p50/p99/max -/-/- ms" in realtime_line(fig)
