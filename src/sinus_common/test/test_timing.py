"""LoopTiming: achieved rate, late fraction, latency, and the status it gives."""

from __future__ import annotations

import pytest

from sinus_common.timing import MIN_STEPS, OK, WARN, LoopTiming

P = 2_000_000  # 500 Hz


def run(
    timing: LoopTiming,
    steps: int,
    *,
    period: int = P,
    latency: int | None = P // 4,
    late_every: int = 0,
) -> None:
    """`steps` steps `period` apart, each state answered after `latency` (None: never;
    every `late_every`-th one after two periods)."""
    t = timing.steps[-1] + period if timing.steps else 0
    for k in range(steps):
        timing.step(t, t)
        if latency is not None:
            late = late_every and k % late_every == 0
            timing.answer(t, t + (2 * period if late else latency))
        t += period


def test_a_loop_on_time_is_ok() -> None:
    timing = LoopTiming(P)
    run(timing, 200)
    level, text, values = timing.status()
    assert (level, text) == (OK, "keeping 500 Hz")
    assert timing.rate_hz() == pytest.approx(500.0)
    assert timing.late_fraction() == 0.0
    assert values["latency_p99_ms"] == "0.500"
    assert values["late_states"] == 0


def test_late_answers_and_a_slow_loop_are_warned() -> None:
    timing = LoopTiming(P)
    run(timing, 200, late_every=10)
    level, text, values = timing.status()
    # the last state's answer is judged at the next step: 20 late of 199
    assert level == WARN and "10.1 % of states answered late" in text
    assert timing.late_fraction() == pytest.approx(20 / 199)
    assert values["late_states"] == 20
    slow = LoopTiming(P)
    run(slow, 200, period=3 * P // 2)  # 333 steps/s
    level, text, _ = slow.status()
    assert level == WARN and "333 of 500 steps/s" in text


def test_an_answer_that_never_comes_is_late_and_the_window_forgets() -> None:
    timing = LoopTiming(P, window=100)
    run(timing, 100, latency=None)
    assert timing.late_fraction() == pytest.approx(1.0)
    run(timing, 101)  # a window of good steps later, the late ones are gone
    assert timing.late_fraction() == 0.0
    assert timing.level() == OK
    assert timing.total_late == 100


def test_the_start_is_not_judged() -> None:
    timing = LoopTiming(P)
    run(timing, MIN_STEPS - 1, latency=None)
    assert timing.level() == OK


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="period_ns"):
        LoopTiming(0)
