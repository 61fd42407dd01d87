"""What the integration tests share: running the orchestration as a user does, and runs
as module fixtures. Each run takes its own ROS_DOMAIN_ID with localhost-only discovery
(the orchestration does it) and the orchestration stops every process it started.

A module of its own (not conftest.py): the node packages' test folders have conftests
too, and `from conftest import` would take whichever pytest imported first.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

LOCKSTEP_SECONDS = 4.0
SEED = 7


def run_scenario(
    out: Path, *args: str, timeout_s: float = 600.0
) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "sinus_bringup.scenario", "--out", str(out), "--quiet", *args]
    return subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=dict(os.environ),
        check=False,
    )


def finished_run(out: Path, *args: str) -> dict[str, Any]:
    result = run_scenario(out, *args)
    assert result.returncode == 0, f"scenario failed:\n{result.stdout}\n{result.stderr}"
    return json.loads((out / "summary.json").read_text())  # type: ignore[no-any-return]


def made_run(
    factory: pytest.TempPathFactory, group: str, name: str, *args: str
) -> tuple[Path, dict[str, Any]]:
    """A finished run in a fresh temporary GROUP directory, as NAME: (run dir, summary)."""
    out = factory.mktemp(group) / name
    return out, finished_run(out, *args)


def run_fixture(group: str, name: str, *args: str, scope: str = "module") -> Any:
    """A pytest fixture (of `scope`) giving `made_run(group, name, *args)`'s (dir, summary)."""

    @pytest.fixture(scope=scope)  # type: ignore[call-overload]
    def fixture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
        return made_run(tmp_path_factory, group, name, *args)

    return fixture


def normal_lockstep_run(out: Path) -> dict[str, Any]:
    """The normal scenario under FLC in lock-step, LOCKSTEP_SECONDS long, seed SEED."""
    return finished_run(
        out,
        *("--scenario", "normal", "--controller", "flc"),
        *("--duration", str(LOCKSTEP_SECONDS), "--seed", str(SEED)),
    )
