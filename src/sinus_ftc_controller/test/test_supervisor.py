"""The hold / fallback supervisor (supervisor.py), without ROS: why the controller holds,
the reference its law is given, and the setpoint record."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal

from sinus_ftc_controller.controller_core import HoldReference, LinkMonitor
from sinus_ftc_controller.pairing import DELIVERED, EMPTY, IGNORED, MISSING, Pair
from sinus_ftc_controller.supervisor import HoldSupervisor

MS = 1_000_000
DT_NS = 2 * MS
HOME = np.array([0.002, 0.0, 0.05, 0.9])
ZERO = np.zeros(4)
Q_D = HOME + np.array([0.001, 0.02, 0.03, 0.01])
QD_D = np.array([0.002, 0.05, -0.04, 0.01])
S_HAT = np.array([0.0, 0.0, 0.02, 0.0])
LIMIT = (0.05, 4.0, 5.0, 3.0)


def supervisor(*, lockstep: bool = True, uses_estimates: bool = False) -> HoldSupervisor:
    return HoldSupervisor(
        HoldReference(0.3, LIMIT),
        LinkMonitor(DT_NS, 20 * MS, 500 * MS),
        setpoint_timeout_ns=30 * MS,
        state_timeout_ns=3 * DT_NS,
        lockstep=lockstep,
        uses_estimates=uses_estimates,
    )


def pair(t: int, kind: str = DELIVERED) -> Pair:
    if kind == DELIVERED:
        return Pair(t, HOME, ZERO, kind, Q_D, QD_D, None)
    return Pair(t, HOME, ZERO, kind, None, None, None)


def test_the_causes_of_a_hold() -> None:
    sup = supervisor(lockstep=False)
    assert sup.causes(False) == ["no setpoint delivered yet"]
    assert sup.causes(True) == ["intruders", "no setpoint delivered yet"]
    sup.setpoint(0, Q_D, QD_D, 0, False)
    assert sup.causes(False) == []
    sup.setpoint_watch.check(31 * MS)
    sup.state_watch.feed(0)
    sup.state_watch.check(7 * MS)
    assert sup.causes(False) == ["setpoints stale", "states stale"]
    lockstep = supervisor()
    lockstep.lockstep_setpoint(pair(0))
    lockstep.state_watch.check(10**9)  # lock-step: the pairer watches the states
    assert lockstep.causes(False) == []


def test_tracking_the_live_setpoint_passes_it_unchanged() -> None:
    sup = supervisor()
    sup.lockstep_setpoint(pair(0))
    step = sup.answer(0, HOME, ZERO, None, False)
    assert step is not None
    assert step.q_d is Q_D and step.qd_d is QD_D  # the same arrays: bit for bit
    assert step.desired_acceleration is None  # the core differentiates the setpoints
    assert (step.hold_began, step.released, step.fell_back) == (None, False, False)
    assert sup.commands == 1 and sup.last_command_ns == 0


def test_a_hold_freezes_at_the_tracked_position_and_comes_back_after_release() -> None:
    sup = supervisor(uses_estimates=True)
    sup.lockstep_setpoint(pair(0))
    sup.answer(0, HOME, ZERO, (ZERO, ZERO), False)
    # an intruder: held at the position the law tracks (measurement less encoder fault)
    step = sup.answer(DT_NS, HOME, ZERO, (ZERO, S_HAT), True)
    assert step is not None and step.hold_began == ("intruders",)
    assert_array_equal(step.q_d, HOME - S_HAT)
    assert_array_equal(step.qd_d, ZERO)
    assert step.desired_acceleration is not None
    assert_array_equal(step.desired_acceleration, ZERO)
    step = sup.answer(2 * DT_NS, HOME + 1.0, ZERO, (ZERO, ZERO), True)
    assert step is not None and step.hold_began is None  # holding already: same point
    assert_array_equal(step.q_d, HOME - S_HAT)
    # gone: released, the way back starts at the hold point at rest
    step = sup.answer(3 * DT_NS, HOME, ZERO, (ZERO, ZERO), False)
    assert step is not None and step.released and step.desired_acceleration is None
    assert_array_equal(step.q_d, HOME - S_HAT)
    assert_array_equal(step.qd_d, ZERO)
    assert sup.hold.holds == 1 and sup.hold.phase(3 * DT_NS) == "recovering"


def test_a_step_without_estimates_is_a_counted_fallback() -> None:
    sup = supervisor(uses_estimates=True)
    sup.lockstep_setpoint(pair(0))
    step = sup.answer(0, HOME, ZERO, None, False)
    assert step is not None and step.fell_back and step.estimates is None
    assert sup.estimates_stale and sup.fallbacks == 1
    step = sup.answer(DT_NS, HOME, ZERO, (ZERO, ZERO), False)
    assert step is not None and not step.fell_back
    assert not sup.estimates_stale and sup.fallbacks == 1
    flc = supervisor()  # the FLC takes no estimates: never a fallback
    flc.lockstep_setpoint(pair(0))
    step = flc.answer(0, HOME, ZERO, None, False)
    assert step is not None and not step.fell_back and flc.fallbacks == 0


def test_real_time_a_state_older_than_the_last_command_is_not_answered() -> None:
    sup = supervisor(lockstep=False)
    sup.setpoint(0, Q_D, QD_D, 0, False)
    assert sup.answer(10 * MS, HOME, ZERO, None, False) is not None
    assert sup.answer(10 * MS, HOME, ZERO, None, False) is None
    assert sup.answer(9 * MS, HOME, ZERO, None, False) is None
    assert sup.late_states == 2 and sup.commands == 1


def test_real_time_without_states_the_last_state_is_held_each_period() -> None:
    sup = supervisor(lockstep=False)
    sup.setpoint(0, Q_D, QD_D, 1 * MS, False)
    assert not sup.state(0, HOME, QD_D, 0)
    sup.last_estimates = (ZERO, S_HAT)
    assert not sup.tick(6 * MS)  # 3 periods: not more than the timeout
    assert sup.tick(7 * MS)
    step = sup.hold_last_state(7 * MS, False)
    assert step.hold_began == ("states stale",)
    assert step.stamp_ns == 7 * MS and step.q is HOME
    assert_array_equal(step.q_d, HOME - S_HAT)
    for zero in (step.qd, step.qd_d, step.desired_acceleration):
        assert zero is not None
        assert_array_equal(zero, ZERO)
    assert sup.hold_last_state(9 * MS, False).hold_began is None
    assert (sup.hold_commands, sup.commands, sup.last_command_ns) == (2, 2, 9 * MS)
    assert sup.state(10 * MS, HOME, ZERO, 10 * MS)  # the states are back


def test_the_setpoint_record_of_lockstep_stamps() -> None:
    sup = supervisor()
    for k, kind in enumerate((DELIVERED, EMPTY, MISSING, IGNORED, DELIVERED)):
        sup.lockstep_setpoint(pair(k * DT_NS, kind))
    assert sup.latest_setpoint is not None and sup.latest_setpoint[0] == 4 * DT_NS
    assert (sup.setpoint_fallbacks, sup.ignored_setpoints) == (1, 1)
    values = sup.link.values()  # the empty and the missing tick; the ignored is no miss
    assert (values["delivered"], values["missing"]) == (2, 2)


def test_no_setpoint_yet_lockstep_after_a_command_real_time_after_the_timeout() -> None:
    lockstep = supervisor()
    assert not lockstep.no_setpoint_yet(0)
    lockstep.lockstep_setpoint(pair(0, MISSING))
    lockstep.answer(0, HOME, ZERO, None, False)
    assert lockstep.no_setpoint_yet(0)
    real_time = supervisor(lockstep=False)
    real_time.state(0, HOME, ZERO, 5_000 * MS)
    assert not real_time.no_setpoint_yet(5_030 * MS)
    assert real_time.no_setpoint_yet(5_031 * MS)
    real_time.setpoint(5_031 * MS, Q_D, QD_D, 5_031 * MS, True)  # an intruder's: ignored
    assert real_time.latest_setpoint is None and real_time.ignored_setpoints == 1
