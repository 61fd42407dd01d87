"""Launch-free integration tests: run the real executables, judge from the bag
(helpers in `scenario_runs`)."""

from __future__ import annotations

from typing import Any

import pytest
from scenario_runs import normal_lockstep_run


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return normal_lockstep_run(tmp_path_factory.mktemp("runs") / "normal_a")


@pytest.fixture(scope="session")
def lockstep_rerun(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return normal_lockstep_run(tmp_path_factory.mktemp("runs") / "normal_b")
