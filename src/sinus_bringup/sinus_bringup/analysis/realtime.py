"""How a real-time run kept time, from its bag: each state paired with the command that
answers it (the same stamp), on-time fraction, latency, the plant's achieved rate.

Every real-time run's summary.json holds these figures (`realtime`), and `benchmark perf`
reports them. Times are the recorder's receive times (bag log times, system clock) and
the stamps, the plant's sample times on the same clock.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from sinus_bringup.analysis.rundir import JointStream, Streams
from sinus_common import contract


@dataclass(frozen=True)
class AnswerStats:
    """How the states of a real-time run were answered (see `answer_stats`)."""

    states: int
    answered: int
    on_time: int
    on_time_fraction: float
    answered_fraction: float
    latency_ms: dict[str, float | None]


def percentile(values: Sequence[float], q: float) -> float | None:
    """The q-th percentile (0-100, linear interpolation) of `values`, None if empty."""
    if len(values) == 0:
        return None
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


def answer_stats(
    states: Mapping[int, int], commands: Mapping[int, int], period_ns: int
) -> AnswerStats:
    """Pair each state with the command carrying its stamp.

    `states` and `commands` map a message stamp [ns] to its receive time [ns] (the first
    receipt when a stamp came twice). A state is answered when a command with its stamp
    exists, and on time when that command was received at most `period_ns` after the
    state. Latencies (command receipt - state receipt, ms) over the answered states:
    p50, p99, max (None when nothing was answered).
    """
    latencies = [(commands[s] - t) * 1e-6 for s, t in states.items() if s in commands]
    on_time = sum(1 for x in latencies if x <= period_ns * 1e-6)
    n = len(states)
    return AnswerStats(
        states=n,
        answered=len(latencies),
        on_time=on_time,
        on_time_fraction=on_time / n if n else 0.0,
        answered_fraction=len(latencies) / n if n else 0.0,
        latency_ms={
            "p50": percentile(latencies, 50.0),
            "p99": percentile(latencies, 99.0),
            "max": max(latencies) if latencies else None,
        },
    )


def first_receipts(stream: JointStream) -> dict[int, int]:
    """Header stamp [ns] -> the recorder's first receive time [ns] of that stamp."""
    out: dict[int, int] = {}
    for stamp, log_ns in zip(stream.stamps.tolist(), stream.log_ns.tolist(), strict=True):
        out.setdefault(int(stamp), int(log_ns))
    return out


def plant_rate(stamps: Sequence[int]) -> dict[str, Any]:
    """The plant's steps, steps per second and period percentiles [ms] from its stamps."""
    ordered = np.array(sorted(set(stamps)), dtype=np.int64)
    periods = np.diff(ordered) * 1e-6
    span_s = (ordered[-1] - ordered[0]) * 1e-9 if len(ordered) > 1 else 0.0
    return {
        "steps": len(ordered),
        "steps_per_s": (len(ordered) - 1) / span_s if span_s > 0 else None,
        "period_ms": {
            "p50": percentile(list(periods), 50.0),
            "p99": percentile(list(periods), 99.0),
            "max": float(periods.max()) if len(periods) else None,
        },
    }


def realtime_figures(streams: Streams, rate_hz: float) -> dict[str, Any]:
    """The real-time figures of a run: states (/slave/measured_js) answered by commands
    (/slave/servo_jf) within one period of their receipt and of their sample time, the
    latencies, and the plant's achieved rate (/slave/plant/measured_js)."""
    period_ns = round(1e9 / rate_hz)
    states = first_receipts(streams.joint(contract.MEASURED_JS.name))
    commands = first_receipts(streams.joint(contract.SERVO_JF.name))
    received = answer_stats(states, commands, period_ns)
    sampled = answer_stats({s: s for s in states}, commands, period_ns)
    return {
        **asdict(received),
        "latency_measured": "recorder receive time of /slave/servo_jf minus that of "
        "/slave/measured_js with the same stamp",
        "from_sample": {
            "on_time_fraction": sampled.on_time_fraction,
            "latency_ms": sampled.latency_ms,
            "measured": "recorder receive time of /slave/servo_jf minus its stamp "
            "(the plant's sample time of the state it answers)",
        },
        "plant": plant_rate(streams.joint(contract.PLANT_MEASURED_JS.name).stamps.tolist()),
        "rate_hz": rate_hz,
    }


def realtime_line(figures: Mapping[str, Any]) -> str:
    """One line of a run's real-time figures, for the command's output."""
    lat = figures["latency_ms"]
    rate = figures["plant"]["steps_per_s"]

    def ms(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f}"

    return (
        f"real time at {figures['rate_hz']:g} Hz: plant {rate or 0.0:.0f} steps/s, "
        f"{100 * figures['on_time_fraction']:.1f} % of states answered within a period, "
        f"latency p50/p99/max {ms(lat['p50'])}/{ms(lat['p99'])}/{ms(lat['max'])} ms"
    )
