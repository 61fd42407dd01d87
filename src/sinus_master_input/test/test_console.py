"""The scripted console the master node and the batch engine share."""

from __future__ import annotations

import numpy as np
import pytest

from sinus_master_input.console import console_teleop, script_position, scripted_trajectory
from sinus_master_input.trajectories import MultiSine, SinusAccess


def test_scripted_trajectories_take_the_seed_and_the_time_scale() -> None:
    assert isinstance(scripted_trajectory("sinus_access"), SinusAccess)
    slow = scripted_trajectory("sinus_access", duration_scale=2.0)
    assert slow.duration == pytest.approx(2.0 * scripted_trajectory("sinus_access").duration)
    a, b = scripted_trajectory("multisine", seed=1), scripted_trajectory("multisine", seed=2)
    assert isinstance(a, MultiSine)
    assert not np.array_equal(a.sample(1.0)[0], b.sample(1.0)[0])
    scripted_trajectory("hold")  # takes neither option
    with pytest.raises(ValueError, match="unknown trajectory"):
        scripted_trajectory("circle")


def test_the_console_starts_at_the_script_and_samples_at_stamp_times() -> None:
    trajectory = scripted_trajectory("sinus_access")
    teleop = console_teleop(trajectory, 500.0)
    out = teleop.step(script_position(trajectory, 0), clutch=False, operator_present=True)
    np.testing.assert_array_equal(out.q, trajectory.sample(0.0)[0])
    t_ns = 1_234_000_000
    np.testing.assert_array_equal(
        script_position(trajectory, t_ns), trajectory.sample(t_ns * 1e-9)[0]
    )
