"""The results table of a campaign: one row per run and fault, in Parquet.

A campaign directory holds:

- `campaign.yaml` (the file as run), `plan.json` (its runs and their hash);
- `journal.jsonl`: one line per finished run (its rows), appended and flushed as each
  run finishes, which is what a resumed campaign reads to skip what is done (a line cut
  by a kill is ignored, its run redone);
- `results.parquet`: the table, rows sorted by (run_id, fault), written from the
  journal whenever the campaign stops. Readable with pyarrow, pandas and polars.

`wall_time_s` and `cpu_time_s` are measurements, not results: two executions of one
campaign agree on every other column (`RESULT_COLUMNS`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

#: The table's columns: name -> (arrow type, meaning).
COLUMNS: dict[str, tuple[pa.DataType, str]] = {
    "campaign": (pa.string(), "the campaign's name"),
    "run_id": (pa.int64(), "the run's number in the campaign's plan"),
    "fault": (pa.int64(), "the fault's index in the run (-1: a run without faults)"),
    "sample": (pa.int64(), "the sample the run was drawn from"),
    "engine": (pa.string(), "batch or ros"),
    "scenario": (pa.string(), "the catalogued scenario run, or 'sampled'"),
    "controller": (pa.string(), "flc, oflc or adaptive"),
    "observer": (pa.string(), "the diagnosis node's observer"),
    "seed": (pa.int64(), "the run's seed (plant, noise, dither)"),
    "threshold_scale": (pa.float64(), "the diagnosis thresholds times this"),
    "duration_s": (pa.float64(), "simulated seconds"),
    "trajectory": (pa.string(), "the master's manoeuvre"),
    "n_faults": (pa.int64(), "simultaneous faults in the run"),
    "fault_set": (pa.string(), "the classes of the run's faults: none, actuator, ..."),
    "kind": (pa.string(), "fault kind (faults.KINDS), 'none' for a healthy run"),
    "fault_class": (pa.string(), "actuator or sensor ('none')"),
    "joint": (pa.string(), "the faulty joint ('none')"),
    "profile": (pa.string(), "abrupt, incipient or intermittent ('none')"),
    "onset_s": (pa.float64(), "onset [s]"),
    "magnitude_rel": (pa.float64(), "magnitude relative to the joint (plan.REFERENCE)"),
    "magnitude": (pa.float64(), "magnitude in the kind's unit (faults.KIND_UNITS)"),
    "ramp_s": (pa.float64(), "incipient: ramp time [s]"),
    "on_s": (pa.float64(), "intermittent: active window [s]"),
    "off_s": (pa.float64(), "intermittent: inactive window [s]"),
    "detected": (pa.bool_(), "detected on its joint at or after onset"),
    "detection_delay_ms": (pa.float64(), "detection minus onset [ms]"),
    "identified_as": (pa.string(), "the class the diagnosis identified"),
    "identified_joint": (pa.string(), "the joint it identified (its own or another)"),
    "expected_as": (pa.string(), "the class it should identify on that joint"),
    "correct": (pa.bool_(), "identified on its joint with the expected class"),
    "identification_delay_ms": (pa.float64(), "identification minus onset [ms]"),
    "false_alarms": (pa.int64(), "detections of the run before any fault on the joint"),
    "estimate_nrmse": (pa.float64(), "fault-estimate NRMSE on the faulty channel"),
    "tip_error_min_mm": (pa.float64(), "tip error over the run: min [mm]"),
    "tip_error_mean_mm": (pa.float64(), "mean [mm]"),
    "tip_error_max_mm": (pa.float64(), "max [mm]"),
    "tip_error_rms_mm": (pa.float64(), "RMS [mm]"),
    "parameters": (pa.string(), "the campaign's node-parameter overrides (JSON)"),
    "error": (pa.string(), "what the run raised (null: it ran)"),
    "wall_time_s": (pa.float64(), "wall time of the run on its worker [s]"),
    "cpu_time_s": (pa.float64(), "CPU time of the worker process for the run [s] (batch)"),
}
SCHEMA = pa.schema([(name, t) for name, (t, _) in COLUMNS.items()])
#: What the machine measured, not what the run computed.
MEASURED_COLUMNS = ("wall_time_s", "cpu_time_s")
RESULT_COLUMNS = tuple(name for name in COLUMNS if name not in MEASURED_COLUMNS)

JOURNAL = "journal.jsonl"
RESULTS = "results.parquet"


def journal_lines(out: Path) -> Iterator[dict[str, Any]]:
    """The journal's complete entries ({run_id, rows}); a line cut by a kill is skipped."""
    path = out / JOURNAL
    if not path.is_file():
        return
    with path.open() as handle:
        for line in handle:
            if not line.endswith("\n"):
                break  # the last line, cut
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue
            yield entry


def done_runs(out: Path) -> dict[int, list[dict[str, Any]]]:
    """run_id -> rows of every run the journal holds (the last entry of a run wins)."""
    return {int(e["run_id"]): e["rows"] for e in journal_lines(out)}


class Journal:
    """Appends finished runs to DIR/journal.jsonl, one flushed line each."""

    def __init__(self, out: Path) -> None:
        path = out / JOURNAL
        if path.is_file():
            text = path.read_bytes()
            if text and not text.endswith(b"\n"):
                # Drop a line cut by a kill, so the next entry starts on a line of its own.
                path.write_bytes(text[: text.rfind(b"\n") + 1])
        self._handle = path.open("a")

    def add(self, run_id: int, rows: list[dict[str, Any]]) -> None:
        self._handle.write(json.dumps({"run_id": run_id, "rows": rows}) + "\n")
        self._handle.flush()

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def to_table(rows: Iterable[Mapping[str, Any]]) -> pa.Table:
    """Rows as a table of `SCHEMA`, sorted by (run_id, fault); missing fields are null."""
    ordered = sorted(rows, key=lambda r: (int(r["run_id"]), int(r["fault"])))
    columns = {name: [r.get(name) for r in ordered] for name in COLUMNS}
    return pa.table(columns, schema=SCHEMA)


def write_results(out: Path) -> pa.Table:
    """DIR/results.parquet from the journal; the table written."""
    rows = [row for run_rows in done_runs(out).values() for row in run_rows]
    table = to_table(rows)
    tmp = out / (RESULTS + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(out / RESULTS)
    return table


def read_results(out: Path) -> pa.Table:
    """The table of a campaign directory (or of a Parquet file)."""
    path = out if out.suffix == ".parquet" else out / RESULTS
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no results table (run the campaign first)")
    return pq.read_table(path)
