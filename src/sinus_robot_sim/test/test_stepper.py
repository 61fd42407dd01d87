"""The plant's stepping and braking machine, driven with plain data (no rclpy, no DDS).

Commands are JointState messages (plain data: no node, no context); the clocks are
integers; every expected action list is derived by hand from the rules in stepper.py.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import joint_state
from sinus_common.params import from_mapping
from sinus_robot_sim.params import PlantConfig
from sinus_robot_sim.stepper import (
    COMMANDS_STATUS,
    INPUT_STATUS,
    MAX_CATCH_UP_PERIODS,
    TIMING_STATUS,
    Action,
    Dropped,
    Log,
    Now,
    Pace,
    PlantStepper,
    PublishDiagnostics,
    PublishState,
    Step,
)

DT = 2_000_000  # 500 Hz [ns]
MS = 1_000_000
S = 1_000_000_000
TAU = np.array([0.004, -0.001, 0.0015, 0.0005])
OK, WARN, ERROR, STALE = 0, 1, 2, 3
WALL0 = 100 * S
PLANT_IN = contract.PLANT_SERVO_JF.name
CONTROLLER_OUT = contract.SERVO_JF.name


def command(t_ns: int, tau: np.ndarray = TAU) -> JointState:
    return joint_state(t_ns, effort=tau)


def healthy(topic: str) -> list[str]:
    return {PLANT_IN: ["/bridge"], CONTROLLER_OUT: ["/controller"]}.get(topic, [])


def stepper(*, lockstep: bool = True, **params: Any) -> PlantStepper:
    return PlantStepper(
        from_mapping(PlantConfig, params),
        lockstep=lockstep,
        physical=None,
        adopt_after_ns=250 * MS,
        clear_after_ns=500 * MS,
        epoch=lambda: 1_700_000_000.0,
        step_period_ns=DT,
    )


def kinds(actions: list[Action]) -> list[str]:
    return [type(a).__name__ for a in actions]


def commands_status(action: Action) -> tuple[int, str, dict[str, object]]:
    assert isinstance(action, PublishDiagnostics)
    (name, level, message, values), gate, *timing = action.statuses
    assert name == COMMANDS_STATUS and gate[0] == INPUT_STATUS
    # the timing status is real time's only (lock-step has no deadlines)
    assert [t[0] for t in timing] == ([] if values["mode"] == "lockstep" else [TIMING_STATUS])
    return level, message, values


# --- lock-step: one step per command of the current step -----------------------------------


def test_start_publishes_step_zero_and_the_first_statuses_once() -> None:
    core = stepper()
    actions = core.start(Now(WALL0))
    assert kinds(actions) == ["PublishState", "PublishDiagnostics"]
    assert actions[0] == PublishState(0, 0)
    assert isinstance(actions[1], PublishDiagnostics) and actions[1].stamp_ns == 0
    level, message, values = commands_status(actions[1])
    assert (level, message) == (OK, "applying commands")
    assert values["mode"] == "lockstep" and values["timeout_ms"] == 2000.0
    assert actions[1].statuses[1][1:3] == (OK, "all 0 messages accepted")
    assert core.start(Now(WALL0)) == []


def test_only_the_command_stamped_with_the_current_step_takes_a_step() -> None:
    core = stepper()
    core.start(Now(WALL0))
    assert core.on_command(command(DT), None, Now(WALL0), healthy) == []  # step 1: not yet
    actions = core.on_command(command(0), None, Now(WALL0), healthy)
    assert kinds(actions) == ["Step", "PublishState"]  # statuses not due (1 s, same level)
    step = actions[0]
    assert isinstance(step, Step) and step.tau is not None
    assert_array_equal(step.tau, TAU)
    assert actions[1] == PublishState(DT, 1)
    assert core.t_ns == DT and core.braked_steps == 0
    # the message stamped 1 came first but is not old now: step 1's command is taken
    assert kinds(core.on_command(command(DT), None, Now(WALL0), healthy)) == [
        "Step",
        "PublishState",
    ]
    assert core.gate.accepted == 3 and core.gate.dropped == 0


def test_the_statuses_of_a_step_go_out_before_its_state_stamped_with_the_step_taken() -> None:
    core = stepper(diagnostics_period_s=0.004)  # every two steps of the plant's time
    core.start(Now(WALL0))  # statuses at 0: next due at 4 ms
    seen = [core.on_command(command(k * DT), None, Now(WALL0), healthy) for k in range(5)]
    assert [kinds(a) for a in seen] == [
        ["Step", "PublishState"],  # step 0 taken (2 ms published): stamp 0, not due
        ["Step", "PublishState"],  # step 1 taken: stamp 2 ms
        ["Step", "PublishDiagnostics", "PublishState"],  # step 2: stamp 4 ms, due
        ["Step", "PublishState"],
        ["Step", "PublishDiagnostics", "PublishState"],  # step 4: stamp 8 ms
    ]
    assert [a[1].stamp_ns for a in seen if isinstance(a[1], PublishDiagnostics)] == [4 * MS, 8 * MS]
    assert seen[2][2] == PublishState(6 * MS, 3)


def test_a_bad_command_for_the_awaited_step_brakes_it_at_once() -> None:
    core = stepper()
    core.start(Now(WALL0))
    bad = command(0, np.array([0.0, math.nan, 0.0, 0.0]))
    actions = core.on_command(bad, None, Now(WALL0), healthy)
    assert kinds(actions) == ["Dropped", "Step", "PublishDiagnostics", "PublishState"]
    assert isinstance(actions[0], Dropped) and actions[0].topic == PLANT_IN
    assert actions[0].text.endswith(": dropped") and "non-finite" in actions[0].text
    assert actions[1] == Step(None)
    assert isinstance(actions[2], PublishDiagnostics)
    assert actions[2].statuses[1][1] == WARN  # the input status changed level: at once
    assert core.braked_steps == 1 and core.t_ns == DT


def test_a_bad_command_for_another_step_is_dropped_without_a_step() -> None:
    core = stepper()
    core.start(Now(WALL0))
    bad = command(5 * DT, np.array([math.inf, 0.0, 0.0, 0.0]))
    assert kinds(core.on_command(bad, None, Now(WALL0), healthy)) == [
        "Dropped",
        "PublishDiagnostics",
    ]
    assert core.step_index == 0


def test_before_start_and_after_the_duration_no_command_moves_the_plant() -> None:
    core = stepper(duration_s=0.004)
    assert core.on_command(command(0), None, Now(WALL0), healthy) == []
    core.start(Now(WALL0))
    for k in range(2):
        core.on_command(command(k * DT), None, Now(WALL0), healthy)
    assert core.done and core.t_ns == 4 * MS
    assert core.on_command(command(2 * DT), None, Now(WALL0), healthy) == []
    assert core.check_commands(Now(WALL0 + 100 * S)) == []


# --- lock-step: the wall-clock wait and the brake pace -------------------------------------


def test_the_wait_is_armed_by_the_first_command_not_by_start() -> None:
    core = stepper(lockstep_command_wait_s=1.0)
    core.start(Now(WALL0))
    assert core.check_commands(Now(WALL0 + 30 * S)) == []  # nothing expected yet
    core.on_command(command(0), None, Now(WALL0 + 30 * S), healthy)
    assert core.check_commands(Now(WALL0 + 31 * S)) == []  # exactly the wait: not more
    actions = core.check_commands(Now(WALL0 + 31 * S + 1))
    assert kinds(actions) == ["Log", "Pace", "Step", "PublishDiagnostics", "PublishState"]
    assert actions[0] == Log("warning", "no commands for 1000 ms (limit 1000 ms): braking", True)
    assert actions[1] == Pace(True) and actions[2] == Step(None)
    level, message, values = commands_status(actions[3])
    assert (level, message) == (STALE, "no commands for 1000 ms (limit 1000 ms): braking")
    assert values["trips"] == 1 and values["braked_steps"] == 1
    assert actions[4] == PublishState(2 * DT, 2)


def test_braked_steps_come_only_from_the_pace_while_commands_are_silent() -> None:
    core = stepper(lockstep_command_wait_s=1.0)
    core.start(Now(WALL0))
    core.on_command(command(0), None, Now(WALL0), healthy)
    core.check_commands(Now(WALL0 + 2 * S))
    # the wait's timer does nothing more while pacing: one braked step per pace tick
    assert core.check_commands(Now(WALL0 + 3 * S)) == []
    for k in range(3):
        assert core.on_pace(Now(WALL0 + 2 * S + (k + 1) * 10 * MS)) == [
            Step(None),
            PublishState((k + 3) * DT, k + 3),
        ]
    assert core.braked_steps == 4 and core.pacing


def test_the_current_steps_command_ends_the_pace_and_is_applied() -> None:
    core = stepper(lockstep_command_wait_s=1.0)
    core.start(Now(WALL0))
    core.on_command(command(0), None, Now(WALL0), healthy)
    core.check_commands(Now(WALL0 + 2 * S))  # brakes step 1
    actions = core.on_command(command(2 * DT), None, Now(WALL0 + 2 * S), healthy)
    assert kinds(actions) == ["Step", "Pace", "Log", "PublishDiagnostics", "PublishState"]
    assert actions[1] == Pace(False) and actions[2] == Log("info", "commands are back")
    assert commands_status(actions[3])[:2] == (OK, "applying commands")
    assert not core.pacing
    assert core.on_pace(Now(WALL0 + 3 * S)) == []  # a tick already queued: nothing


def test_a_late_command_ends_the_pace_and_the_plant_waits_again() -> None:
    core = stepper(lockstep_command_wait_s=1.0)
    core.start(Now(WALL0))
    core.on_command(command(0), None, Now(WALL0), healthy)
    core.check_commands(Now(WALL0 + 2 * S))
    core.on_pace(Now(WALL0 + 2 * S + 10 * MS))
    late = WALL0 + 2 * S + 15 * MS
    actions = core.on_command(command(DT), None, Now(late), healthy)  # for step 1: late
    assert kinds(actions) == ["Pace", "Log", "PublishDiagnostics"]
    assert actions[1] == Log("info", "commands are back (late): waiting for the current step")
    assert core.t_ns == 3 * DT and not core.pacing  # no step; time stands still
    assert core.check_commands(Now(late + S)) == []  # the wait restarted at the late one
    assert kinds(core.check_commands(Now(late + S + 1)))[:2] == ["Log", "Pace"]


# --- real time ------------------------------------------------------------------------------


def test_real_time_steps_on_the_timer_with_the_latest_good_command() -> None:
    core = stepper(lockstep=False)
    t0 = 5 * S
    actions = core.start(Now(WALL0, t0))
    assert kinds(actions) == ["PublishDiagnostics"]
    assert commands_status(actions[0])[2]["mode"] == "realtime"
    assert core.on_timer(Now(WALL0, t0 + MS)) == [Step(None), PublishState(t0 + MS, 1)]
    assert core.on_command(command(t0 + MS), None, Now(WALL0, t0 + MS), healthy) == []
    actions = core.on_timer(Now(WALL0, t0 + 3 * MS))
    assert kinds(actions) == ["Step", "PublishState"]
    step = actions[0]
    assert isinstance(step, Step) and step.tau is not None
    assert_array_equal(step.tau, TAU)
    # 30 ms after the last command still steps (a timer 14 periods late integrates the
    # 14 periods, all under the latest command); later, braked and STALE
    actions = core.on_timer(Now(WALL0, t0 + 31 * MS))
    assert kinds(actions) == ["Step"] * 14 + ["PublishState"]
    assert all(isinstance(a, Step) and a.tau is not None for a in actions[:14])
    assert core.braked_steps == 1 and core.caught_up_periods == 13
    actions = core.on_timer(Now(WALL0, t0 + 31 * MS + 1))
    assert actions[0] == Step(None)
    assert commands_status(actions[2])[:2] == (
        STALE,
        "no commands for 30 ms (limit 30 ms): braking",
    )
    actions = core.on_command(command(t0 + 32 * MS), None, Now(WALL0, t0 + 32 * MS), healthy)
    assert actions == [Log("info", "commands are back")]


def test_real_time_a_command_far_from_the_nodes_clock_is_dropped() -> None:
    core = stepper(lockstep=False)
    core.start(Now(WALL0, 5 * S))
    future = command(6 * S)  # 1 s ahead: beyond the gate's 0.5 s
    assert kinds(core.on_command(future, None, Now(WALL0, 5 * S), healthy)) == [
        "Dropped",
        "PublishDiagnostics",
    ]
    assert dict(core.gate.rejected) == {"stale_or_future": 1}
    assert core.on_timer(Now(WALL0, 5 * S + MS))[0] == Step(None)


# --- intruders ------------------------------------------------------------------------------


def test_a_second_publisher_is_refused_and_every_command_then_brakes() -> None:
    core = stepper()
    core.start(Now(WALL0))
    core.on_command(command(0), 1000, Now(WALL0), healthy)
    actions = core.on_command(command(DT, -TAU), 1, Now(WALL0), healthy)  # a new writer
    assert kinds(actions) == ["Log", "PublishDiagnostics"]
    assert actions[0] == Log(
        "error",
        "intruder on /slave/plant/servo_jf: a second publisher, not yet named by discovery "
        "(expected bridge): ignoring all commands, braking",
    )
    level, message, values = commands_status(actions[1])
    assert level == ERROR and message.endswith(": commands ignored, braking")
    assert values["refused_messages"] == 1 and values["detected_wall_time"] == "1700000000.000000"
    assert core.t_ns == DT  # not applied
    actions = core.on_command(command(DT), 1001, Now(WALL0), healthy)  # the bridge's
    assert actions[0] == Step(None) and core.ignored_commands == 1
    # 0.5 s after its last message the intruder is gone
    assert core.poll_intruders(Now(WALL0 + 500 * MS), healthy) == []
    actions = core.poll_intruders(Now(WALL0 + 500 * MS + 1), healthy)
    assert actions[0] == Log("warning", "intruders gone: commands accepted again")
    assert commands_status(actions[1])[0] == OK
    step = core.on_command(command(2 * DT), 1002, Now(WALL0 + S), healthy)[0]
    assert isinstance(step, Step) and step.tau is not None
    assert_array_equal(step.tau, TAU)


def test_the_graph_names_an_intruder_on_the_controllers_stream() -> None:
    core = stepper(lockstep=False)
    core.start(Now(WALL0, 5 * S))
    core.on_command(command(5 * S), None, Now(WALL0, 5 * S), healthy)
    graph = {CONTROLLER_OUT: ["/controller", "/rogue"]}
    actions = core.poll_intruders(Now(WALL0, 5 * S), lambda t: graph.get(t, healthy(t)))
    assert actions[0] == Log(
        "error",
        "intruder on /slave/servo_jf: /rogue (expected controller): ignoring all commands, braking",
    )
    assert commands_status(actions[1])[2]["intruders"] == "/rogue"
    assert not core.got_command  # afterwards, only a fresh command moves
    assert core.on_command(command(5 * S + MS), None, Now(WALL0, 5 * S + MS), healthy) == []
    assert core.ignored_commands == 1
    assert core.on_timer(Now(WALL0, 5 * S + 2 * MS))[0] == Step(None)


def test_stats_count_the_braking_and_the_refusals() -> None:
    core = stepper()
    core.start(Now(WALL0))
    core.on_watched(CONTROLLER_OUT, 500, Now(WALL0), healthy)
    core.on_watched(CONTROLLER_OUT, 1, Now(WALL0), healthy)
    core.on_command(command(0), None, Now(WALL0), healthy)
    assert core.stats() == {
        "rejected": {
            PLANT_IN: {"malformed": 0, "out_of_range": 0, "out_of_order": 0, "stale_or_future": 0}
        },
        "braked_steps": 1,
        "ignored_commands": 1,
        "watchdog_trips": 0,
        "caught_up_periods": 0,
        "dropped_periods": 0,
        "intruders_seen": [],
        "intruder_messages_refused": 1,
    }


def test_real_time_needs_the_nodes_clock() -> None:
    with pytest.raises(ValueError, match=r"Now\.clock_ns"):
        stepper(lockstep=False).start(Now(WALL0))


def test_real_time_timing_counts_the_commands_that_came_too_late() -> None:
    core = stepper(lockstep=False)
    t0 = 5 * S
    published = [a for a in core.start(Now(WALL0, t0)) if isinstance(a, PublishDiagnostics)]
    period = core.dt_ns
    t = t0
    for k in range(200):
        t += period
        actions = core.on_timer(Now(WALL0, t))
        published += [a for a in actions if isinstance(a, PublishDiagnostics)]
        # every 4th state is answered after two periods, the others at once
        answered = t + (2 * period if k % 4 == 0 else period // 4)
        core.on_command(command(t), None, Now(WALL0, answered), healthy)
    assert core.timing is not None
    level, text, _ = core.timing.status()
    assert level == WARN and "answered late" in text
    assert 0.24 <= core.timing.late_fraction() <= 0.26
    assert core.timing.rate_hz() == pytest.approx(1e9 / period)
    # the change of level went out at once, as `plant: timing`
    timing = [dict((s[0], s[1]) for s in a.statuses)[TIMING_STATUS] for a in published]
    assert timing[0] == OK and WARN in timing


def test_real_time_a_late_timer_integrates_the_periods_that_passed() -> None:
    core = stepper(lockstep=False)
    t0 = 5 * S
    core.start(Now(WALL0, t0))
    period = core.dt_ns
    assert kinds(core.on_timer(Now(WALL0, t0))) == ["Step", "PublishState"]
    core.on_command(command(t0), None, Now(WALL0, t0 + period // 4), healthy)
    # on time: one period; 3.5 periods late: three (the half stays for the next)
    assert kinds(core.on_timer(Now(WALL0, t0 + period))).count("Step") == 1
    assert kinds(core.on_timer(Now(WALL0, t0 + 4 * period + period // 2))).count("Step") == 3
    assert kinds(core.on_timer(Now(WALL0, t0 + 5 * period))).count("Step") == 1
    assert core.caught_up_periods == 2
    # a stall beyond the cap: MAX_CATCH_UP_PERIODS integrated, the rest dropped, counted
    late = t0 + (5 + 80) * period
    actions = core.on_timer(Now(WALL0, late))
    assert kinds(actions).count("Step") == MAX_CATCH_UP_PERIODS
    assert all(a == Step(None) for a in actions if isinstance(a, Step))  # braked: stale
    assert core.dropped_periods == 80 - MAX_CATCH_UP_PERIODS
    assert kinds(core.on_timer(Now(WALL0, late + period))).count("Step") == 1
