"""The controller's /diagnostics statuses and when they are published (status.py),
without ROS: plain (level, message, values) tuples from the pure pieces."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sinus_common.params import from_mapping
from sinus_common.safety import ERROR, OK, STALE, WARN
from sinus_ftc_controller.params import ControllerConfig
from sinus_ftc_controller.parts import ControllerParts, build_parts
from sinus_ftc_controller.status import STALE_MESSAGE, DiagnosticsSchedule
from sinus_robot_sim.dynamics import load_plant_params

PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"
MS = 1_000_000
DT_NS = 2 * MS
HOME = np.array([0.002, 0.0, 0.05, 0.9])
ZERO = np.zeros(4)
NAMES = [
    "controller: translation",
    "controller: rotation",
    "controller: deflection",
    "controller: gripper",
    "controller: estimates",
    "controller: setpoints",
    "controller: state",
    "controller: intruders",
    "controller: master link",
    "controller: input",
]


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


def parts(nominal: Any, *, lockstep: bool = True, **params: Any) -> ControllerParts:
    return build_parts(
        from_mapping(ControllerConfig, params),
        nominal,
        lockstep=lockstep,
        adopt_after_ns=250 * MS,
        clear_after_ns=500 * MS,
        epoch=lambda: 1_700_000_000.0,
    )


def by_name(p: ControllerParts, now: int) -> dict[str, tuple[int, str, dict[str, object]]]:
    return {name: status for name, _, status in p.status.statuses(now, 0)}


def test_a_healthy_lockstep_step_is_ok_everywhere(nominal: Any) -> None:
    p = parts(nominal, controller="oflc")
    assert p.pairer.add_state(0, HOME, ZERO, 10.0, False) == []  # waits
    p.pairer.add_setpoint(0, HOME, ZERO, 10.0, False)
    p.pairer.add_estimate("actuator", 0, ZERO, 10.0, False)
    (pair,) = p.pairer.add_estimate("encoder", 0, ZERO, 10.0, False)
    p.supervisor.lockstep_setpoint(pair)
    step = p.supervisor.answer(0, HOME, ZERO, pair.estimates, False)
    assert step is not None
    p.core.command(0, step.q, step.qd, step.q_d, step.qd_d, step.estimates)
    assert p.status.levels(0) == (OK,) * 10
    statuses = p.status.statuses(0, 0)
    assert [name for name, _, _ in statuses] == NAMES
    assert [hw for _, hw, _ in statuses][:4] == ["translation", "rotation", "deflection", "gripper"]
    got = by_name(p, 0)
    assert got["controller: translation"] == (
        OK,
        "oflc tracking",
        {"controller": "oflc", "saturated": False},
    )
    assert got["controller: estimates"] == (
        OK,
        "observer estimates in use",
        {"controller": "oflc", "estimate_timeout_s": 0.05, "fallback_steps": 0},
    )
    level, message, values = got["controller: setpoints"]
    assert (level, message) == (OK, "setpoints arriving")
    assert values["reference"] == "live" and values["holding_for"] == ""
    assert got["controller: state"] == (
        OK,
        "states arriving",
        {"lockstep_state_wait_s": 3.0, "stale_episodes": 0, "topic": "/slave/measured_js"},
    )
    assert got["controller: master link"][:2] == (OK, "master link clean")
    assert got["controller: input"][:2] == (OK, "all 0 messages accepted")
    assert got["controller: input"][2]["reordered_setpoints"] == 0


def test_flc_has_no_estimates_status(nominal: Any) -> None:
    names = [name for name, _, _ in parts(nominal).status.statuses(0, 0)]
    assert "controller: estimates" not in names and len(names) == 9


def test_a_fallback_and_no_setpoint_yet(nominal: Any) -> None:
    p = parts(nominal, controller="oflc")
    p.supervisor.answer(0, HOME, ZERO, None, False)  # answered without a setpoint, nor estimates
    levels = p.status.levels(0)
    assert levels[4:6] == (WARN, STALE)
    got = by_name(p, 0)
    assert got["controller: estimates"][:2] == (WARN, STALE_MESSAGE)
    assert got["controller: estimates"][2]["fallback_steps"] == 1
    level, message, values = got["controller: setpoints"]
    assert (level, message) == (STALE, "no setpoint delivered yet: holding")
    assert values["holding_for"] == "no setpoint delivered yet"
    real_time = parts(nominal, lockstep=False)
    assert by_name(real_time, 0)["controller: setpoints"][1] == "waiting for the first setpoint"
    real_time.supervisor.state(0, HOME, ZERO, 0)
    level, message, _ = by_name(real_time, 31 * MS)["controller: setpoints"]
    assert (level, message) == (STALE, "no setpoint delivered yet: no commands (the plant brakes)")


def test_a_stale_lockstep_state_names_the_last_command(nominal: Any) -> None:
    p = parts(nominal, lockstep_state_wait_s=1.0)
    p.pairer.add_setpoint(5 * DT_NS, HOME, ZERO, 10.0, False)
    p.pairer.add_state(5 * DT_NS, HOME, ZERO, 10.0, False)
    assert p.pairer.check(11.5, False).state_went_stale
    assert p.status.lockstep_stamp() == 5 * DT_NS
    level, message, values = by_name(p, 5 * DT_NS)["controller: state"]
    assert level == STALE
    assert message == (
        "no state for more than 1 s of wall time after the command of 0.010 s: /clock "
        "stands still (the plant or the bridge stopped?)"
    )
    assert values["stale_episodes"] == 1


def test_an_intruder_is_an_error(nominal: Any) -> None:
    p = parts(nominal)
    p.intruders.poll(lambda topic: ["/bridge", "/rogue"] if "slave" in topic else [], 0)
    p.intruders.update(0)
    assert p.status.levels(0)[7] == ERROR  # joints, estimates, setpoints, state, intruders
    level, message, values = by_name(p, 0)["controller: intruders"]
    assert level == ERROR
    assert message == (
        "intruder on /slave/setpoint_js: /rogue (expected bridge): its setpoints are "
        "ignored, holding"
    )
    assert values["intruders"] == "/rogue" and values["ignored_setpoints"] == 0


def test_the_schedule_publishes_on_change_and_every_n_commands() -> None:
    schedule = DiagnosticsSchedule(3)
    ok, warn = (OK, OK), (OK, WARN)
    assert not schedule.due(ok, 0, poll=True)  # the timer: nothing happened yet
    assert schedule.due(ok, 1)  # the first command
    assert not schedule.due(ok, 2)
    assert not schedule.due(ok, 3)
    assert schedule.due(ok, 4)  # every 3 commands
    assert not schedule.due(ok, 4, event=True)  # an event without a change
    assert schedule.due(warn, 4, event=True)
    assert not schedule.due(warn, 4, poll=True)
    assert schedule.due(ok, 5, poll=True)
    assert DiagnosticsSchedule(3).due(warn, 0, poll=True)  # something to say at once
