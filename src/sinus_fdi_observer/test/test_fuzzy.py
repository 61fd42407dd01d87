"""Tests of the Mamdani engine (sinus_fdi_observer.fuzzy) against scikit-fuzzy 0.5.0 and itself.

Agreement with skfuzzy.control (gaussmf sets, the same centres and sigmas, the same rules,
centroid, the same 201-sample output universe, clip_to_bounds):

* Inputs on an "aligned" grid: every rule strength is a membership value that each output
  set also takes at an output sample, so the points skfuzzy inserts where a clipped set
  meets its clip level are samples already and the two discretisations coincide. There
  the engines agree to rounding: asserted 1e-9 of the output range (measured ~4e-15).
* Generic inputs: skfuzzy adds those crossing points to the universe before its centroid,
  this engine keeps the fixed samples; neither is exact (both are within 3.1e-5 of the
  range of the continuous centroid at 201 samples). Asserted 5e-5 of the output range
  (measured 2.2e-5 for Table 3, 1.0e-5 for Table 4).

skfuzzy fuzzifies by linear interpolation of each set sampled on its antecedent universe,
so all test inputs are samples of that universe (or beyond it, where both engines clip),
which makes its fuzzification exact.
"""

from __future__ import annotations

import timeit
from collections.abc import Callable

import numpy as np
import pytest
from skfuzzy import control as ctrl

from sinus_fdi_observer.fuzzy import (
    TABLE3,
    TABLE3_LABELS,
    TABLE4,
    TABLE4_INPUT_LABELS,
    TABLE4_OUTPUT_LABELS,
    GaussianSets,
    MamdaniSystem,
    table3_system,
    table4_system,
)
from sinus_fdi_observer.fuzzy_reference import ANTECEDENT_SAMPLES, skfuzzy_system

ALIGNED_TOL = 1e-9  # of the output range
GENERIC_TOL = 5e-5  # of the output range

# skfuzzy 0.5.0 calls np.maximum(a, b, out) positionally, which numpy 2.4 deprecates.
pytestmark = pytest.mark.filterwarnings(
    "ignore:Passing more than 2 positional arguments:DeprecationWarning"
)


class SkfuzzyReference:
    """The same system built with skfuzzy.control."""

    def __init__(self, system: MamdaniSystem) -> None:
        self.control, self.e_universe, self.de_universe = skfuzzy_system(system)

    def evaluate(self, e: np.ndarray, de: np.ndarray) -> np.ndarray:
        sim = ctrl.ControlSystemSimulation(self.control, clip_to_bounds=True)
        sim.input["e"] = e
        sim.input["de"] = de
        sim.compute()
        return np.asarray(sim.output["out"], dtype=float)


SYSTEMS: dict[str, Callable[[], MamdaniSystem]] = {
    "table3": table3_system,
    "table4": table4_system,
}


@pytest.fixture(scope="module", params=sorted(SYSTEMS))
def pair(request: pytest.FixtureRequest) -> tuple[MamdaniSystem, SkfuzzyReference]:
    system = SYSTEMS[request.param]()
    return system, SkfuzzyReference(system)


def output_range(system: MamdaniSystem) -> float:
    return system.output_sets.high - system.output_sets.low


def test_agrees_with_skfuzzy_on_aligned_grid(
    pair: tuple[MamdaniSystem, SkfuzzyReference],
) -> None:
    # 41 x 41 over 1.2 x each universe: steps of 0.06 x the bound (0.12 of Table 3's set
    # spacing, 0.18 of Table 4's), multiples of the output sample step in set spacings.
    system, ref = pair
    e, de = np.meshgrid(
        np.linspace(-1.2, 1.2, 41) * system.error_sets.high,
        np.linspace(-1.2, 1.2, 41) * system.change_sets.high,
        indexing="ij",
    )
    ours, theirs = system.evaluate(e, de), ref.evaluate(e, de)
    assert ours.shape == (41, 41)
    np.testing.assert_allclose(ours, theirs, rtol=0.0, atol=ALIGNED_TOL * output_range(system))


def test_agrees_with_skfuzzy_on_generic_inputs(
    pair: tuple[MamdaniSystem, SkfuzzyReference],
) -> None:
    system, ref = pair
    rng = np.random.default_rng(3)
    n = 600
    e = ref.e_universe[rng.integers(0, ANTECEDENT_SAMPLES, n)]
    de = ref.de_universe[rng.integers(0, ANTECEDENT_SAMPLES, n)]
    beyond = np.array([-1.5, -1.05, 1.05, 1.5])
    e = np.concatenate(
        [e, beyond * system.error_sets.high, ref.e_universe[rng.integers(0, 401, 4)]]
    )
    de = np.concatenate(
        [de, ref.de_universe[rng.integers(0, 401, 4)], beyond * system.change_sets.high]
    )
    ours, theirs = system.evaluate(e, de), ref.evaluate(e, de)
    np.testing.assert_allclose(ours, theirs, rtol=0.0, atol=GENERIC_TOL * output_range(system))
    # ...and the difference is a discretisation one: it is not zero at generic points.
    assert np.abs(ours - theirs).max() > ALIGNED_TOL * output_range(system)


def test_table_data() -> None:
    assert len(TABLE3) == len(TABLE3_LABELS)
    assert all(len(row) == len(TABLE3_LABELS) for row in TABLE3)
    assert {x for row in TABLE3 for x in row} <= set(TABLE3_LABELS)
    assert len(TABLE4) == len(TABLE4_INPUT_LABELS)
    assert all(len(row) == len(TABLE4_INPUT_LABELS) for row in TABLE4)
    assert {x for row in TABLE4 for x in row} == set(TABLE4_OUTPUT_LABELS)
    # Table 3 is antisymmetric: rule (i, j) is the negation of rule (4-i, 4-j).
    neg = {"NB": "PB", "NS": "PS", "Z": "Z", "PS": "NS", "PB": "NB"}
    n = len(TABLE3)
    for i in range(n):
        for j in range(n):
            assert TABLE3[i][j] == neg[TABLE3[n - 1 - i][n - 1 - j]]
    # Diagonal rows as printed in the paper (first and centre rows).
    assert TABLE3[0] == ("PB", "PB", "PB", "PS", "Z")
    assert TABLE4[3] == ("PB", "PM", "PS", "PS", "PS", "PS", "PS")


def test_evenly_spaced_sets_cross_at_half() -> None:
    sets = GaussianSets.evenly(TABLE3_LABELS, -0.1, 0.1)
    np.testing.assert_allclose(sets.centers, [-0.1, -0.05, 0.0, 0.05, 0.1])
    np.testing.assert_allclose(sets.sigmas, 0.05 / (2.0 * np.sqrt(2.0 * np.log(2.0))))
    mu = sets.memberships(np.array([-0.075, 0.025]))
    assert mu.shape == (2, 5)
    np.testing.assert_allclose(mu[0, :2], 0.5)
    np.testing.assert_allclose(mu[1, 2:4], 0.5)
    np.testing.assert_allclose(sets.memberships(sets.centers).diagonal(), 1.0)
    wider = GaussianSets.evenly(TABLE3_LABELS, -0.1, 0.1, overlap=2.0)
    np.testing.assert_allclose(wider.sigmas, 2.0 * sets.sigmas)
    assert sets.index("PS") == 3


def test_memberships_clip_to_universe() -> None:
    sets = GaussianSets.evenly(TABLE4_INPUT_LABELS, -2.0, 2.0)
    np.testing.assert_array_equal(sets.memberships(5.0), sets.memberships(2.0))
    np.testing.assert_array_equal(sets.memberships(-np.inf), sets.memberships(-2.0))


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_inputs_beyond_universe_are_clipped(name: str) -> None:
    system = SYSTEMS[name]()
    e_hi, de_hi = system.error_sets.high, system.change_sets.high
    de = np.linspace(-de_hi, de_hi, 9)
    np.testing.assert_array_equal(system.evaluate(3.0 * e_hi, de), system.evaluate(e_hi, de))
    np.testing.assert_array_equal(system.evaluate(-1e9, de), system.evaluate(-e_hi, de))
    e = np.linspace(-e_hi, e_hi, 9)
    np.testing.assert_array_equal(system.evaluate(e, 1.01 * de_hi), system.evaluate(e, de_hi))


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_output_within_universe(name: str) -> None:
    system = SYSTEMS[name]()
    e, de = np.meshgrid(
        np.linspace(-2, 2, 81) * system.error_sets.high,
        np.linspace(-2, 2, 81) * system.change_sets.high,
    )
    out = system.evaluate(e, de)
    assert np.all(np.isfinite(out))
    assert np.all(out > system.output_sets.low)
    assert np.all(out < system.output_sets.high)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_vectorised_equals_elementwise(name: str) -> None:
    system = SYSTEMS[name]()
    rng = np.random.default_rng(7)
    e = rng.uniform(-1.3, 1.3, (3, 1)) * system.error_sets.high
    de = rng.uniform(-1.3, 1.3, (4,)) * system.change_sets.high
    out = system.evaluate(e, de)
    assert out.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            single = system.evaluate(float(e[i, 0]), float(de[j]))
            assert single.shape == ()
            assert single == pytest.approx(out[i, j], abs=1e-12)
    four = system.evaluate(np.array([[*e[:, 0].tolist(), 0.0]]).T, de)
    np.testing.assert_allclose(four, np.vstack([out, system.evaluate(0.0, de)]), atol=1e-12)
    assert system(0.01, 0.1) == system.evaluate(0.01, 0.1)
    assert system.firing(e, de).shape == (3, 4, len(system.error_sets), len(system.change_sets))
    assert system.activations(e, de).shape == (3, 4, len(system.output_sets))


def test_table3_odd_symmetry_and_zero() -> None:
    system = table3_system()
    e, de = np.meshgrid(np.linspace(-0.13, 0.13, 53), np.linspace(-1.3, 1.3, 53))
    np.testing.assert_allclose(system.evaluate(-e, -de), -system.evaluate(e, de), atol=1e-12)
    assert abs(float(system.evaluate(0.0, 0.0))) < 1e-12
    # Zero all along the anti-diagonal of the table (e and de cancel, rules Z).
    t = np.linspace(-1.0, 1.0, 41)
    np.testing.assert_allclose(system.evaluate(0.1 * t, -t), 0.0, atol=1e-12)


def test_table3_monotone_along_diagonal() -> None:
    t = np.linspace(-1.0, 1.0, 801)
    out = table3_system().evaluate(0.1 * t, t)
    assert out[0] > 8.0 and out[-1] < -8.0
    # Non-increasing in the middle of the table...
    middle = np.abs(t) <= 0.65
    assert np.all(np.diff(out[middle]) <= 1e-12)
    # ...but min-clipping with centroid gives a small rise near |t| = 0.72 at the default
    # width (NB clipped at ~0.5 shifts its centroid inward): bounded here at 0.25 % of
    # the output range (measured 0.035 of 20).
    rise = np.max(out - np.minimum.accumulate(out))
    assert rise < 0.05
    # With wider sets (overlap 1.2) the diagonal is monotone throughout.
    wide = table3_system(overlap=1.2).evaluate(0.1 * t, t)
    assert np.all(np.diff(wide) <= 1e-12)


def test_table3_signs() -> None:
    system = table3_system()
    # Positive error and change of error push the correction negative (rows PS/PB: N*).
    assert float(system.evaluate(0.05, 0.5)) < -5.0
    assert float(system.evaluate(-0.05, -0.5)) > 5.0


def test_table4_shape_of_gain_scale() -> None:
    system = table4_system()
    e_big, de_big = -0.1, -2.0
    # Rule (NB, NB) -> PB, (Z, Z) -> PS, (Z, PB) -> PS.
    assert float(system.evaluate(e_big, de_big)) > 1.5
    assert float(system.evaluate(0.0, 0.0)) < 0.6
    # Along e = 0 the table goes PB PM PS PS PS PS PS: decreasing over the set centres.
    centres = system.evaluate(0.0, system.change_sets.centers)
    assert np.all(np.diff(centres[:3]) < -0.4)
    assert np.all(centres[3:] <= centres[2] + 1e-9)
    # Where only PS fires (e = 0, de >= 0) the output is not constant: PS sits at the
    # universe's end, and clipping it lower (between set centres, strength ~0.5) widens
    # its flat top and moves the centroid inward. The band is a property of Mamdani
    # min-clipping with centroid (skfuzzy agrees above), measured [0.422, 0.620].
    t = np.linspace(0.0, 2.0, 401)
    only_ps = system.evaluate(0.0, t)
    assert only_ps.min() > 0.42 and only_ps.max() < 0.621
    # As printed, rows PS..PB repeat rows NB..NS, so e = PS behaves like e = NB where
    # their neighbouring rows agree too (de >= 0: all PS).
    np.testing.assert_allclose(
        system.evaluate(0.1 / 3, t), system.evaluate(-0.1, t), rtol=0.0, atol=1e-12
    )


def test_no_rule_fires_gives_midpoint() -> None:
    narrow = GaussianSets(["A", "B"], [0.0, 1.0], [1e-3, 1e-3])
    out_sets = GaussianSets(["L", "H"], [2.0, 4.0], [0.5, 0.5])
    system = MamdaniSystem(narrow, narrow, out_sets, [["L", "H"], ["H", "L"]])
    # exp(-0.25 / 2e-6) underflows to 0: nothing fires.
    assert float(system.evaluate(0.5, 0.5)) == 3.0
    # Away from that, rule (A, A) -> L and rule (A, B) -> H fire.
    assert float(system.evaluate(0.0, 0.0)) < 3.0
    assert float(system.evaluate(0.0, 1.0)) > 3.0
    assert np.isnan(system.evaluate(np.nan, 0.0))


def test_construction_errors() -> None:
    sets = GaussianSets.evenly(TABLE3_LABELS, -1.0, 1.0)
    with pytest.raises(ValueError, match="table must be 5 x 5"):
        MamdaniSystem(sets, sets, sets, TABLE3[:4])
    with pytest.raises(ValueError, match="unknown label"):
        MamdaniSystem(sets, sets, sets, [["Q"] * 5] * 5)
    with pytest.raises(ValueError, match="resolution"):
        MamdaniSystem(sets, sets, sets, TABLE3, resolution=1)
    with pytest.raises(ValueError, match="unique"):
        GaussianSets(["A", "A"], [0.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="positive"):
        GaussianSets(["A", "B"], [0.0, 1.0], [1.0, 0.0])
    with pytest.raises(ValueError, match="need 2 centers"):
        GaussianSets(["A", "B"], [0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="low < high"):
        GaussianSets(["A"], [0.0], [1.0])


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_evaluate_is_fast_for_four_joints(name: str) -> None:
    system = SYSTEMS[name]()
    e = np.array([0.01, -0.03, 0.05, 0.2])
    de = np.array([0.1, 0.5, -0.3, -1.5])
    number = 200
    best = min(timeit.repeat(lambda: system.evaluate(e, de), number=number, repeat=10)) / number
    # Documented ~30 us; the bound leaves room for a loaded test machine.
    assert best < 250e-6
