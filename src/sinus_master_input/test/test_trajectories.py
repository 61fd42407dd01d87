"""Scripted trajectories: shape, smoothness (C2), limits, timing and reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sinus_master_input.trajectories import (
    HOME_POSE,
    JOINT_LOWER,
    JOINT_UPPER,
    LIMIT_MARGIN,
    Hold,
    MinimumJerkSchedule,
    Move,
    MultiSine,
    SinusAccess,
    Steps,
    Trajectory,
    make_trajectory,
    minimum_jerk,
)

PI = math.pi


def sampled(traj: Trajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = [traj.sample(float(t)) for t in times]
    return tuple(np.array([r[i] for r in rows]) for i in range(3))  # type: ignore[return-value]


def all_trajectories() -> list[Trajectory]:
    return [
        SinusAccess(),
        SinusAccess(duration_scale=0.5),
        MultiSine(seed=3),
        MultiSine(),
        Steps(),
        Hold((0.01, 0.2, 1.0, 0.5)),
    ]


def test_minimum_jerk_hand_values() -> None:
    s, ds, dds = minimum_jerk(np.array([0.0, 0.25, 0.5, 1.0, -1.0, 2.0]))
    # s(1/4) = 10/64 - 15/256 + 6/1024; midpoint: s = 1/2, s' = 15/8, s'' = 0.
    assert_allclose(s, [0.0, 0.103515625, 0.5, 1.0, 0.0, 1.0], atol=1e-15)
    assert_allclose(ds, [0.0, 30 / 16 * (1 - 0.5 + 1 / 16), 1.875, 0.0, 0.0, 0.0], atol=1e-14)
    assert_allclose(dds, [0.0, 60 * 0.25 - 180 / 16 + 120 / 64, 0.0, 0.0, 0.0, 0.0], atol=1e-13)


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda t: type(t).__name__)
def test_sample_shape_and_fresh_arrays(traj: Trajectory) -> None:
    q, qd, qdd = traj.sample(1.3)
    assert q.shape == qd.shape == qdd.shape == (4,)
    q[:] = 99.0
    assert traj.sample(1.3)[0][0] != 99.0


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda t: type(t).__name__)
def test_derivatives_match_finite_differences(traj: Trajectory) -> None:
    times = np.linspace(-0.5, max(traj.duration, 2.0) + 0.5, 1501)
    # Central differences are O(h^2) where smooth; where a move starts or ends the jerk
    # steps (by up to 60 d / T^3, ~1.2e3 rad/s^3 for the default steps), which bounds the
    # error of differencing qd by h/4 times that step: 3e-4 at h = 1e-6. A jump in qdd
    # itself would show as an error of order qdd (units/s^2).
    h = 1e-5
    q_plus, _, _ = sampled(traj, times + h)
    q_minus, _, _ = sampled(traj, times - h)
    _, qd, qdd = sampled(traj, times)
    assert_allclose((q_plus - q_minus) / (2 * h), qd, atol=1e-6)
    h = 1e-6
    _, qd_plus, _ = sampled(traj, times + h)
    _, qd_minus, _ = sampled(traj, times - h)
    assert_allclose((qd_plus - qd_minus) / (2 * h), qdd, atol=1e-3)


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda t: type(t).__name__)
def test_acceleration_is_continuous(traj: Trajectory) -> None:
    # C2: on a 0.5 ms grid qdd moves by at most jerk * dt (< 2000 * dt = 1 unit/s^2); a
    # jump (a C1-only profile) would show as a step of order qdd itself (10-60 units/s^2).
    dt = 5e-4
    times = np.arange(-0.2, traj.duration + 0.2, dt)
    _, _, qdd = sampled(traj, times)
    assert np.max(np.abs(np.diff(qdd, axis=0))) < 2000.0 * dt


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda t: type(t).__name__)
def test_limits_respected_with_margin(traj: Trajectory) -> None:
    times = np.arange(-1.0, traj.duration + 2.0, 2e-3)
    q, _, _ = sampled(traj, times)
    lo = np.array(JOINT_LOWER) + np.array(LIMIT_MARGIN)
    hi = np.array(JOINT_UPPER) - np.array(LIMIT_MARGIN)
    assert np.all(q >= lo - 1e-12)
    assert np.all(q <= hi + 1e-12)


def test_sinus_access_waypoints() -> None:
    traj = SinusAccess()
    assert traj.duration == 20.0
    assert [p.name for p in traj.phases] == [
        "insert",
        "rotate",
        "bend",
        "grasp",
        "unbend",
        "unrotate",
        "retract",
    ]
    q, qd, qdd = traj.sample(0.0)
    assert_allclose(q, HOME_POSE)
    assert_allclose(qd, 0.0)
    assert_allclose(qdd, 0.0)
    # Each phase's joint reaches its target at the phase end.
    for phase in traj.phases:
        assert_allclose(traj.sample(phase.t_end)[0][phase.joint], phase.target, atol=1e-12)
    # Mid-insertion (t = 2.5 s of 0.5-4.5 s): half way, at the peak speed 1.875 d / T.
    q, qd, _ = traj.sample(2.5)
    assert_allclose(q[0], 0.002 + 0.028 / 2)
    assert_allclose(qd[0], 1.875 * 0.028 / 4.0)
    # Overlap: at 4.25 s insertion is still finishing while rotation has begun.
    _, qd, _ = traj.sample(4.25)
    assert qd[0] > 0.0 and qd[1] > 0.0
    # The hold (11.5-12.5 s): inserted 30 mm, rotated 90 deg, bent 180 deg, jaws closed.
    for t in (11.5, 12.0, 12.5):
        q, qd, _ = traj.sample(t)
        assert_allclose(q, [0.030, PI / 2, PI, 0.1], atol=1e-12)
        assert_allclose(qd, 0.0, atol=1e-12)
    # Withdrawn at 19.5 s, jaws still closed on the sample; holds after the end.
    for t in (19.5, 20.0, 25.0):
        assert_allclose(traj.sample(t)[0], [0.002, 0.0, 0.05, 0.1], atol=1e-12)


def test_sinus_access_duration_scale() -> None:
    slow = SinusAccess(duration_scale=2.0)
    ref = SinusAccess()
    assert slow.duration == 40.0
    for t in (1.0, 5.0, 9.3, 14.0, 18.2):
        q_ref, qd_ref, qdd_ref = ref.sample(t)
        q, qd, qdd = slow.sample(2.0 * t)
        assert_allclose(q, q_ref, atol=1e-12)
        assert_allclose(qd, qd_ref / 2.0, atol=1e-12)
        assert_allclose(qdd, qdd_ref / 4.0, atol=1e-12)


def test_sinus_access_peak_speeds() -> None:
    # 1.875 d / T per phase: retract 0.028 m / 3 s, unbend (pi - 0.05) / 3.5 s.
    _, qd, _ = sampled(SinusAccess(), np.arange(0.0, 20.0, 1e-3))
    assert_allclose(
        np.max(np.abs(qd), axis=0),
        [1.875 * 0.028 / 3.0, 1.875 * (PI / 2) / 2.5, 1.875 * (PI - 0.05) / 3.5, 1.875 * 0.8 / 1.5],
        rtol=1e-5,
    )


def test_sinus_access_rejects_targets_outside_limits() -> None:
    with pytest.raises(ValueError, match="translation"):
        SinusAccess(insertion_depth=0.0395)
    with pytest.raises(ValueError, match="deflection"):
        SinusAccess(bend=1.5 * PI)
    with pytest.raises(ValueError, match="duration_scale"):
        SinusAccess(duration_scale=0.0)


def test_multisine_seeded_reproducibility() -> None:
    times = np.linspace(0.0, 10.0, 57)
    a = sampled(MultiSine(seed=7), times)
    b = sampled(MultiSine(seed=7), times)
    c = sampled(MultiSine(seed=np.random.default_rng(7)), times)
    d = sampled(MultiSine(seed=8), times)
    for x, y, z in zip(a, b, c, strict=True):
        assert_array_equal(x, y)
        assert_array_equal(x, z)
    assert not np.allclose(a[0], d[0])


def test_multisine_schroeder_phases_and_frequencies() -> None:
    ms = MultiSine(n_sines=4)
    k = np.arange(1, 5)
    assert_allclose(ms.phases, np.tile(-PI * k * (k - 1) / 4, (4, 1)))
    f = ms.frequencies_hz
    assert f.shape == (4, 4)
    # Distinct over all joints, harmonics of 1/period = 0.05 Hz, inside 0.1-3 Hz.
    assert len(np.unique(f)) == 16
    assert_allclose(f / 0.05, np.round(f / 0.05), atol=1e-9)
    assert f.min() >= 0.1 - 1e-12 and f.max() <= 3.0 + 1e-12
    assert_allclose(f.min(), 0.1)
    assert_allclose(f.max(), 3.0)


def test_multisine_fade_in_and_amplitude_bound() -> None:
    center = np.array([0.02, 0.0, 0.75 * PI, PI / 6])
    amplitude = np.array([0.008, 0.5, 0.6, 0.25])
    ms = MultiSine(seed=1)
    q, qd, qdd = ms.sample(0.0)
    assert_allclose(q, center)
    assert_allclose(qd, 0.0)
    assert_allclose(qdd, 0.0)
    # Half way through the 1 s fade the minimum-jerk weight is 1/2 of the full excitation.
    arg = 2 * PI * ms.frequencies_hz * 0.5 + ms.phases
    x = np.sum(amplitude[:, None] / 8 * np.sin(arg), axis=1)
    assert_allclose(ms.sample(0.5)[0], center + 0.5 * x, atol=1e-12)
    q_all, _, _ = sampled(ms, np.arange(0.0, ms.duration, 2e-3))
    assert np.all(np.abs(q_all - center) <= amplitude + 1e-12)
    assert ms.duration == 21.0
    # After the fade, |qd| <= sum_k (A / 8) * 2 pi f_k per joint, whatever the phases.
    _, qd_all, _ = sampled(ms, np.arange(1.0, ms.duration, 2e-3))
    bound = np.sum(amplitude[:, None] / 8 * 2 * PI * ms.frequencies_hz, axis=1)
    assert_allclose(ms.peak_velocity_bound, bound)
    assert np.all(np.max(np.abs(qd_all), axis=0) <= bound)


def test_multisine_duration_scale_dilates_time() -> None:
    ref, slow = MultiSine(seed=2), MultiSine(seed=2, duration_scale=2.0)
    assert_allclose(slow.frequencies_hz, ref.frequencies_hz / 2)
    for t in (0.3, 1.7, 6.1):
        assert_allclose(slow.sample(2 * t)[0], ref.sample(t)[0], atol=1e-12)
        assert_allclose(slow.sample(2 * t)[1], ref.sample(t)[1] / 2, atol=1e-12)


def test_multisine_rejects_bad_options() -> None:
    with pytest.raises(ValueError, match="deflection"):
        MultiSine(amplitude=(0.008, 0.5, 2.4, 0.25))
    with pytest.raises(ValueError, match="distinct sines"):
        MultiSine(n_sines=20, period=10.0)
    with pytest.raises(ValueError, match="f_min_hz"):
        MultiSine(f_min_hz=3.0, f_max_hz=1.0)
    with pytest.raises(ValueError, match="amplitude"):
        MultiSine(amplitude=(0.008, -0.5, 0.6, 0.25))


def test_steps_default_sequence() -> None:
    start = np.array([0.020, 0.0, 0.75 * PI, PI / 6])
    steps = Steps()
    assert steps.duration == 1.0 + 8 * 2.0
    assert_allclose(steps.sample(0.9)[0], start)
    # First ramp: translation +5 mm over 1.00-1.25 s, half way at 1.125 s at 1.875 d / T.
    q, qd, _ = steps.sample(1.125)
    assert_allclose(q, start + np.array([0.0025, 0, 0, 0]))
    assert_allclose(qd, [1.875 * 0.005 / 0.25, 0, 0, 0])
    assert_allclose(steps.sample(2.5)[0], start + np.array([0.005, 0, 0, 0]))
    assert_allclose(steps.sample(4.0)[0], start)
    # Rotation steps at 5 s, deflection at 9 s, gripper at 13 s.
    assert_allclose(steps.sample(6.0)[0], start + np.array([0, 0.3, 0, 0]))
    assert_allclose(steps.sample(10.0)[0], start + np.array([0, 0, 0.3, 0]))
    assert_allclose(steps.sample(14.0)[0], start + np.array([0, 0, 0, 0.2]))
    assert_allclose(steps.sample(17.0)[0], start)


def test_steps_explicit_targets_and_ramp() -> None:
    targets = [[0.01, 0.5, 1.0, 0.3], [0.03, -0.5, 2.0, 0.6]]
    steps = Steps(start=(0.02, 0.0, 1.5, 0.5), targets=targets, hold_time=1.0, ramp_duration=0.5)
    assert_allclose(steps.step_times, [1.0, 2.0])
    assert_allclose(steps.sample(1.5)[0], targets[0])
    assert_allclose(steps.sample(1.25)[0], [0.015, 0.25, 1.25, 0.4])
    assert_allclose(steps.sample(2.5)[0], targets[1])
    with pytest.raises(ValueError, match="hold_time"):
        Steps(hold_time=0.1, ramp_duration=0.2)
    with pytest.raises(ValueError, match="targets must have shape"):
        Steps(targets=[[0.0, 0.0]])
    with pytest.raises(ValueError, match="gripper"):
        Steps(targets=[[0.02, 0.0, 1.0, 1.2]])


def test_schedule_rejects_overlapping_moves_of_one_joint() -> None:
    with pytest.raises(ValueError, match="moves of rotation overlap"):
        MinimumJerkSchedule(HOME_POSE, [Move(1, 0.0, 2.0, 1.0), Move(1, 1.0, 1.0, 0.0)])


def test_hold() -> None:
    hold = Hold((0.01, 0.2, 1.0, 0.5))
    q, qd, qdd = hold.sample(123.0)
    assert_allclose(q, [0.01, 0.2, 1.0, 0.5])
    assert_allclose(qd, 0.0)
    assert_allclose(qdd, 0.0)
    assert_allclose(Hold().sample(0.0)[0], HOME_POSE)
    with pytest.raises(ValueError, match=r"q must have shape \(4,\)"):
        Hold((0.0, 0.0))


def test_sample_rejects_non_finite_time() -> None:
    with pytest.raises(ValueError, match="finite"):
        SinusAccess().sample(float("nan"))


def test_make_trajectory() -> None:
    assert isinstance(make_trajectory("sinus_access"), SinusAccess)
    assert isinstance(make_trajectory("multisine", seed=0, duration_scale=1.0), MultiSine)
    assert isinstance(make_trajectory("steps", ramp_duration=0.3), Steps)
    assert isinstance(make_trajectory("hold"), Hold)
    assert make_trajectory("sinus_access", duration_scale=1.5).duration == 30.0
    with pytest.raises(ValueError, match=r"unknown trajectory 'circle'.*multisine.*sinus_access"):
        make_trajectory("circle")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['speed'\] for trajectory 'steps'"):
        make_trajectory("steps", speed=2.0)
