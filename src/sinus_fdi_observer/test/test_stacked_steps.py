"""The residual bank's stacked computations give exactly what separate ones give.

`observers.step_together` steps O_u and O_tau as one stack and `diagnosis.ThresholdBank`
adapts the four channels' thresholds as one; both exist for speed only, so every number
must be the one the separate computations give, to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from sinus_fdi_observer.diagnosis import SlidingThreshold, ThresholdBank, ThresholdShape
from sinus_fdi_observer.model import load_model
from sinus_fdi_observer.pipeline import build_core
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.slave import default_plant_file

STEPS = 400
DT_NS = 2_000_000


@pytest.fixture(scope="module")
def inputs() -> list[tuple[np.ndarray, ...]]:
    """Measurements and commands of a slow sweep with noise, a torque-side fault from
    step 100 and an encoder bias on the deflection from step 250 (so the encoder path,
    the held offset and the rewind all run)."""
    rng = np.random.default_rng(11)
    out = []
    for k in range(STEPS):
        t = k * 0.002
        y = np.array([0.002 + 0.004 * t, 0.2 * t, 0.05 + 0.3 * t, 0.9 - 0.1 * t])
        y = y + rng.normal(0.0, [2e-6, 2e-4, 2e-4, 2e-4])
        u = np.array([1e-3, 2e-5, 3e-5, -1e-5]) + rng.normal(0.0, 1e-5, 4)
        tau = u + rng.normal(0.0, [1e-4, 1e-5, 1e-5, 1e-5])
        if k >= 100:
            tau = tau + np.array([0.0, 0.0, 1.2e-3, 0.0])
        if k >= 250:
            y = y + np.array([0.0, 0.0, 0.04, 0.0])
        out.append((y, y * 0.0, tau, u))
    return out


@pytest.mark.parametrize("observer", ["flo", "rflo", "ts_rflo"])
def test_bank_of_two_observers_steps_as_two_separate_ones(
    observer: str, inputs: list[tuple[np.ndarray, ...]]
) -> None:
    nominal = load_plant_params(default_plant_file())
    identified = load_model()
    together = build_core(observer, default_settings_path(), None, nominal, identified=identified)
    apart = build_core(observer, default_settings_path(), None, nominal, identified=identified)
    assert together._together
    apart._together = False  # each observer's own step
    levels = set()
    for k, (y, v, tau, u) in enumerate(inputs):
        a = together.step(k * DT_NS, y, v, tau, u)
        b = apart.step(k * DT_NS, y, v, tau, u)
        for name in (
            "residual_position",
            "residual_sensor",
            "residual_torque",
            "threshold_position",
            "threshold_sensor",
            "threshold_torque",
            "threshold_fault",
            "position",
            "velocity",
            "actuator_fault",
            "sensor_fault_estimate",
            "encoder_fault",
            "torque_sensor_fault",
            "flags",
        ):
            assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at {k}")
        assert a.verdicts == b.verdicts
        levels |= {vd.level for vd in a.verdicts}
    for obs_a, obs_b in ((together.obs_u, apart.obs_u), (together.obs_tau, apart.obs_tau)):
        assert_array_equal(obs_a.x, obs_b.x)
        assert_array_equal(obs_a.sensor_offset, obs_b.sensor_offset)
    assert levels >= {0, 1}  # the faults were seen: the decision paths ran too


def test_threshold_bank_adapts_each_row_as_a_threshold_of_its_own() -> None:
    rng = np.random.default_rng(5)
    shape, dt = ThresholdShape(), 0.002
    minimums = [rng.uniform(0.5, 2.0, 4) for _ in range(3)]
    bank = ThresholdBank(minimums, dt, shape)
    rows = [SlidingThreshold(m, dt, shape, bank=bank, row=i) for i, m in enumerate(minimums)]
    alone = [SlidingThreshold(m, dt, shape) for m in minimums]
    for k in range(300):
        magnitude = rng.uniform(0.0, 3.0, (3, 4))
        frozen = np.array([k > 200, False, k > 100, False])
        bank.adapt(magnitude, frozen)
        for th, m in zip(alone, magnitude, strict=True):
            th.adapt(m, frozen)
        for mine, theirs in zip(rows, alone, strict=True):
            assert_array_equal(mine.value, theirs.value)
            assert_array_equal(mine.env, theirs.env)
    # a row's minimum set from outside (calibration does) is the bank's
    rows[1].minimum = np.full(4, 7.0)
    assert_array_equal(bank.minimum[1], np.full(4, 7.0))
    assert_array_equal(bank.value[1], rows[1].value)
