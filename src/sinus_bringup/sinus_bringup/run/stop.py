"""The stop protocol: SIGINT the nodes, sources first; then the recorder, once it has
recorded everything they say they published; every exit code must be 0."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sinus_bringup.run.processes import NodeProcess, wait_until
from sinus_common.domains import OrchestrationError

NODE_STOP_TIMEOUT_S = 10.0
DRAIN_TIMEOUT_S = 15.0
RECORDER_STOP_TIMEOUT_S = 15.0


def read_json(path: Path) -> dict[str, Any]:
    """A stats file's content ({} while it is missing or half written)."""
    try:
        return json.loads(path.read_text())  # type: ignore[no-any-return]
    except (OSError, ValueError):
        return {}


def recorder_counts(stats_dir: Path) -> dict[str, int]:
    """What the recorder has recorded so far, per topic (its stats file)."""
    return dict(read_json(stats_dir / "recorder.json").get("published", {}))


def published_counts(stats_dir: Path, names: Sequence[str]) -> dict[str, int]:
    """What the named nodes published, per topic, summed (their stats files)."""
    published: dict[str, int] = {}
    for name in names:
        for topic, n in read_json(stats_dir / f"{name}.json").get("published", {}).items():
            published[topic] = published.get(topic, 0) + int(n)
    return published


def _unclean(failures: list[str], logs: Path) -> OrchestrationError:
    return OrchestrationError("unclean stop: " + "; ".join(failures) + f" (logs in {logs})")


def stop_graph(
    processes: Sequence[NodeProcess],
    injectors: Sequence[NodeProcess],
    run_dir: Path,
    recorded: Callable[[], dict[str, int]],
) -> tuple[dict[str, int], dict[str, dict[str, int]]]:
    """Stop the run's processes; (what the nodes published, what each injector did).

    The injectors' own messages are not the graph's: a rogue gone before the recorder
    matched it would count as lost, so they are reported apart (summary "injected").
    """
    stats, logs = run_dir / "stats", run_dir / "logs"
    nodes = [p for p in processes if p.name != "recorder"]
    recorder = next((p for p in processes if p.name == "recorder"), None)
    for proc in nodes:
        proc.interrupt()
    failures = []
    for proc in nodes:
        code = proc.wait(NODE_STOP_TIMEOUT_S)
        if code != 0:
            failures.append(f"{proc.name} exited with {code}")
    injected = {
        p.name: dict(read_json(stats / f"{p.name}.json").get("published", {})) for p in injectors
    }
    published = published_counts(stats, [n for p in nodes for n in p.nodes])
    if recorder is None:  # killed: what its bag holds is recovered by the summary
        if failures:
            raise _unclean(failures, logs)
        return published, injected

    def drained() -> bool:
        got = recorded()
        return all(got.get(t, 0) >= n for t, n in published.items())

    wait_until(drained, DRAIN_TIMEOUT_S, 0.05)
    recorder.interrupt()
    code = recorder.wait(RECORDER_STOP_TIMEOUT_S)
    if code != 0:
        failures.append(f"recorder exited with {code}")
    if failures:
        raise _unclean(failures, logs)
    return published, injected
