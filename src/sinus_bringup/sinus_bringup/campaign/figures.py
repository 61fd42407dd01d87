"""The figures of a campaign's table, and an index page (PNG, matplotlib's Agg backend).

- `roc.png`: per observer, the detection rate (fault rows) against the false-alarm rate
  (the fraction of runs with a false alarm), one point per threshold scale (binned into
  quantiles when the scale was sampled from a range), joined in order of the scale;
- `delays.png`: the detection delays of the detected faults per kind (log scale);
- `detectability.png`: per kind, the fraction detected and identified correctly against
  the relative magnitude (log-spaced bins of |magnitude_rel|), one line per joint, the
  smallest magnitude from which every bin reaches 90 % marked (`detectability`);
- `tip_error.png`: as the paper's Fig. 24 over the whole campaign: per fault class of
  the run and controller, the mean over runs of each run's mean tip error, whiskers the
  10th and 90th percentiles of the runs.

`index.html` shows them with the summary's lines and the 90 % table.
"""

from __future__ import annotations

import html
import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sinus_bringup.campaign import summary
from sinus_robot_sim.faults import KINDS, STUCK_AT_READING

Row = Mapping[str, Any]
TARGET = 0.9
MAGNITUDE_BINS = 6
SCALE_BINS = 8
CLASS_ORDER = ("none", "actuator", "sensor", "actuator_sensor")
CONTROLLER_COLORS = {"flc": "tab:red", "oflc": "tab:orange", "adaptive": "tab:green"}
JOINT_COLORS = {
    "translation": "tab:blue",
    "rotation": "tab:orange",
    "deflection": "tab:green",
    "gripper": "tab:purple",
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _runs(rows: Sequence[Row]) -> dict[int, Row]:
    return {r["run_id"]: r for r in rows if r["error"] is None}


def _scale_groups(values: Sequence[float]) -> list[tuple[float, float]]:
    """[low, high] groups of threshold scales: each value its own when few, else
    quantile bins."""
    distinct = sorted(set(values))
    if len(distinct) <= SCALE_BINS:
        return [(v, v) for v in distinct]
    edges = np.quantile(values, np.linspace(0.0, 1.0, SCALE_BINS + 1))
    return [(float(a), float(b)) for a, b in itertools.pairwise(edges)]


def roc_points(rows: Sequence[Row]) -> dict[str, list[tuple[float, float, float, int]]]:
    """Per observer, (scale, false-alarm rate, detection rate, runs) per threshold-scale
    group, in order of the scale."""
    out: dict[str, list[tuple[float, float, float, int]]] = {}
    ok = [r for r in rows if r["error"] is None]
    for observer in sorted({r["observer"] for r in ok}):
        mine = [r for r in ok if r["observer"] == observer]
        groups = _scale_groups([r["threshold_scale"] for r in mine])
        points = []
        for k, (low, high) in enumerate(groups):
            last = k == len(groups) - 1
            part = [
                r
                for r in mine
                if low <= r["threshold_scale"] < high
                or (r["threshold_scale"] == high and (last or low == high))
            ]
            runs = _runs(part)
            faults = summary.fault_rows(part)
            if not runs or not faults:
                continue
            fa = sum(1 for r in runs.values() if r["false_alarms"] > 0) / len(runs)
            det = sum(bool(r["detected"]) for r in faults) / len(faults)
            points.append((0.5 * (low + high), fa, det, len(runs)))
        out[observer] = points
    return out


def figure_roc(path: Path, rows: Sequence[Row]) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for observer, points in roc_points(rows).items():
        if not points:
            continue
        fa = [p[1] for p in points]
        det = [p[2] for p in points]
        ax.plot(fa, det, "o-", label=observer)
        for scale, x, y, _ in points:
            ax.annotate(
                f"{scale:.2g}", (x, y), xytext=(3, -9), textcoords="offset points", fontsize=6
            )
    ax.plot([0, 1], [0, 1], ":", color="0.6", lw=0.8)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("false-alarm rate (runs with a false alarm)")
    ax.set_ylabel("detection rate (faults)")
    ax.set_title("ROC over the threshold scale (labels: scale)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="observer", title_fontsize=8)
    _save(plt, fig, path)


def figure_delays(path: Path, rows: Sequence[Row]) -> None:
    plt = _pyplot()
    faults = summary.fault_rows(rows)
    kinds = [k for k in KINDS if any(r["kind"] == k for r in faults)]
    data, labels = [], []
    for k in kinds:
        mine = [r for r in faults if r["kind"] == k]
        delays = [max(r["detection_delay_ms"], 0.5) for r in mine if r["detected"]]
        data.append(delays or [float("nan")])
        labels.append(f"{k}\n{len(delays)}/{len(mine)}")
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(kinds) + 2), 4.5))
    if data:
        ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, fontsize=7, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("detection delay [ms]\n(box: quartiles, whiskers: 5-95 %; 0 drawn at 0.5)")
    ax.set_title("Detection delay per fault kind (label: detected / faults)")
    ax.grid(axis="y", alpha=0.3)
    _save(plt, fig, path)


def detectability(
    rows: Sequence[Row],
) -> dict[tuple[str, str], tuple[list[tuple[float, float, float, int]], float | None]]:
    """Per (kind, joint) with a magnitude: the bins (low, high, fraction detected and
    identified correctly, faults) of |magnitude_rel| (log-spaced over the kind's range),
    and the smallest magnitude from which every bin reaches 90 % (None: never)."""
    out: dict[tuple[str, str], tuple[list[tuple[float, float, float, int]], float | None]] = {}
    faults = [r for r in summary.fault_rows(rows) if r["magnitude_rel"] is not None]
    for kind in KINDS:
        mine = [r for r in faults if r["kind"] == kind]
        mags = [abs(r["magnitude_rel"]) for r in mine if r["magnitude_rel"] != 0.0]
        if not mags:
            continue
        lo, hi = min(mags), max(mags)
        if hi <= lo * 1.0001:
            edges = np.array([lo, hi])
        else:
            edges = np.geomspace(lo, hi, MAGNITUDE_BINS + 1)
        for joint in sorted({r["joint"] for r in mine}):
            jr = [r for r in mine if r["joint"] == joint and r["magnitude_rel"] != 0.0]
            bins = []
            for k in range(len(edges) - 1):
                a, b = float(edges[k]), float(edges[k + 1])
                last = k == len(edges) - 2
                part = [
                    r
                    for r in jr
                    if a <= abs(r["magnitude_rel"]) < b or (last and abs(r["magnitude_rel"]) == b)
                ]
                if part:
                    frac = sum(bool(r["correct"]) for r in part) / len(part)
                    bins.append((a, b, frac, len(part)))
            smallest = None
            for k in range(len(bins)):
                if all(f >= TARGET for _, _, f, _ in bins[k:]):
                    smallest = bins[k][0]
                    break
            out[(kind, joint)] = (bins, smallest)
    return out


def figure_detectability(path: Path, rows: Sequence[Row]) -> None:
    plt = _pyplot()
    from matplotlib.ticker import NullFormatter

    table = detectability(rows)
    kinds = [k for k in KINDS if any(key[0] == k for key in table)]
    stuck = [k for k in STUCK_AT_READING if any(r["kind"] == k for r in summary.fault_rows(rows))]
    panels = kinds + sorted(stuck)
    cols = 4
    nrows = max(1, math.ceil(len(panels) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.6 * nrows), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.axis("off")
    for ax, kind in zip(axes.flat, panels, strict=False):
        if kind in STUCK_AT_READING:
            mine = [r for r in summary.fault_rows(rows) if r["kind"] == kind]
            joints = sorted({r["joint"] for r in mine})
            fr = [
                sum(bool(r["correct"]) for r in mine if r["joint"] == j)
                / max(1, sum(1 for r in mine if r["joint"] == j))
                for j in joints
            ]
            ax.bar(range(len(joints)), fr, color=[JOINT_COLORS.get(j, "tab:gray") for j in joints])
            ax.set_xticks(range(len(joints)), joints, fontsize=6)
            ax.set_title(f"{kind} (no magnitude)", fontsize=8)
        else:
            for (k, joint), (bins, smallest) in sorted(table.items()):
                if k != kind or not bins:
                    continue
                x = [math.sqrt(a * b) for a, b, _, _ in bins]
                color = JOINT_COLORS.get(joint, "tab:gray")
                ax.plot(x, [f for _, _, f, _ in bins], "o-", ms=3, label=joint, color=color)
                if smallest is not None:
                    ax.axvline(smallest, color=color, lw=0.8, ls="--")
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_title(kind, fontsize=8)
            ax.set_xlabel("|magnitude| relative to the joint", fontsize=7)
        ax.axhline(TARGET, color="0.5", lw=0.6, ls=":")
        ax.set_ylim(-0.05, 1.05)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    handles, labels = [], []
    for ax in axes.flat:
        h, lab = ax.get_legend_handles_labels()
        for hh, ll in zip(h, lab, strict=True):
            if ll not in labels:
                handles.append(hh)
                labels.append(ll)
    if handles:
        fig.legend(handles, labels, loc="lower right", fontsize=7, title="joint")
    fig.suptitle(
        "Detected and identified correctly against magnitude (dashed: smallest reaching 90 %)",
        fontsize=9,
    )
    _save(plt, fig, path)


def tip_error_groups(rows: Sequence[Row]) -> list[tuple[str, str, float, float, float, int]]:
    """(fault class of the run, controller, mean, p10, p90 of the runs' mean tip error,
    runs)."""
    runs = [r for r in _runs(rows).values() if r["tip_error_mean_mm"] is not None]
    out = []
    for cls in CLASS_ORDER:
        for controller in ("flc", "oflc", "adaptive"):
            v = [
                r["tip_error_mean_mm"]
                for r in runs
                if r["fault_set"] == cls and r["controller"] == controller
            ]
            if v:
                out.append(
                    (
                        cls,
                        controller,
                        float(np.mean(v)),
                        float(np.percentile(v, 10)),
                        float(np.percentile(v, 90)),
                        len(v),
                    )
                )
    return out


def figure_tip_error(path: Path, rows: Sequence[Row]) -> None:
    plt = _pyplot()
    groups = tip_error_groups(rows)
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(groups) + 2), 4.5))
    x = np.arange(len(groups))
    means = [g[2] for g in groups]
    ax.bar(
        x,
        means,
        yerr=[[max(0.0, g[2] - g[3]) for g in groups], [max(0.0, g[4] - g[2]) for g in groups]],
        capsize=3,
        color=[CONTROLLER_COLORS.get(g[1], "tab:gray") for g in groups],
    )
    for i, g in enumerate(groups):
        ax.annotate(
            f"{g[2]:.2f}\nn={g[5]}",
            (i, g[4]),
            xytext=(0, 3),
            textcoords="offset points",
            ha="center",
            fontsize=6,
        )
    ax.set_xticks(x, [f"{g[0]}\n{g[1]}" for g in groups], fontsize=7)
    if means and min(means) > 0 and max(means) / max(min(means), 1e-12) > 50:
        ax.set_yscale("log")
    ax.set_ylabel("tip error [mm]: mean of the runs' means\n(whiskers: 10-90 % of runs)")
    ax.set_title("Tip error by fault class and controller (cf. the paper's Fig. 24)")
    ax.grid(axis="y", alpha=0.3)
    present = [c for c in CONTROLLER_COLORS if any(g[1] == c for g in groups)]
    ax.legend(
        handles=[plt.Rectangle((0, 0), 1, 1, color=CONTROLLER_COLORS[c]) for c in present],
        labels=present,
        fontsize=7,
    )
    _save(plt, fig, path)


FIGURES = {
    "roc": ("ROC curves per observer over the threshold scale", figure_roc),
    "delays": ("Detection delay per fault kind", figure_delays),
    "detectability": ("Detectability map: fraction detected and identified", figure_detectability),
    "tip_error": ("Tip error by fault class and controller (Fig. 24)", figure_tip_error),
}


def build_report(rows: Sequence[Row], out: Path) -> Path:
    """Every figure of `rows` into `out`, and out/index.html; the index's path."""
    from sinus_bringup.reports.report import CSS

    out.mkdir(parents=True, exist_ok=True)
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        "<title>Sinus teleoperation: campaign report</title>",
        f"<style>{CSS}</style></head><body>",
        f"<h1>Fault campaign {html.escape(str(rows[0]['campaign']) if rows else '?')}</h1>",
        "<pre>" + html.escape("\n".join(summary.lines(rows))) + "</pre>",
    ]
    for name, (title, draw) in FIGURES.items():
        draw(out / f"{name}.png", rows)
        parts.append(f"<h2>{html.escape(title)}</h2>")
        parts.append(f"<a href='{name}.png'><img src='{name}.png' alt='{name}'></a>")
    table = detectability(rows)
    if table:
        parts.append("<h2>Smallest relative magnitude detected and identified at 90 %</h2>")
        joints = sorted({j for _, j in table})
        parts.append(
            "<table class='summary'><tr><th>kind</th>"
            + "".join(f"<th>{html.escape(j)}</th>" for j in joints)
            + "</tr>"
        )
        for kind in KINDS:
            if not any(k == kind for k, _ in table):
                continue
            cells = []
            for j in joints:
                entry = table.get((kind, j))
                cells.append(
                    "" if entry is None else "never" if entry[1] is None else f"{entry[1]:.3g}"
                )
            parts.append(
                f"<tr><td>{html.escape(kind)}</td>"
                + "".join(f"<td>{c}</td>" for c in cells)
                + "</tr>"
            )
        parts.append("</table>")
    parts.append("</body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts) + "\n")
    return index
