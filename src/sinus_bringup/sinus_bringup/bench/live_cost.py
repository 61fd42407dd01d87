"""What the live view costs the loop: `benchmark perf --live-view`.

The per-node graph in lock-step (`perf`'s measured run: steps per second while stepping,
from the recorder's progress), alternately without the live view and with it on
(`--live`) and a WebSocket client subscribed to the topics the shipped Foxglove layout
shows, reading everything it is sent; `repeats` runs of each, interleaved so that a
change of the machine's load falls on both. Reported: each run's rate, the median of
each side, their ratio, what the client received against what the bag holds of its
topics, and messages lost (must be 0).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import statistics
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove" / "sinus_teleop_layout.json"


def layout_topics() -> tuple[str, ...]:
    """The topics the shipped Foxglove layout shows (installed copy, else the source)."""
    candidates = [LAYOUT]
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("sinus_bringup"))
        candidates.insert(0, share / "config" / "foxglove" / LAYOUT.name)
    except (ImportError, LookupError, ValueError):
        pass
    for path in candidates:
        if path.is_file():
            return tuple(sorted(set(re.findall(r'"(/[\w/]+)(?:\.\w+\[\d+\])?"', path.read_text()))))
    return ("/diagnostics", "/slave/measured_js")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _one_run(
    out: Path, duration_s: float, controller: str, observer: str, live: bool
) -> dict[str, Any]:
    from sinus_bringup.bench import perf
    from sinus_bringup.record.live_client import LiveClient
    from sinus_bringup.run.options import RunOptions

    port = _free_port() if live else 0
    if out.exists():
        shutil.rmtree(out)
    opts = RunOptions(
        scenario="normal",
        controller=controller,
        duration_s=duration_s,
        out=out,
        observer=observer,
        quiet=True,
        live_port=port,
    )
    run = perf._measured_run_class()(opts)
    clients: list[Any] = []
    stop = threading.Event()
    topics = layout_topics()

    def connect() -> None:  # as soon as the recorder serves (a client that waits for it)
        while not stop.is_set():
            try:
                clients.append(LiveClient(port, topics, read=True))
                return
            except OSError:
                stop.wait(0.02)

    thread = threading.Thread(target=connect, daemon=True) if live else None
    if thread is not None:
        thread.start()
    try:
        summary = run.execute()
    finally:
        stop.set()
        if thread is not None:
            thread.join(5.0)
    final = run.steps + 1
    rate = perf.rate_from_progress(run.progress, final) or (
        final / run.phase_s if run.phase_s > 0 else None
    )
    result: dict[str, Any] = {
        "live": live,
        "steps_per_s": rate,
        "steps": run.steps,
        "lost": summary["lost"],
        "recorder_cpu_fraction": perf._cpu_report(run).get("recorder", {}).get("cpu_fraction_run"),
    }
    if live:
        client = clients[0] if clients else None
        if client is not None:
            client.close()
        recorded = summary["messages"]
        result["client_topics"] = len(topics)
        result["client_received"] = sum(client.count(t) for t in topics) if client else 0
        result["bag_messages_of_those_topics"] = sum(recorded.get(t, 0) for t in topics)
    return result


def measure_live_view(
    out: Path,
    duration_s: float,
    *,
    controller: str,
    observer: str,
    repeats: int = 3,
    say: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Lock-step steps/s with the live view off and on (module docstring)."""
    from sinus_bringup.run.processes import OrchestrationError

    runs: list[dict[str, Any]] = []
    load_before = perf_load()
    for i in range(repeats):
        for live in (False, True):
            say(f"lock-step, live view {'on' if live else 'off'}, run {i + 1}/{repeats}")
            try:
                where = out / f"{'on' if live else 'off'}_{i}"
                runs.append(_one_run(where, duration_s, controller, observer, live))
            except OrchestrationError as exc:  # a run that did not stop cleanly: say so, go on
                say(f"run failed: {exc}")
                runs.append({"live": live, "steps_per_s": None, "lost": None, "error": str(exc)})

    def median(live: bool) -> float | None:
        rates = [r["steps_per_s"] for r in runs if r["live"] is live and r["steps_per_s"]]
        return statistics.median(rates) if rates else None

    off, on = median(False), median(True)
    return {
        "duration_s": duration_s,
        "controller": controller,
        "observer": observer,
        "repeats": repeats,
        "steps_per_s_off": off,
        "steps_per_s_on": on,
        "on_over_off": on / off if on and off else None,
        "lost": sum(r["lost"] for r in runs if r["lost"] is not None),
        "failed_runs": sum("error" in r for r in runs),
        "client_got_every_message": all(
            r["client_received"] == r["bag_messages_of_those_topics"]
            for r in runs
            if r["live"] and "error" not in r
        ),
        "runs": runs,
        "load_1min_before": load_before,
        "load_1min_after": perf_load(),
        "method": "per-node layout, lock-step; off and on interleaved; median of each",
    }


def perf_load() -> float:
    return os.getloadavg()[0]


def markdown_lines(section: dict[str, Any]) -> list[str]:
    """perf.md's lines for the live view."""

    def fmt(v: Any) -> str:
        return "-" if v is None else f"{v:.3g}" if isinstance(v, float) else str(v)

    return [
        "",
        "## Live view (record.live)",
        "",
        f"Lock-step, per-node layout, {section['duration_s']:g} s simulated, "
        f"{section['repeats']} runs each, interleaved; load "
        f"{section['load_1min_before']:.1f} -> {section['load_1min_after']:.1f}.",
        "",
        "| live view | steps/s (median) | runs |",
        "| --- | --- | --- |",
        f"| off | {fmt(section['steps_per_s_off'])} | "
        + ", ".join(fmt(r["steps_per_s"]) for r in section["runs"] if not r["live"])
        + " |",
        f"| on, one client | {fmt(section['steps_per_s_on'])} | "
        + ", ".join(fmt(r["steps_per_s"]) for r in section["runs"] if r["live"])
        + " |",
        "",
        f"on / off: {fmt(section['on_over_off'])}; lost: {section['lost']}; runs that did not "
        f"stop cleanly: {section['failed_runs']}; the client got every message of its "
        f"topics: {section['client_got_every_message']}.",
    ]
