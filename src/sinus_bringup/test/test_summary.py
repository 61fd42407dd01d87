from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from sinus_bringup.analysis.summary import error_stats_mm, lost_messages, paired


def test_error_stats_in_millimetres() -> None:
    stats = error_stats_mm(np.array([0.001, 0.002, 0.003, 0.002]))
    assert_allclose(
        [stats["min"], stats["mean"], stats["max"], stats["rms"]],
        [1.0, 2.0, 3.0, np.sqrt((1 + 4 + 9 + 4) / 4)],
    )


def test_error_stats_of_nothing_is_nan() -> None:
    assert np.isnan(error_stats_mm(np.zeros(0))["mean"])


def test_pairs_equal_stamps_in_lockstep() -> None:
    actual = {10: np.array([1.0]), 20: np.array([2.0]), 30: np.array([3.0])}
    wanted = {10: np.array([1.5]), 20: np.array([2.5]), 30: np.array([3.5])}
    a, w = paired(actual, wanted)
    assert_allclose(a[:, 0], [1, 2, 3])
    assert_allclose(w[:, 0], [1.5, 2.5, 3.5])


def test_pairs_with_the_setpoint_in_force_in_real_time() -> None:
    actual = {5: np.array([0.0]), 12: np.array([1.0]), 27: np.array([2.0])}
    wanted = {10: np.array([10.0]), 20: np.array([20.0])}
    a, w = paired(actual, wanted)
    # the sample at 5 predates every setpoint and is left out
    assert_allclose(a[:, 0], [1.0, 2.0])
    assert_allclose(w[:, 0], [10.0, 20.0])


@pytest.mark.parametrize(
    ("published", "recorded", "expected"),
    [
        ({"/a": 10, "/b": 5}, {"/a": 10, "/b": 5}, {"/a": 0, "/b": 0}),
        ({"/a": 10, "/b": 5}, {"/a": 7}, {"/a": 3, "/b": 5}),
        ({"/a": 3}, {"/a": 4}, {"/a": 0}),
    ],
)
def test_lost_is_published_minus_recorded(
    published: dict[str, int], recorded: dict[str, int], expected: dict[str, int]
) -> None:
    assert lost_messages(published, recorded) == expected
