"""Teleoperation processing: tremor filter, clutch, operator presence, limits, config."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sinus_master_input.teleop import (
    TeleopConfig,
    TeleopOutput,
    TeleopProcessor,
    TeleopState,
    TremorFilter,
)
from sinus_master_input.trajectories import JOINT_UPPER

RATE = 500.0
DT = 1.0 / RATE
Q0 = np.array([0.010, 0.2, 1.0, 0.5])
M0 = np.array([0.1, -0.3, 0.7, 0.2])


def db(gain: np.ndarray) -> np.ndarray:
    return np.asarray(20.0 * np.log10(gain), dtype=np.float64)


def digital_butterworth_gain(f: np.ndarray, fc: float, fs: float, order: int) -> np.ndarray:
    # The bilinear transform maps f to the analog frequency tan(pi f / fs); with the
    # cutoff pre-warped the same way, |H| is the analog Butterworth law in those terms.
    ratio = np.tan(np.pi * f / fs) / np.tan(np.pi * fc / fs)
    return np.asarray(1.0 / np.sqrt(1.0 + ratio ** (2 * order)), dtype=np.float64)


def run(
    proc: TeleopProcessor,
    masters: Sequence[np.ndarray] | np.ndarray,
    *,
    clutch: bool = False,
    operator_present: bool = True,
) -> list[TeleopOutput]:
    return [proc.step(m, clutch=clutch, operator_present=operator_present) for m in masters]


def ramp(start: np.ndarray, delta: np.ndarray, seconds: float, hold: float) -> np.ndarray:
    """Master samples: a cosine move by ``delta`` over ``seconds``, then ``hold`` s still."""
    n_move, n_hold = round(seconds * RATE), round(hold * RATE)
    s = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n_move + 1) / n_move)
    moving = start + s[:, None] * delta
    return np.vstack([moving, np.repeat((start + delta)[None, :], n_hold, axis=0)])


def fast_config(**overrides: Any) -> TeleopConfig:
    """A config whose velocity limit never binds, so the mapping itself can be checked."""
    options: dict[str, Any] = {
        "rate_hz": RATE,
        "motion_scale": (0.5, 1.0, 2.0, 1.0),
        "velocity_limit": (10.0, 100.0, 100.0, 100.0),
    }
    options.update(overrides)
    return TeleopConfig(**options)


# --- tremor filter ---------------------------------------------------------------------


def test_filter_design_matches_hand_derived_butterworth() -> None:
    filt = TremorFilter(4.0, RATE, order=4)
    assert filt.sos.shape == (2, 6)
    f = np.array([0.0, 0.5, 1.0, 4.0, 8.0, 10.0, 12.0, 50.0])
    assert_allclose(
        filt.frequency_response(f), digital_butterworth_gain(f, 4.0, RATE, 4), rtol=1e-9
    )
    # The -3 dB point sits exactly at the cutoff.
    assert_allclose(db(filt.frequency_response([4.0])), [-10 * math.log10(2)], atol=1e-9)


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_filter_meets_the_tremor_specification(rate: float) -> None:
    filt = TremorFilter(4.0, rate)
    tremor = db(filt.frequency_response(np.linspace(8.0, 12.0, 41)))
    motion = db(filt.frequency_response(np.linspace(0.0, 1.0, 41)))
    assert np.all(tremor <= -20.0)
    assert np.all(motion >= -1.0)
    # Hand values of the analog prototype 1/sqrt(1 + (f/4)^8): -24.09 dB at 8 Hz,
    # -6.6e-5 dB at 1 Hz; the bilinear warp makes the digital filter a bit steeper.
    assert -24.3 < tremor[0] < -24.09
    assert_allclose(motion[-1], -10 * math.log10(1 + 0.25**8), atol=1e-6)


def simulated_gain(filt: TremorFilter, freq: float, seconds: float) -> np.ndarray:
    t = np.arange(round(seconds * RATE)) * DT
    # Each channel a different amplitude and offset: channels must not interact.
    amplitude = np.array([1.0, 0.5, 2.0, 0.1])
    offset = np.array([0.0, 1.0, -2.0, 0.3])
    filt.reset(offset)
    out = np.array([filt.step(offset + amplitude * math.sin(2 * math.pi * freq * tk)) for tk in t])
    steady = out[len(t) // 2 :] - offset
    return np.max(np.abs(steady), axis=0) / amplitude  # type: ignore[no-any-return]


def test_simulated_10_hz_tremor_is_attenuated_20_db() -> None:
    filt = TremorFilter(4.0, RATE)
    gain = simulated_gain(filt, 10.0, 4.0)
    assert np.all(db(gain) <= -20.0)
    # The time-domain peak agrees with the frequency response (-31.9 dB).
    assert_allclose(gain, filt.frequency_response([10.0])[0], rtol=0.02)


def test_simulated_half_hertz_motion_passes_within_1_db() -> None:
    filt = TremorFilter(4.0, RATE)
    gain = simulated_gain(filt, 0.5, 8.0)
    assert np.all(db(gain) >= -1.0)
    assert_allclose(gain, 1.0, atol=2e-3)


def test_filter_reset_starts_without_transient() -> None:
    filt = TremorFilter(4.0, RATE)
    value = np.array([0.02, -1.0, 3.0, 0.7])
    filt.reset(value)
    out = np.array([filt.step(value) for _ in range(200)])
    assert_allclose(out, np.tile(value, (200, 1)), atol=1e-12)


def test_filter_rejects_bad_design() -> None:
    with pytest.raises(ValueError, match="cutoff_hz"):
        TremorFilter(300.0, RATE)
    with pytest.raises(ValueError, match="order"):
        TremorFilter(4.0, RATE, order=0)


# --- following and scaling -------------------------------------------------------------


def test_following_maps_scaled_master_increments() -> None:
    proc = TeleopProcessor(fast_config(), Q0)
    first = proc.step(M0, clutch=False, operator_present=True)
    assert first.state is TeleopState.FOLLOWING
    assert_array_equal(first.q, Q0)
    delta = np.array([0.004, 0.1, 0.2, -0.1])
    out = run(proc, ramp(M0, delta, 1.0, 2.0))
    # slave = anchor + scale * (master - anchor_master) once the filter has settled (its
    # slowest pole, -0.38 * 2 pi * 4 Hz = -9.6 /s, leaves ~1e-9 of the transient after 2 s).
    assert_allclose(out[-1].q, Q0 + np.array([0.5, 1.0, 2.0, 1.0]) * delta, atol=1e-9)
    assert_allclose(out[-1].qd, 0.0, atol=1e-6)
    assert out[-1].message == "following"


def test_qd_is_the_backward_difference_of_q() -> None:
    proc = TeleopProcessor(TeleopConfig(rate_hz=RATE), Q0)
    out = run(proc, ramp(M0, np.array([0.01, 0.5, -0.4, 0.2]), 0.5, 0.2))
    q = np.array([o.q for o in out])
    qd = np.array([o.qd for o in out])
    assert_allclose(qd[1:], np.diff(q, axis=0) * RATE, atol=1e-12)


def test_initial_slave_outside_limits_is_clamped() -> None:
    proc = TeleopProcessor(TeleopConfig(), [-1e-5, 0.0, 0.05, 0.9])
    assert_allclose(proc.setpoint, [0.0, 0.0, 0.05, 0.9])


# --- clutch ----------------------------------------------------------------------------


def test_clutch_holds_the_slave_and_release_resumes_without_jump() -> None:
    proc = TeleopProcessor(fast_config(), Q0)
    run(proc, ramp(M0, np.array([0.004, 0.1, 0.2, -0.1]), 0.5, 0.5))
    held = proc.setpoint
    # Clutch in, move the master a long way (the surgeon re-centres the hand).
    m1 = M0 + np.array([0.004, 0.1, 0.2, -0.1])
    big = np.array([-0.05, -1.0, -1.0, 0.5])
    # The master settles for 3 s before release, so the filter has caught up (< 1e-10).
    clutched = run(proc, ramp(m1, big, 0.5, 3.0), clutch=True)
    assert all(o.state is TeleopState.CLUTCHED for o in clutched)
    assert_array_equal(np.array([o.q for o in clutched]), np.tile(held, (len(clutched), 1)))
    assert_array_equal(np.array([o.qd for o in clutched]), 0.0)
    assert clutched[0].message.startswith("clutched")
    # Release with the master still: the slave stays exactly where it was held.
    m2 = m1 + big
    released = run(proc, [m2] * 50)
    assert released[0].reanchored and "re-anchored" in released[0].message
    assert not released[1].reanchored
    assert_array_equal(released[0].q, held)
    assert_allclose(np.array([o.q for o in released]), np.tile(held, (50, 1)), atol=1e-10)
    # Then motion resumes incrementally from the held pose.
    delta = np.array([0.002, -0.2, 0.1, 0.05])
    out = run(proc, ramp(m2, delta, 0.5, 2.0))
    assert_allclose(out[-1].q, held + np.array([0.5, 1.0, 2.0, 1.0]) * delta, atol=1e-9)


def test_release_while_master_moves_continues_from_held_value() -> None:
    cfg = fast_config(motion_scale=(1.0, 1.0, 1.0, 1.0))
    proc = TeleopProcessor(cfg, Q0)
    proc.step(M0, clutch=False, operator_present=True)
    # 0.2 Hz master motion, amplitude 0.1 (5 mm): master speed at most 0.126 unit/s.
    t = np.arange(1, 2001) * DT
    amplitude = np.array([0.005, 0.1, 0.1, 0.1])
    wave = M0 + np.sin(2 * math.pi * 0.2 * t)[:, None] * amplitude
    run(proc, wave[:1000], clutch=False)
    held = proc.setpoint
    clutched = run(proc, wave[1000:1500], clutch=True)
    assert_array_equal(clutched[-1].q, held)
    released = run(proc, wave[1500:], clutch=False)
    # The first setpoint after release is the held value; the next ones creep on at the
    # (filtered) master speed, never a step: 0.126 unit/s is 2.5e-4 per 2 ms step.
    assert_allclose(released[0].q, held, atol=1e-12)
    steps = np.abs(np.diff(np.array([held] + [o.q for o in released]), axis=0))
    assert np.max(steps) < 2.6e-4


# --- operator presence -----------------------------------------------------------------


def test_operator_absent_holds_and_return_reanchors() -> None:
    proc = TeleopProcessor(fast_config(), Q0)
    run(proc, ramp(M0, np.array([0.002, 0.2, 0.1, 0.1]), 0.5, 0.5))
    held = proc.setpoint
    m1 = M0 + np.array([0.002, 0.2, 0.1, 0.1])
    away = run(proc, ramp(m1, np.array([0.03, 1.0, -1.0, 0.3]), 0.5, 3.0), operator_present=False)
    assert all(o.state is TeleopState.OPERATOR_ABSENT for o in away)
    assert_array_equal(np.array([o.q for o in away]), np.tile(held, (len(away), 1)))
    assert away[0].message == "operator absent: slave holds"
    m2 = m1 + np.array([0.03, 1.0, -1.0, 0.3])
    back = run(proc, [m2] * 20)
    assert back[0].state is TeleopState.FOLLOWING and back[0].reanchored
    assert_array_equal(back[0].q, held)
    assert_allclose(np.array([o.q for o in back]), np.tile(held, (20, 1)), atol=1e-10)


def test_operator_absence_overrides_clutch_and_starts_held() -> None:
    proc = TeleopProcessor(fast_config(), Q0)
    out = proc.step(M0 + 1.0, clutch=True, operator_present=False)
    assert out.state is TeleopState.OPERATOR_ABSENT
    assert_array_equal(out.q, Q0)
    out = proc.step(M0 + 1.0, clutch=True, operator_present=True)
    assert out.state is TeleopState.CLUTCHED
    assert_array_equal(out.q, Q0)


# --- limits ----------------------------------------------------------------------------


def test_velocity_limit_respected() -> None:
    limit = np.array([0.005, 0.5, 0.5, 0.5])
    proc = TeleopProcessor(TeleopConfig(rate_hz=RATE, velocity_limit=limit), Q0)
    start = proc.step(M0, clutch=False, operator_present=True).q
    # A sudden 10 mm / 1 rad master jump: even filtered it asks for far more than the limit.
    out = run(proc, [M0 + np.array([0.01, 1.0, 1.0, -0.4])] * 1500)
    q = np.array([start] + [o.q for o in out])
    per_step = np.abs(np.diff(q, axis=0))
    assert np.all(per_step <= limit * DT + 1e-15)
    assert np.all(np.abs(np.array([o.qd for o in out])) <= limit + 1e-12)
    # It does bind (the step reaches the cap), says so, and the slave still gets there.
    assert_allclose(per_step.max(axis=0), limit * DT, rtol=1e-9)
    assert any(o.velocity_limited and "velocity limited: translation" in o.message for o in out)
    assert_allclose(out[-1].q, Q0 + np.array([0.01, 1.0, 1.0, -0.4]), atol=1e-9)
    assert not out[-1].velocity_limited


def test_joint_limits_clamp_and_mapping_is_kept() -> None:
    q_start = np.array([0.030, 3.0, 4.5, 0.9])
    proc = TeleopProcessor(fast_config(motion_scale=(1.0, 1.0, 1.0, 1.0)), q_start)
    proc.step(M0, clutch=False, operator_present=True)
    over = np.array([0.02, 0.5, 0.5, 0.5])
    out = run(proc, ramp(M0, over, 0.5, 0.5))
    assert_allclose(out[-1].q, JOINT_UPPER, atol=1e-12)
    assert np.all(np.array([o.q for o in out]) <= np.array(JOINT_UPPER))
    assert out[-1].joint_limited
    assert "at joint limit: translation, rotation, deflection, gripper" in out[-1].message
    # Back off by less than the overshoot: the slave stays at the stop...
    back = np.array([-0.005, -0.1, -0.1, -0.1])
    out = run(proc, ramp(M0 + over, back, 0.5, 0.5))
    assert_allclose(out[-1].q, JOINT_UPPER, atol=1e-12)
    # ...and leaves it once the mapped pose is back inside: master at M0 + 0.005 maps to
    # q_start + 0.005 (no drift of the master-slave offset from sitting at the stop).
    out = run(proc, ramp(M0 + over + back, 0.005 - (over + back), 0.5, 2.0))
    assert_allclose(out[-1].q, q_start + 0.005, atol=1e-9)


def test_anchor_on_measured_slews_to_the_slave() -> None:
    cfg = TeleopConfig(rate_hz=RATE, anchor_on="measured")  # translation limit 0.02 m/s
    proc = TeleopProcessor(cfg, Q0)
    proc.step(M0, clutch=True, operator_present=True, slave_q=Q0)
    slave = Q0 + np.array([0.001, 0.0, 0.0, 0.0])  # the slave sagged 1 mm while clutched
    out = [proc.step(M0, clutch=False, operator_present=True, slave_q=slave) for _ in range(40)]
    # 0.02 m/s at 500 Hz is 4e-5 m per step: 25 steps to cover 1 mm, no jump.
    assert_allclose(out[0].q[0] - Q0[0], 4e-5, rtol=1e-9)
    assert_allclose(out[24].q, slave, atol=1e-12)
    assert_allclose(out[-1].q, slave, atol=1e-12)


# --- validation ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"rate_hz": float("nan")}, "rate_hz"),
        ({"motion_scale": (1.0, 1.0, 1.0)}, "motion_scale must have 4 values"),
        ({"motion_scale": (1.0, 0.0, 1.0, 1.0)}, "motion_scale must be > 0"),
        ({"velocity_limit": (0.02, -1.0, 1.0, 1.0)}, "velocity_limit"),
        ({"velocity_limit": (0.02, float("inf"), 1.0, 1.0)}, "velocity_limit must be finite"),
        (
            {"lower": (0.0, 1.0, 0.0, 0.0), "upper": (0.04, 1.0, 1.0, 1.0)},
            "lower must be < upper for rotation",
        ),
        ({"tremor_cutoff_hz": 250.0}, "tremor_cutoff_hz"),
        ({"tremor_order": 0}, "tremor_order"),
        ({"tremor_order": 2.5}, "tremor_order"),
        ({"anchor_on": "master"}, "anchor_on"),
    ],
)
def test_bad_config_is_rejected(overrides: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TeleopConfig(**overrides)


def test_config_is_frozen_and_normalised() -> None:
    cfg = TeleopConfig(motion_scale=np.array([0.2, 1.0, 1.0, 1.0]))
    assert cfg.motion_scale == (0.2, 1.0, 1.0, 1.0)
    assert hash(cfg) == hash(TeleopConfig(motion_scale=[0.2, 1.0, 1.0, 1.0]))
    with pytest.raises(AttributeError):
        cfg.rate_hz = 1.0  # type: ignore[misc]


def test_bad_step_input_leaves_state_untouched() -> None:
    proc = TeleopProcessor(TeleopConfig(), Q0)
    proc.step(M0, clutch=False, operator_present=True)
    before = proc.setpoint
    with pytest.raises(ValueError, match=r"master_q must have shape \(4,\)"):
        proc.step(M0[:3], clutch=False, operator_present=True)
    with pytest.raises(ValueError, match="master_q must be finite"):
        proc.step([0.0, math.nan, 0.0, 0.0], clutch=False, operator_present=True)
    with pytest.raises(ValueError, match="slave_q"):
        proc.step(M0, clutch=False, operator_present=True, slave_q=[0.0])
    assert_array_equal(proc.setpoint, before)
    # Same master again: only the filter's rounding (~1e-16) moves the setpoint.
    assert_allclose(proc.step(M0, clutch=False, operator_present=True).q, before, atol=1e-14)
    with pytest.raises(ValueError, match="initial_slave_q"):
        TeleopProcessor(TeleopConfig(), [0.0, 0.0])
