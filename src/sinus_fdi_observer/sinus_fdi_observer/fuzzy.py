"""Two-input Mamdani fuzzy inference with Gaussian sets (paper eqs. 14-16 and 35-36).

One engine serves both fuzzy systems of the paper:

* the fuzzy ARX-Laguerre corrector f_fuzzy (section 2.2, eqs. 14-16, Table 3): estimation
  error e in [-0.1, 0.1], change of error de in [-1, 1], five Gaussian sets NB NS Z PS PB
  on each input and on the output universe [-10, 10];
* the online gain scale alpha_online of the adaptive controller (section 3.3, eqs. 35-36,
  Table 4): seven sets NB NM NS Z PS PM PB on e in [-0.1, 0.1] and on de in [-2, 2], three
  sets PS PM PB on the output universe [0.1, 2].

Inference, for inputs e and de of any broadcastable shapes (one numpy computation, no
Python loop over elements):

1. Clipping: each input is clipped to its universe first, so a value beyond the universe
   is treated as the universe's end value (the same as skfuzzy's ``clip_to_bounds``).
2. Fuzzification: Gaussian memberships mu(x) = exp(-(x - c)^2 / (2 sigma^2)).
3. Rule strength (AND): w_ij = min(mu_e_i, mu_de_j); the rule table says which output set
   rule (i, j) implies.
4. Implication = min (clipping) of each output set at its strength, aggregation = max over
   the rules; the strength of an output set is the max of its rules' strengths.
5. Centroid defuzzification over the output universe sampled at `resolution` evenly spaced
   points, ends included (default 201: a step of 0.1 on Table 3's [-10, 10]). The centroid
   is the exact centroid of the piecewise-linear curve through the samples (trapezoidal
   areas, the same rule as skfuzzy.defuzz's centroid), so it is one dot product of the
   aggregated samples with fixed weights.
6. If no rule fires at all (a zero aggregated area, which Gaussians cannot give unless they
   underflow), the result is the midpoint of the output universe. NaN inputs give NaN.

Set widths: `GaussianSets.evenly` puts n centres evenly over [low, high], ends included,
spacing s = (high - low) / (n - 1), and sigma = overlap * s / (2 sqrt(2 ln 2)): with
overlap = 1 the full width at half maximum equals the spacing, so neighbouring sets cross
at membership 0.5. The paper gives only "Gaussian" and the universes, not the widths.

Speed: `MamdaniSystem.evaluate` is compiled (`kernels.mamdani_evaluate`): a (4,)
input (four joints, one control step) takes ~6.5 us, a scalar ~4.7 us (load 4 on the
2-core development VM; as numpy it was 22 and 17-18 us idle). scikit-fuzzy takes ~10,000
times as long for the same numbers (`python -m sinus_bringup.benchmark perf`). The numpy
form stays as `evaluate_reference` (and `memberships` ... `aggregated`).

Known behaviour of min-clipping + centroid with these sets (not engine errors: skfuzzy
gives the same numbers, see test_fuzzy.py):

* Table 3 along the diagonal e = 0.1 t, de = t is non-increasing for |t| <= 0.65 but
  rises by up to 0.035 (0.2 % of the range) near |t| = 0.72, where NB/PB is clipped at
  ~0.5 and its centroid moves inward; with overlap 1.2 (tested) it is monotone throughout.
* An output set at the end of its universe (Table 4's PS at 0.1, PB at 2) clipped lower
  has a wider flat top and a centroid further inward, so where only PS fires the output
  still ripples: alpha_online in [0.42, 0.62] along e = 0, de >= 0.

numpy, with the evaluation compiled (`kernels`); no rclpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sinus_fdi_observer.kernels import mamdani_evaluate

FloatArray = NDArray[np.float64]
RuleTable = Sequence[Sequence[str]]

#: sigma of a Gaussian whose full width at half maximum is 1.
_FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))

# --- Table 3 (section 2.2): fuzzy ARX-Laguerre corrector f_fuzzy --------------------------

TABLE3_LABELS: tuple[str, ...] = ("NB", "NS", "Z", "PS", "PB")
TABLE3_ERROR_UNIVERSE: tuple[float, float] = (-0.1, 0.1)
TABLE3_CHANGE_UNIVERSE: tuple[float, float] = (-1.0, 1.0)
TABLE3_OUTPUT_UNIVERSE: tuple[float, float] = (-10.0, 10.0)

#: Table 3 exactly as printed: rows are the error set (NB..PB), columns the change-of-error
#: set (NB..PB), entries the output set of f_fuzzy.
TABLE3: tuple[tuple[str, ...], ...] = (
    ("PB", "PB", "PB", "PS", "Z"),  # e = NB
    ("PB", "PB", "PS", "Z", "NS"),  # e = NS
    ("PB", "PS", "Z", "NS", "NB"),  # e = Z
    ("PS", "Z", "NS", "NB", "NB"),  # e = PS
    ("Z", "NS", "NB", "NB", "NB"),  # e = PB
)

# --- Table 4 (section 3.3): online scale alpha_online of the controller gains -------------

TABLE4_INPUT_LABELS: tuple[str, ...] = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")
TABLE4_OUTPUT_LABELS: tuple[str, ...] = ("PS", "PM", "PB")
TABLE4_ERROR_UNIVERSE: tuple[float, float] = (-0.1, 0.1)
TABLE4_CHANGE_UNIVERSE: tuple[float, float] = (-2.0, 2.0)
TABLE4_OUTPUT_UNIVERSE: tuple[float, float] = (0.1, 2.0)

#: Table 4 exactly as printed in the paper's text (it is complete and legible, 7 x 7, all
#: labels valid, so nothing is reconstructed): rows are the error set (NB..PB), columns
#: the change-of-error set (NB..PB), entries the set of alpha_online (PS, PM, PB).
#: Note, as printed: the rows for e = PS, PM, PB repeat those for e = NB, NM, NS verbatim,
#: so the table is not symmetric in e (a symmetric table would mirror rows NB..NS); it is
#: kept as the paper prints it.
TABLE4: tuple[tuple[str, ...], ...] = (
    ("PB", "PB", "PB", "PB", "PM", "PS", "PS"),  # e = NB
    ("PB", "PB", "PB", "PM", "PS", "PS", "PS"),  # e = NM
    ("PB", "PB", "PM", "PS", "PS", "PS", "PS"),  # e = NS
    ("PB", "PM", "PS", "PS", "PS", "PS", "PS"),  # e = Z
    ("PB", "PB", "PB", "PB", "PM", "PS", "PS"),  # e = PS
    ("PB", "PB", "PB", "PM", "PS", "PS", "PS"),  # e = PM
    ("PB", "PB", "PM", "PS", "PS", "PS", "PS"),  # e = PB
)

DEFAULT_RESOLUTION = 201


class GaussianSets:
    """Named Gaussian fuzzy sets on one universe [low, high].

    `centers` and `sigmas` give each set's mean and standard deviation (sigma > 0).
    `universe` defaults to (min(centers), max(centers)). Inputs are clipped to the universe
    before their memberships are computed.
    """

    def __init__(
        self,
        labels: Sequence[str],
        centers: ArrayLike,
        sigmas: ArrayLike,
        universe: tuple[float, float] | None = None,
    ) -> None:
        self.labels: tuple[str, ...] = tuple(labels)
        self.centers: FloatArray = np.array(centers, dtype=np.float64).reshape(-1)
        self.sigmas: FloatArray = np.array(sigmas, dtype=np.float64).reshape(-1)
        n = len(self.labels)
        if n == 0 or len(set(self.labels)) != n:
            raise ValueError(f"fuzzy sets: labels must be unique and non-empty: {self.labels}")
        if self.centers.shape != (n,) or self.sigmas.shape != (n,):
            raise ValueError(
                f"fuzzy sets: need {n} centers and {n} sigmas, got "
                f"{self.centers.shape} and {self.sigmas.shape}"
            )
        if not (np.all(np.isfinite(self.centers)) and np.all(np.isfinite(self.sigmas))):
            raise ValueError("fuzzy sets: centers and sigmas must be finite")
        if np.any(self.sigmas <= 0.0):
            raise ValueError(f"fuzzy sets: sigmas must be positive, got {self.sigmas}")
        if universe is None:
            universe = (float(self.centers.min()), float(self.centers.max()))
        low, high = float(universe[0]), float(universe[1])
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"fuzzy sets: universe must be finite with low < high: {universe}")
        self.low: float = low
        self.high: float = high
        self.centers.setflags(write=False)
        self.sigmas.setflags(write=False)
        self._inv_two_var: FloatArray = 1.0 / (2.0 * self.sigmas**2)

    @classmethod
    def evenly(
        cls, labels: Sequence[str], low: float, high: float, overlap: float = 1.0
    ) -> GaussianSets:
        """Sets with centres evenly over [low, high], ends included.

        sigma = overlap * spacing / (2 sqrt(2 ln 2)); overlap = 1 makes neighbours cross
        at membership 0.5. A single set sits at the midpoint with a FWHM of the universe.
        """
        n = len(labels)
        if n == 0:
            raise ValueError("fuzzy sets: need at least one label")
        if not overlap > 0.0:
            raise ValueError(f"fuzzy sets: overlap must be positive, got {overlap}")
        if n == 1:
            centers = np.array([0.5 * (low + high)])
            spacing = high - low
        else:
            centers = np.linspace(low, high, n)
            spacing = (high - low) / (n - 1)
        sigma = overlap * spacing * _FWHM_TO_SIGMA
        return cls(labels, centers, np.full(n, sigma), (low, high))

    def __len__(self) -> int:
        return len(self.labels)

    def __repr__(self) -> str:
        return (
            f"GaussianSets(labels={self.labels}, centers={self.centers.tolist()}, "
            f"sigmas={self.sigmas.tolist()}, universe=({self.low}, {self.high}))"
        )

    def index(self, label: str) -> int:
        """Position of the set `label`."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise ValueError(f"fuzzy sets: unknown label {label!r}, have {self.labels}") from None

    def clip(self, x: ArrayLike) -> FloatArray:
        """`x` clipped to the universe (NaN stays NaN)."""
        # np.clip's value for every input, without its wrapper's cost (it was a fifth of
        # an evaluation of the four joints).
        out: FloatArray = np.minimum(
            np.maximum(np.asarray(x, dtype=np.float64), self.low), self.high
        )
        return out

    def memberships(self, x: ArrayLike) -> FloatArray:
        """Memberships of `x` (clipped to the universe first), shape x.shape + (n_sets,)."""
        d = self.clip(x)[..., np.newaxis] - self.centers
        out: FloatArray = np.exp(-(d * d) * self._inv_two_var)
        return out


#: max over an axis as the ufunc reduction (ndarray.max's value, without its wrapper).
_max = np.maximum.reduce


def _centroid_weights(y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weights (w_area, w_moment) with area = mu @ w_area and moment = mu @ w_moment.

    Exact integrals of the piecewise-linear curve through (y_k, mu_k): a segment of width h
    adds h/2 to the area weight of both ends and h/6 (2 y_a + y_b), h/6 (y_a + 2 y_b) to
    the moment weights of its ends a and b.
    """
    h = np.diff(y)
    w_area = np.zeros_like(y)
    w_area[:-1] += 0.5 * h
    w_area[1:] += 0.5 * h
    w_moment = np.zeros_like(y)
    w_moment[:-1] += h / 6.0 * (2.0 * y[:-1] + y[1:])
    w_moment[1:] += h / 6.0 * (y[:-1] + 2.0 * y[1:])
    return w_area, w_moment


class MamdaniSystem:
    """Two-input, one-output Mamdani system: min AND, min implication, max aggregation, centroid.

    `rules[i][j]` is the label of the output set implied by error set i and change set j
    (a table as the paper prints it, rows = error sets). `resolution` is the number of
    evenly spaced samples of the output universe (ends included) for the centroid.
    """

    def __init__(
        self,
        error_sets: GaussianSets,
        change_sets: GaussianSets,
        output_sets: GaussianSets,
        rules: RuleTable,
        resolution: int = DEFAULT_RESOLUTION,
    ) -> None:
        n_e, n_de, n_out = len(error_sets), len(change_sets), len(output_sets)
        rows = [tuple(row) for row in rules]
        if len(rows) != n_e or any(len(row) != n_de for row in rows):
            raise ValueError(
                f"fuzzy rules: table must be {n_e} x {n_de} (error sets x change sets), "
                f"got {len(rows)} rows of lengths {[len(r) for r in rows]}"
            )
        if int(resolution) != resolution or resolution < 2:
            raise ValueError(f"fuzzy rules: resolution must be an integer >= 2: {resolution}")
        self.error_sets = error_sets
        self.change_sets = change_sets
        self.output_sets = output_sets
        self.rules: tuple[tuple[str, ...], ...] = tuple(rows)
        #: Output set index of each rule, shape (n_e, n_de).
        self.rule_outputs: NDArray[np.intp] = np.array(
            [[output_sets.index(label) for label in row] for row in rows], dtype=np.intp
        )
        # consequent_mask[k, r]: rule r (flattened i * n_de + j) implies output set k.
        self._consequent_mask = self.rule_outputs.reshape(1, -1) == np.arange(n_out).reshape(-1, 1)
        self.output_universe: FloatArray = np.linspace(
            output_sets.low, output_sets.high, int(resolution)
        )
        self.output_universe.setflags(write=False)
        #: Output set memberships on the output universe, shape (n_out, resolution).
        self._output_mf = output_sets.memberships(self.output_universe).T.copy()
        self._w_area, self._w_moment = _centroid_weights(self.output_universe)
        self.midpoint = 0.5 * (output_sets.low + output_sets.high)
        # Both inputs fuzzified in one pass when they have as many sets (Tables 3 and 4):
        # per input (axis -2) its universe's ends, its centres and -1 / (2 sigma^2).
        self._paired: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        if n_e == n_de:
            self._paired = (
                np.array([error_sets.low, change_sets.low]),
                np.array([error_sets.high, change_sets.high]),
                np.stack([error_sets.centers, change_sets.centers]),
                -np.stack([error_sets._inv_two_var, change_sets._inv_two_var]),
            )
        # What `kernels.mamdani_evaluate` takes, contiguous and ready.
        self._kernel_args = (
            np.array([error_sets.low, error_sets.high]),
            np.ascontiguousarray(error_sets.centers),
            np.ascontiguousarray(-error_sets._inv_two_var),
            np.array([change_sets.low, change_sets.high]),
            np.ascontiguousarray(change_sets.centers),
            np.ascontiguousarray(-change_sets._inv_two_var),
            np.ascontiguousarray(self.rule_outputs),
            np.ascontiguousarray(self._output_mf),
            np.ascontiguousarray(self._w_area),
            np.ascontiguousarray(self._w_moment),
            float(self.midpoint),
        )

    def memberships(self, e: ArrayLike, de: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(mu_e, mu_de): the memberships of `e` and `de` in their sets (clipped first).

        Exactly `error_sets.memberships(e)` and `change_sets.memberships(de)`; for inputs
        of one shape and tables with as many sets per input, computed as one array.
        """
        ev = np.asarray(e, dtype=np.float64)
        dev = np.asarray(de, dtype=np.float64)
        if self._paired is None or ev.shape != dev.shape:
            return self.error_sets.memberships(ev), self.change_sets.memberships(dev)
        low, high, centers, neg_inv_two_var = self._paired
        x = np.empty((*ev.shape, 2))
        x[..., 0] = ev
        x[..., 1] = dev
        d = np.minimum(np.maximum(x, low), high)[..., np.newaxis] - centers
        # (d d) (-1 / 2 sigma^2) is -(d d) / (2 sigma^2) to the bit (IEEE signs are exact).
        mu = np.exp((d * d) * neg_inv_two_var)
        return mu[..., 0, :], mu[..., 1, :]

    def firing(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """Rule strengths min(mu_e_i, mu_de_j), shape broadcast(e, de).shape + (n_e, n_de)."""
        mu_e, mu_de = self.memberships(e, de)
        out: FloatArray = np.minimum(mu_e[..., :, np.newaxis], mu_de[..., np.newaxis, :])
        return out

    def activations(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """Strength of each output set (max over its rules), shape (..., n_out)."""
        w = self.firing(e, de)
        flat = w.reshape(*w.shape[:-2], 1, -1)
        out: FloatArray = _max(np.where(self._consequent_mask, flat, 0.0), axis=-1)
        return out

    def aggregated(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """Aggregated output membership on `output_universe`, shape (..., resolution)."""
        cut = self.activations(e, de)
        out: FloatArray = _max(np.minimum(cut[..., :, np.newaxis], self._output_mf), axis=-2)
        return out

    def evaluate(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """Crisp output for error `e` and change of error `de` (broadcast shapes).

        Returns an array of shape broadcast(e, de).shape (0-d for two scalars). Compiled
        (`kernels.mamdani_evaluate`): the steps of `aggregated`, then the centroid (the
        midpoint where no rule fired; NaN for a NaN input).
        """
        ev = np.asarray(e, dtype=np.float64)
        dev = np.asarray(de, dtype=np.float64)
        if ev.shape != dev.shape:
            ev, dev = np.broadcast_arrays(ev, dev)
        out: FloatArray = np.empty(ev.shape)
        mamdani_evaluate(np.ravel(ev), np.ravel(dev), *self._kernel_args, out.reshape(-1))
        return out

    def evaluate_reference(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """`evaluate` as numpy arrays (`aggregated`, then the centroid as two products):
        the kernel's reference in the tests, equal to it within rounding."""
        agg = self.aggregated(e, de)
        area = agg @ self._w_area
        moment = agg @ self._w_moment
        empty = area == 0.0  # no rule fired; NaN inputs fall through and give NaN
        out: FloatArray = np.where(empty, self.midpoint, moment / np.where(empty, 1.0, area))
        return out

    __call__ = evaluate


def _evenly_system(
    universes: tuple[tuple[Sequence[str], tuple[float, float]], ...],
    rules: RuleTable,
    overlap: float,
    resolution: int,
) -> MamdaniSystem:
    """A system whose error, change and output sets are `GaussianSets.evenly` over their
    (labels, universe), in that order."""
    error, change, output = (
        GaussianSets.evenly(labels, *universe, overlap=overlap) for labels, universe in universes
    )
    return MamdaniSystem(error, change, output, rules, resolution)


def table3_system(overlap: float = 1.0, resolution: int = DEFAULT_RESOLUTION) -> MamdaniSystem:
    """The fuzzy ARX-Laguerre corrector f_fuzzy(e, de) of section 2.2 (Table 3)."""
    universes = (
        (TABLE3_LABELS, TABLE3_ERROR_UNIVERSE),
        (TABLE3_LABELS, TABLE3_CHANGE_UNIVERSE),
        (TABLE3_LABELS, TABLE3_OUTPUT_UNIVERSE),
    )
    return _evenly_system(universes, TABLE3, overlap, resolution)


def table4_system(overlap: float = 1.0, resolution: int = DEFAULT_RESOLUTION) -> MamdaniSystem:
    """The online gain scale alpha_online(e, de) in [0.1, 2] of section 3.3 (Table 4)."""
    universes = (
        (TABLE4_INPUT_LABELS, TABLE4_ERROR_UNIVERSE),
        (TABLE4_INPUT_LABELS, TABLE4_CHANGE_UNIVERSE),
        (TABLE4_OUTPUT_LABELS, TABLE4_OUTPUT_UNIVERSE),
    )
    return _evenly_system(universes, TABLE4, overlap, resolution)
