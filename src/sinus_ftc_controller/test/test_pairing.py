"""Lock-step pairing of states, setpoints and estimates, and its wall-clock deadlines
(pairing.py), without ROS: plain stamps and arrays in, pairs out."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from numpy.testing import assert_array_equal

from sinus_ftc_controller.pairing import (
    ACTUATOR,
    DELIVERED,
    EMPTY,
    ENCODER,
    IGNORED,
    MISSING,
    LatestEstimates,
    LockstepPairer,
)

MS = 1_000_000
DT_NS = 2 * MS
Q = np.array([0.002, 0.0, 0.05, 0.9])
QD = np.zeros(4)
Q_D = Q + 0.01
QD_D = np.full(4, 0.1)
F_HAT = np.array([0.0, 0.0, 0.0012, 0.0])
S_HAT = np.array([0.0, 0.0, 0.02, 0.0])


def pairer(uses_estimates: bool = False, duration_ns: int = 0) -> LockstepPairer:
    return LockstepPairer(
        uses_estimates=uses_estimates,
        setpoint_wait_s=1.0,
        estimate_wait_s=0.5,
        state_wait_s=3.0,
        duration_ns=duration_ns,
    )


def test_a_stamp_is_answered_once_its_state_and_setpoint_are_there_in_any_order() -> None:
    p = pairer()
    assert p.add_setpoint(0, Q_D, QD_D, 10.0, False) == []
    (pair,) = p.add_state(0, Q, QD, 10.0, False)
    assert (pair.stamp_ns, pair.setpoint, pair.estimates) == (0, DELIVERED, None)
    assert pair.q is Q and pair.q_d is Q_D and pair.qd_d is QD_D
    assert p.add_state(DT_NS, Q, QD, 10.0, False) == []
    (pair,) = p.add_setpoint(DT_NS, None, None, 10.0, False)  # the "nothing new" marker
    assert (pair.stamp_ns, pair.setpoint, pair.q_d) == (DT_NS, EMPTY, None)
    assert p.answered_ns == DT_NS and not p.states and not p.setpoints
    # a message for an answered stamp comes too late: dropped
    assert p.add_setpoint(DT_NS, Q_D, QD_D, 10.0, False) == []
    assert not p.setpoints


def test_the_setpoint_wait_is_armed_by_the_first_setpoint_then_missing_after_it() -> None:
    p = pairer()
    assert p.add_state(0, Q, QD, 10.0, False) == []
    assert p.setpoint_waiting is None  # nothing heard yet: a slow start is no fault
    assert p.check(1000.0, False).pairs == []
    p.add_setpoint(0, Q_D, QD_D, 1000.0, False)
    assert p.add_state(DT_NS, Q, QD, 1000.0, False) == []
    assert p.setpoint_waiting == (DT_NS, 1001.0)
    assert p.check(1000.999, False).pairs == []
    found = p.check(1001.0, False)
    assert found.missing_setpoint_ns == DT_NS
    assert [(x.stamp_ns, x.setpoint) for x in found.pairs] == [(DT_NS, MISSING)]
    # the link's end sent nothing since: the next state is answered at once
    (pair,) = p.add_state(2 * DT_NS, Q, QD, 1001.0, False)
    assert pair.setpoint == MISSING
    # it is back (a late message of stamp 2 is dropped): stamp 3 waits for its own again
    assert p.add_setpoint(2 * DT_NS, Q_D, QD_D, 1001.0, False) == []
    assert p.add_state(3 * DT_NS, Q, QD, 1001.0, False) == []
    (pair,) = p.add_setpoint(3 * DT_NS, Q_D, QD_D, 1001.0, False)
    assert (pair.stamp_ns, pair.setpoint) == (3 * DT_NS, DELIVERED)


def test_observer_based_laws_wait_for_both_estimates_then_fall_back() -> None:
    p = pairer(uses_estimates=True)
    p.add_setpoint(0, Q_D, QD_D, 10.0, False)
    p.add_state(0, Q, QD, 10.0, False)
    assert p.check(100.0, False).pairs == []  # no estimate yet: no deadline either
    assert p.add_estimate(ACTUATOR, 0, F_HAT, 100.0, False) == []
    (pair,) = p.add_estimate(ENCODER, 0, S_HAT, 100.0, False)
    assert pair.estimates is not None
    assert_array_equal(pair.estimates[0], F_HAT)
    assert_array_equal(pair.estimates[1], S_HAT)
    # stamp 1: no estimates; answered without them once the wait is over
    p.add_state(DT_NS, Q, QD, 100.0, False)
    p.add_setpoint(DT_NS, Q_D, QD_D, 100.0, False)
    assert p.estimate_waiting == (DT_NS, 100.5)
    assert p.check(100.4, False).pairs == []
    (pair,) = p.check(100.5, False).pairs
    assert (pair.stamp_ns, pair.estimates) == (DT_NS, None)
    # the observer sent nothing since: stamps 2 and 3 are answered at once without
    for k in (2, 3):
        p.add_setpoint(k * DT_NS, Q_D, QD_D, 100.5, False)
        (pair,) = p.add_state(k * DT_NS, Q, QD, 100.5, False)
        assert pair.estimates is None
    # it is back (stamp 3's estimate, late): stamp 4 waits for its own again
    assert p.add_estimate(ACTUATOR, 3 * DT_NS, F_HAT, 100.5, False) == []
    p.add_setpoint(4 * DT_NS, Q_D, QD_D, 100.5, False)
    assert p.add_state(4 * DT_NS, Q, QD, 100.5, False) == []
    p.add_estimate(ACTUATOR, 4 * DT_NS, F_HAT, 100.5, False)
    (pair,) = p.add_estimate(ENCODER, 4 * DT_NS, S_HAT, 100.5, False)
    assert pair.stamp_ns == 4 * DT_NS and pair.estimates is not None


def test_an_intruder_means_no_wait_for_a_setpoint_and_its_setpoints_are_ignored() -> None:
    p = pairer()
    p.add_setpoint(0, Q_D, QD_D, 10.0, False)
    p.add_state(0, Q, QD, 10.0, False)
    assert p.add_state(DT_NS, Q, QD, 10.0, False) == []  # waits for its setpoint
    (pair,) = p.retry(10.0, True)  # an intruder appeared: held anyway, no wait
    assert (pair.stamp_ns, pair.setpoint) == (DT_NS, IGNORED)
    p.add_state(2 * DT_NS, Q, QD, 10.0, True)
    p.add_setpoint(3 * DT_NS, Q_D, QD_D, 10.0, True)
    (pair,) = p.add_state(3 * DT_NS, Q, QD, 10.0, True)
    assert pair.setpoint == IGNORED  # delivered while intruded: not used
    p.add_setpoint(5 * DT_NS, Q_D, QD_D, 10.0, True)
    p.forget_setpoints()  # the intruder is gone: what came meanwhile is dropped
    assert p.add_state(5 * DT_NS, Q, QD, 10.0, False) == []


def test_older_buffered_messages_are_dropped_once_a_later_stamp_is_answered() -> None:
    p = pairer(uses_estimates=True)
    p.add_setpoint(0, Q_D, QD_D, 10.0, False)
    p.add_estimate(ACTUATOR, 0, F_HAT, 10.0, False)
    p.add_estimate(ACTUATOR, DT_NS, F_HAT, 10.0, False)
    p.add_estimate(ENCODER, DT_NS, S_HAT, 10.0, False)
    p.add_setpoint(DT_NS, Q_D, QD_D, 10.0, False)
    (pair,) = p.add_state(DT_NS, Q, QD, 10.0, False)
    assert pair.stamp_ns == DT_NS
    assert not p.setpoints and not p.estimates[ACTUATOR] and not p.estimates[ENCODER]


def test_a_state_that_does_not_come_is_stale_once_but_not_after_the_end_of_the_run() -> None:
    p = pairer()
    p.add_setpoint(0, Q_D, QD_D, 10.0, False)
    p.add_state(0, Q, QD, 10.0, False)
    assert p.owed_since == 10.0
    assert not p.check(13.0, False).state_went_stale  # 3 s: not more than the wait
    assert p.check(13.01, False).state_went_stale
    assert p.state_stale and p.state_stale_episodes == 1
    assert not p.check(20.0, False).state_went_stale  # once, not every tick
    assert p.state_came() and not p.state_stale
    assert not p.state_came()
    ended = pairer(duration_ns=DT_NS)
    for k in (0, 1):
        ended.add_setpoint(k * DT_NS, Q_D, QD_D, 10.0, False)
        ended.add_state(k * DT_NS, Q, QD, 10.0, False)
    assert ended.owed_since is None
    assert not ended.check(100.0, False).state_went_stale


def test_waits_in_use() -> None:
    assert pairer().waits() == [1.0, 3.0]
    assert pairer(uses_estimates=True).waits() == [1.0, 3.0, 0.5]


def test_real_time_takes_the_latest_estimates_while_neither_is_too_old() -> None:
    latest = LatestEstimates(0.05)
    assert latest.at(0) is None
    latest.take(ACTUATOR, 0, F_HAT)
    assert latest.at(0) is None  # the encoder's is missing
    latest.take(ENCODER, 10 * MS, S_HAT)
    got = latest.at(50 * MS)  # the older one is 50 ms old: not more than the timeout
    assert got is not None and got[0] is F_HAT and got[1] is S_HAT
    assert latest.at(50 * MS + 1) is None


def test_the_cores_import_no_rclpy() -> None:
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        "import sinus_ftc_controller.params, sinus_ftc_controller.pairing\n"
        "import sinus_ftc_controller.supervisor, sinus_ftc_controller.status\n"
        "import sinus_ftc_controller.inputs, sinus_ftc_controller.parts\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
