"""The rates of a campaign's table: by fault kind, joint, profile and observer (pure).

Over the fault rows of the runs that ran (no error): the fraction detected, the fraction
identified correctly (`fdi_score`: own joint, expected class), the median detection
delay; over the runs: the fraction with at least one false alarm (healthy runs apart,
they are the false-alarm rate proper). Rows come as dicts (`pyarrow.Table.to_pylist`).
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

Row = Mapping[str, Any]
GROUPS = ("kind", "joint", "profile", "observer", "controller", "n_faults")


@dataclass(frozen=True)
class Rates:
    label: str
    faults: int
    detected: float
    correct: float
    delay_median_ms: float | None
    runs: int
    false_alarm_runs: float


def fault_rows(rows: Iterable[Row]) -> list[Row]:
    """The rows of a fault (not of a healthy run) whose run ran."""
    return [r for r in rows if r["fault"] >= 0 and r["error"] is None]


def rates(label: str, rows: Sequence[Row]) -> Rates:
    faults = fault_rows(rows)
    delays = [r["detection_delay_ms"] for r in faults if r["detection_delay_ms"] is not None]
    runs = {r["run_id"]: r for r in rows if r["error"] is None}
    n = len(faults)
    return Rates(
        label=label,
        faults=n,
        detected=sum(bool(r["detected"]) for r in faults) / n if n else float("nan"),
        correct=sum(bool(r["correct"]) for r in faults) / n if n else float("nan"),
        delay_median_ms=statistics.median(delays) if delays else None,
        runs=len(runs),
        false_alarm_runs=(
            sum(1 for r in runs.values() if (r["false_alarms"] or 0) > 0) / len(runs)
            if runs
            else float("nan")
        ),
    )


def by(rows: Sequence[Row], field: str) -> list[Rates]:
    """Rates per value of `field` (a fault field groups fault rows; a run field, runs)."""
    values = sorted({str(r[field]) for r in rows if r[field] is not None and r["fault"] >= 0})
    return [rates(v, [r for r in rows if str(r[field]) == v]) for v in values]


def healthy_false_alarm_rate(rows: Sequence[Row], **match: Any) -> tuple[int, float]:
    """(healthy runs, the fraction with a false alarm), of the rows matching `match`."""
    runs = {
        r["run_id"]: r
        for r in rows
        if r["fault"] < 0 and r["error"] is None and all(r[k] == v for k, v in match.items())
    }
    if not runs:
        return 0, float("nan")
    return len(runs), sum(1 for r in runs.values() if r["false_alarms"] > 0) / len(runs)


def _pct(v: float) -> str:
    return "   -" if v != v else f"{100.0 * v:5.1f}"


def lines(rows: Sequence[Row]) -> list[str]:
    """What `campaign summary` prints."""
    runs = {r["run_id"]: r for r in rows}
    errors = [r for r in runs.values() if r["error"] is not None]
    name = rows[0]["campaign"] if rows else "?"
    wall = sum(r["wall_time_s"] for r in runs.values())
    cpu = [r["cpu_time_s"] for r in runs.values() if r.get("cpu_time_s") is not None]
    cpu_text = f" ({sum(cpu):.0f} s of CPU over {len(cpu)} runs)" if cpu else ""
    out = [
        f"campaign {name}: {len(runs)} runs, {len(fault_rows(rows))} scored faults, "
        f"{len(errors)} runs failed; {wall:.0f} s of run time on the workers{cpu_text}",
    ]
    n_healthy, fa = healthy_false_alarm_rate(rows)
    if n_healthy:
        out.append(f"healthy runs: {n_healthy}, with a false alarm: {_pct(fa).strip()} %")
    header = (
        f"  {'':<22} {'faults':>6} {'detected%':>9} {'correct%':>8} {'delay ms':>9} "
        f"{'runs':>5} {'FA runs%':>8}"
    )
    for field in GROUPS:
        groups = by(rows, field)
        if not groups:
            continue
        out.append(f"by {field}:")
        out.append(header)
        for g in groups:
            delay = "-" if g.delay_median_ms is None else f"{g.delay_median_ms:.0f}"
            out.append(
                f"  {g.label:<22} {g.faults:>6} {_pct(g.detected):>9} {_pct(g.correct):>8} "
                f"{delay:>9} {g.runs:>5} {_pct(g.false_alarm_runs):>8}"
            )
    total = rates("all", rows)
    out.append(
        f"all faults: {total.faults}, detected {_pct(total.detected).strip()} %, identified "
        f"correctly {_pct(total.correct).strip()} %"
    )
    for r in errors[:5]:
        out.append(f"failed run {r['run_id']}: {r['error']}")
    if len(errors) > 5:
        out.append(f"... and {len(errors) - 5} more failed runs (the table's error column)")
    return out
