"""Fault-tolerant control through the real graph, judged from the bag: the adaptive
observer-based controller loses its observer mid-run (SIGKILL), falls back to the FLC and
says so, and takes the estimates back from a restarted observer."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scenario_runs import SEED, run_fixture, run_scenario

from sinus_bringup.analysis.rundir import header_stamp as stamp
from sinus_bringup.analysis.summary import paired
from sinus_bringup.record.bag_io import read_messages
from sinus_common import contract

KILL_S = 1.5
RESTART_AFTER_S = 0.5
# Long enough that the restarted observer is back with time to spare: it takes seconds
# of wall time to come up (its model, its compiled kernels), and lock-step time runs on.
DURATION_S = 6.0
STALE = "observer estimates stale: FLC on the measurement"


killed_observer_run = run_fixture(
    "ftc",
    "actuator_adaptive_killed",
    *("--scenario", "actuator", "--controller", "adaptive", "--seed", str(SEED)),
    *("--duration", str(DURATION_S), "--kill", f"diagnosis@{KILL_S}"),
    *("--restart-after", str(RESTART_AFTER_S)),
    scope="session",
)


@pytest.fixture(scope="session")
def recording(killed_observer_run: tuple[Path, dict[str, Any]]) -> dict[str, Any]:
    bag = killed_observer_run[0] / "bag"
    levels: list[tuple[int, int, str]] = []
    gains: dict[int, np.ndarray] = {}
    tip: dict[int, np.ndarray] = {}
    tip_set: dict[int, np.ndarray] = {}
    topics = [
        contract.DIAGNOSTICS.name,
        contract.FTC_GAINS.name,
        contract.PLANT_MEASURED_CP.name,
        contract.MASTER_SETPOINT_CP.name,
    ]
    for topic, _t, msg in read_messages(bag, topics=topics):
        if topic == contract.DIAGNOSTICS.name:
            for status in msg.status:
                if status.name == "controller: estimates":
                    levels.append((stamp(msg), int(status.level), status.message))
        elif topic == contract.FTC_GAINS.name:
            gains[stamp(msg)] = np.asarray(msg.position)
        else:
            p = msg.pose.position
            target = tip if topic == contract.PLANT_MEASURED_CP.name else tip_set
            target[stamp(msg)] = np.array([p.x, p.y, p.z])
    actual, wanted = paired(tip, tip_set)
    times = np.array(sorted(tip)) * 1e-9
    return {
        "levels": sorted(levels),
        "gains": gains,
        "tip_t": times[: len(actual)],
        "tip_error_mm": 1e3 * np.linalg.norm(actual - wanted, axis=1),
    }


def test_the_observer_was_killed_and_restarted_and_nothing_was_lost(
    killed_observer_run: tuple[Path, dict[str, Any]],
) -> None:
    summary = killed_observer_run[1]
    actions = [(i["node"], i["action"]) for i in summary["interventions"]]
    assert actions == [("diagnosis", "SIGKILL"), ("diagnosis", "restart")]
    kill_s, restart_s = (i["at_s"] for i in summary["interventions"])
    # In lock-step the loop does not wait for the orchestration, which acts when it sees the
    # run reach T; how far past T that is depends on the machine's speed (0.056 s measured on
    # a loaded CI runner), so the test asks for the order, not the exact time.
    assert KILL_S <= kill_s < KILL_S + RESTART_AFTER_S
    assert restart_s >= KILL_S + RESTART_AFTER_S
    assert restart_s < DURATION_S
    assert summary["lost"] == 0
    assert summary["steps"] == round(DURATION_S * summary["rate_hz"])


def test_controller_warns_from_the_kill_and_is_ok_again_after_the_restart(
    killed_observer_run: tuple[Path, dict[str, Any]], recording: dict[str, Any]
) -> None:
    kill_s = killed_observer_run[1]["interventions"][0]["at_s"]
    restart_s = killed_observer_run[1]["interventions"][1]["at_s"]
    levels = recording["levels"]
    first_warn = next(t for t, level, _ in levels if level == 1) * 1e-9
    # at_s is when the orchestration saw the run reach T (it polls the recorder's counts);
    # the loop runs on meanwhile, so the kill lands a little later in simulated time.
    assert kill_s <= first_warn <= kill_s + 0.5
    assert first_warn < restart_s
    assert all(level == 0 for t, level, _ in levels if t * 1e-9 < KILL_S)
    assert all(msg == STALE for _, level, msg in levels if level == 1)
    back = [t * 1e-9 for t, level, _ in levels if level == 0 and t * 1e-9 > first_warn]
    assert back, "the controller never took the estimates back"
    assert back[0] > restart_s
    assert levels[-1][1] == 0


def test_fallback_steps_run_the_flc_gains_and_adaptive_steps_their_own(
    recording: dict[str, Any],
) -> None:
    levels = recording["levels"]
    first_warn = next(t for t, level, _ in levels if level == 1)
    back = next(t for t, level, _ in levels if level == 0 and t > first_warn)
    gains = recording["gains"]
    fallback = [g for t, g in gains.items() if first_warn <= t < back]
    assert fallback and all(np.all(g == 1.0) for g in fallback)
    adaptive = [g for t, g in gains.items() if t < first_warn or t > back]
    assert any(np.any(g != 1.0) for g in adaptive)


def test_tip_error_stays_bounded_without_the_observer_and_recovers_with_it(
    recording: dict[str, Any],
) -> None:
    t, err = recording["tip_t"], recording["tip_error_mm"]
    levels = recording["levels"]
    back_s = next(t for t, level, _ in levels if level == 0 and t * 1e-9 > KILL_S) * 1e-9
    # Without estimates the FLC carries the actuator bias (measured: 7.6 mm at most).
    assert err.max() < 10.0
    assert err[(t > KILL_S) & (t < back_s)].max() > 1.0  # the fallback is really the FLC
    # Back on the estimates it comes home (measured: < 0.1 mm from 0.5 s after).
    late = err[t > back_s + 0.6]
    assert late.size > 0 and late.mean() < 0.5


def test_the_bridge_cannot_be_killed_nor_the_plant_restarted(tmp_path: Path) -> None:
    result = run_scenario(tmp_path / "run", "--scenario", "normal", "--kill", "bridge@1")
    assert result.returncode == 2
    assert "'bridge' cannot be killed" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run").exists()
    result = run_scenario(
        tmp_path / "run", "--scenario", "normal", "--kill", "plant@1", "--restart-after", "1"
    )
    assert result.returncode == 2
    assert "'plant' is not restarted" in result.stderr
    assert not (tmp_path / "run").exists()
