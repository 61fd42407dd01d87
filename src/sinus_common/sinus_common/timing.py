"""How a real-time loop keeps time (pure: no rclpy, no clock of its own).

`LoopTiming` is fed, in integer nanoseconds of one clock, the loop's steps and, for each
state the loop sent, when its answer came. Over a sliding window of steps it gives the
achieved rate, the late fraction (states whose answer did not come within one period:
late or never) and the answer latency percentiles, and the status a node publishes
(`plant: timing`, `controller: timing`): OK while the loop keeps its rate and answers
on time, WARN when it falls behind, so a real-time run that degrades says so on
/diagnostics instead of only in the tip error.

Lock-step has no deadlines (the plant waits for each command): the nodes publish no
timing status there, so lock-step bags stay the same run after run.
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: The window the figures are taken over, in steps (2 s at 500 Hz).
WINDOW_STEPS = 1000
#: Above this late fraction (or below RATE_FLOOR of the nominal rate) the loop is WARN.
LATE_WARN = 0.01
RATE_FLOOR = 0.95
#: Judged only once the window holds this many steps (the first ones are the start's).
MIN_STEPS = 50

OK, WARN = 0, 1


class LoopTiming:
    """The timing of a loop of period `period_ns` (see the module docstring)."""

    def __init__(self, period_ns: int, window: int = WINDOW_STEPS) -> None:
        if period_ns <= 0 or window < 2:
            raise ValueError("period_ns must be positive and window at least 2")
        self.period_ns = period_ns
        self.steps: deque[int] = deque(maxlen=window)  # when each step was taken
        self.late: deque[bool] = deque(maxlen=window)  # per sent state: answer late/never
        self.latencies: deque[int] = deque(maxlen=window)  # answer time - state stamp
        self.pending: int | None = None  # the stamp of the state awaiting its answer
        self.answered_pending = False
        self.total_steps = 0
        self.total_late = 0
        self.late_in_window = 0

    def step(self, now_ns: int, sent_stamp_ns: int) -> None:
        """A step was taken at `now_ns` and the state stamped `sent_stamp_ns` sent. The
        state sent before it is late if no answer came for it by now."""
        if self.pending is not None:
            late = not self.answered_pending
            if len(self.late) == self.late.maxlen:
                self.late_in_window -= self.late[0]
            self.late.append(late)
            self.late_in_window += late
            self.total_late += late
        self.steps.append(now_ns)
        self.total_steps += 1
        self.pending = sent_stamp_ns
        self.answered_pending = False

    def answer(self, stamp_ns: int, now_ns: int) -> None:
        """The answer to the state stamped `stamp_ns` came at `now_ns`."""
        latency = now_ns - stamp_ns
        self.latencies.append(latency)
        if stamp_ns == self.pending and latency <= self.period_ns:
            self.answered_pending = True

    def rate_hz(self) -> float | None:
        """Steps per second over the window (None before two steps)."""
        if len(self.steps) < 2 or self.steps[-1] <= self.steps[0]:
            return None
        return (len(self.steps) - 1) * 1e9 / (self.steps[-1] - self.steps[0])

    def late_fraction(self) -> float:
        return self.late_in_window / len(self.late) if self.late else 0.0

    def level(self) -> int:
        """OK, or WARN when the loop is behind its rate or late (cheap: every step)."""
        return self._judge()[0]

    def _judge(self) -> tuple[int, float | None, float]:
        nominal = 1e9 / self.period_ns
        rate = self.rate_hz()
        late = self.late_fraction()
        if len(self.steps) < MIN_STEPS:
            return OK, rate, late
        behind = rate is not None and rate < RATE_FLOOR * nominal
        return (WARN if behind or late > LATE_WARN else OK), rate, late

    def latency_ms(self, q: float) -> float | None:
        if not self.latencies:
            return None
        return float(np.percentile(np.asarray(self.latencies, dtype=np.float64), q)) * 1e-6

    def status(self) -> tuple[int, str, dict[str, object]]:
        """(level, message, values): WARN when the loop is behind its rate or late."""
        nominal = 1e9 / self.period_ns
        level, rate, late = self._judge()
        p99 = self.latency_ms(99.0)
        values: dict[str, object] = {
            "rate_hz": f"{nominal:g}",
            "achieved_rate_hz": "" if rate is None else f"{rate:.1f}",
            "late_fraction": f"{late:.4f}",
            "latency_p50_ms": _ms(self.latency_ms(50.0)),
            "latency_p99_ms": _ms(p99),
            "latency_max_ms": _ms(max(self.latencies) * 1e-6 if self.latencies else None),
            "window_steps": len(self.steps),
            "steps": self.total_steps,
            "late_states": self.total_late,
        }
        if level == WARN:
            what = []
            if rate is not None and rate < RATE_FLOOR * nominal:
                what.append(f"{rate:.0f} of {nominal:g} steps/s")
            if late > LATE_WARN:
                what.append(f"{100 * late:.1f} % of states answered late")
            return WARN, "falling behind: " + ", ".join(what), values
        return OK, f"keeping {nominal:g} Hz", values


def _ms(value: float | None) -> str:
    return "" if value is None else f"{value:.3f}"
