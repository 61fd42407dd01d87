"""System identification of the slave (paper section 2.2, eqs. 6-16): the pure core.

Data. A run gives, per 2 ms step k, the measured joint positions y(k) (encoder, with
noise) and the four motor torque commands u(k) the controller answered them with; u(k)
acts during k -> k+1, so y(k+1) depends on y(k), y(k-1), ... and u(k), u(k-1), ...
(`Segment`: contiguous samples). Each segment is split in time: its first `skip` samples
are dropped (the start-up transient from the plant's rest pose), the next `warmup`
samples only fill the regressors, then the first (1 - validation_fraction) of the rest
trains and the last validation_fraction is held out (`SplitSegment`).

Models (per joint j, output y_j, inputs the four torques, `model.py` for the forms):

1. ARX, eqs. 6-10: least squares (eq. 10) on the regressors y_j(k-i), u_m(k-i)
   (`arx_regressors`), with a constant. Orders (na, nb), the same for all joints, are
   chosen on the validation data (`select_arx_orders`) unless given.
2. ARX-Laguerre, eqs. 12-13, Fig. 7: least squares on Laguerre filter banks of y_j (pole
   zeta_a) and of u_m (pole zeta_b) (`laguerre_bank`); the Fourier coefficients are the
   least-squares solution for given poles, and the poles of each joint minimise the
   validation criterion (`optimise_poles`: a coarse grid, then bounded L-BFGS-B from the
   best grid point, poles in [pole_min, pole_max] inside (0, 1)).
3. Fuzzy ARX-Laguerre, eqs. 14-16, Table 3: ``alpha_F f_fuzzy(e, de)`` added to the
   ARX-Laguerre one-step prediction (`fit_fuzzy`). The input scalings come from a grid
   (multiples of the training residual's spread mapped to the universe edges), alpha_F
   by least squares on the training data for each, then the recursion (the corrector sees
   its own corrected error) picks the best on the training data. A joint whose held-out
   fit (either measure) gets worse keeps alpha_F = 0, and the report says so.

Least squares is done on centred regressors, each column scaled by its RMS (torques are
milli-N*m, positions metres or radians), and the scaling folded back into the stored
coefficients (`least_squares`).

Validation measures (held-out rows; `fit_measures`):
``nrmse_1 = RMS(y(k+1) - yhat(k+1|k)) / RMS(y(k+1) - y(k))`` and
``nrmse_h = RMS(y(k+H) - yhat(k+H|k)) / RMS(y(k+H) - y(k))``, the model run on its own
predictions for H steps from the measured state. The selection criterion for orders and
poles is the mean of their squares over the held-out rows (`Fit.criterion`).

Pure numpy / scipy; no rclpy.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, signal
from scipy.interpolate import RegularGridInterpolator

from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_fdi_observer.fuzzy import (
    TABLE3_CHANGE_UNIVERSE,
    TABLE3_ERROR_UNIVERSE,
    MamdaniSystem,
    table3_system,
)
from sinus_fdi_observer.model import (
    DEFAULT_HORIZON,
    MODEL_KINDS,
    NRMSE_DEFINITION,
    ArxParams,
    FuzzyCorrector,
    IdentifiedModel,
    LaguerreParams,
    StateSpaceModel,
    joint_dict,
    laguerre_joint_matrices,
    predict_ahead_states,
)

FloatArray = NDArray[np.float64]
Progress = Callable[[str], None]


class IdentificationError(ValueError):
    """The data cannot identify a model (too few samples, degenerate signals)."""


# --- data ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Segment:
    """Contiguous samples, one step apart: y (T, 4) positions, u (T, 4) torque commands."""

    y: FloatArray
    u: FloatArray
    source: str = ""

    def __post_init__(self) -> None:
        y = np.asarray(self.y, dtype=np.float64)
        u = np.asarray(self.u, dtype=np.float64)
        if y.ndim != 2 or y.shape[1] != N_JOINTS or u.shape != y.shape:
            raise ValueError(f"segment: need y and u of shape (T, 4), got {y.shape}, {u.shape}")
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
            raise IdentificationError(f"{self.source or 'segment'}: non-finite samples")
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "u", u)

    def __len__(self) -> int:
        return int(self.y.shape[0])


def segments_from_streams(
    state_stamps: ArrayLike,
    positions: ArrayLike,
    command_stamps: ArrayLike,
    commands: ArrayLike,
    dt_ns: int,
    source: str = "",
    min_length: int = 2,
) -> list[Segment]:
    """Pair states and commands by stamp and cut the pairs where a step is missing.

    state_stamps (Ns,), positions (Ns, 4), command_stamps (Nc,), commands (Nc, 4): the
    measured positions y(k) and the torque commands u(k) stamped k (integer ns). Stamps
    present in both streams are kept; a gap (two kept stamps more than dt_ns apart) starts
    a new segment. Segments shorter than `min_length` are dropped.
    """
    ts = np.asarray(state_stamps, dtype=np.int64)
    tc = np.asarray(command_stamps, dtype=np.int64)
    ys = np.asarray(positions, dtype=np.float64).reshape(-1, N_JOINTS)
    uc = np.asarray(commands, dtype=np.float64).reshape(-1, N_JOINTS)
    # The last sample of a stamp wins (a republished sample replaces the earlier one).
    y_of = {int(t): i for i, t in enumerate(ts)}
    u_of = {int(t): i for i, t in enumerate(tc)}
    common = np.array(sorted(set(y_of) & set(u_of)), dtype=np.int64)
    if common.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(common) != dt_ns) + 1
    out = []
    for part in np.split(common, breaks):
        if part.size < min_length:
            continue
        y = ys[[y_of[int(t)] for t in part]]
        u = uc[[u_of[int(t)] for t in part]]
        out.append(Segment(y, u, source))
    return out


@dataclass(frozen=True, eq=False)
class SplitSegment:
    """A segment and its rows: scored from `start`, training [start, split), validation
    [split, T). Rows are target indices k (y[k] predicted from data up to k-1)."""

    segment: Segment
    start: int
    split: int

    @property
    def y(self) -> FloatArray:
        return self.segment.y

    @property
    def u(self) -> FloatArray:
        return self.segment.u

    def train_rows(self) -> slice:
        return slice(self.start, self.split)

    def val_rows(self) -> slice:
        return slice(self.split, len(self.segment))


def split_segments(
    segments: Sequence[Segment],
    validation_fraction: float,
    skip: int,
    warmup: int,
) -> list[SplitSegment]:
    """Each segment without its first `skip` samples, `warmup` more unscored, the rest
    split in time: the last `validation_fraction` held out (0 = all training)."""
    if not 0.0 <= validation_fraction < 1.0:
        raise ValueError(f"validation fraction must lie in [0, 1), got {validation_fraction}")
    out = []
    for seg in segments:
        if len(seg) <= skip + warmup + 1:
            continue
        cut = Segment(seg.y[skip:], seg.u[skip:], seg.source)
        scored = len(cut) - warmup
        split = warmup + round(scored * (1.0 - validation_fraction))
        out.append(SplitSegment(cut, warmup, split))
    return out


def evaluation_segments(segments: Sequence[Segment], skip: int, warmup: int) -> list[SplitSegment]:
    """Segments scored whole (after skip and warm-up): every scored row is 'validation'."""
    out = []
    for seg in segments:
        if len(seg) <= skip + warmup + 1:
            continue
        out.append(SplitSegment(Segment(seg.y[skip:], seg.u[skip:], seg.source), warmup, warmup))
    return out


# --- regressors ---------------------------------------------------------------------------


def arx_regressors(y: ArrayLike, u: ArrayLike, na: int, nb: int) -> FloatArray:
    """Phi (T, na + 4 nb): Phi[k] = [y(k-1..k-na), u_0(k-1..k-nb), ..., u_3(k-1..k-nb)].

    y (T,) one joint's output, u (T, 4) the torques; samples before the first repeat it
    (the steady state the runtime model starts from), so Phi[k] is the ARX state x(k).
    """
    ys = np.asarray(y, dtype=np.float64)
    us = np.asarray(u, dtype=np.float64)
    t_len = ys.shape[0]
    cols = []
    ypad = np.concatenate([np.full(na, ys[0]), ys])
    for i in range(1, na + 1):
        cols.append(ypad[na - i : na - i + t_len])
    upad = np.concatenate([np.repeat(us[:1], nb, axis=0), us])
    for m in range(us.shape[1]):
        for i in range(1, nb + 1):
            cols.append(upad[nb - i : nb - i + t_len, m])
    return np.stack(cols, axis=1)


def laguerre_bank(v: ArrayLike, zeta: float, n: int) -> FloatArray:
    """Laguerre filter states of v: (T, n) for v (T,), (T, m, n) for v (T, m).

    out[k, ..., i] is v filtered by L_i(z) = sqrt(1 - zeta^2) / (z - zeta) *
    ((1 - zeta z) / (z - zeta))^i at step k (so from v up to k-1), started at the steady
    state of v[0]: the Laguerre state x(k) of the runtime model.
    """
    vs = np.asarray(v, dtype=np.float64)
    v0 = vs[0]
    w = vs - v0
    sb = math.sqrt(1.0 - zeta * zeta)
    dc = sb / (1.0 - zeta)  # every L_i has this gain at z = 1 (the all-passes have 1)
    outs = []
    cur = signal.lfilter([0.0, sb], [1.0, -zeta], w, axis=0)
    outs.append(cur)
    for _ in range(1, n):
        cur = signal.lfilter([-zeta, 1.0], [1.0, -zeta], cur, axis=0)
        outs.append(cur)
    return np.stack(outs, axis=-1) + dc * np.asarray(v0)[..., None]


def laguerre_regressors(
    y: ArrayLike, u: ArrayLike, zeta_a: float, zeta_b: float, na: int, nb: int
) -> FloatArray:
    """Phi (T, na + 4 nb): the Laguerre states of y (pole zeta_a, na filters), then of each
    u_m (pole zeta_b, nb filters): the ARX-Laguerre state x(k) of one joint."""
    ly = laguerre_bank(y, zeta_a, na)
    lu = laguerre_bank(u, zeta_b, nb)
    return np.concatenate([ly, lu.reshape(lu.shape[0], -1)], axis=1)


# --- least squares and measures -----------------------------------------------------------


def least_squares(phi: ArrayLike, target: ArrayLike) -> tuple[FloatArray, float]:
    """(theta, c) minimising sum (target - phi theta - c)^2 (eq. 10).

    Solved on centred columns scaled to unit RMS (so torques in mN*m and positions in m
    weigh alike): the normal equations of the scaled problem by a symmetric
    eigendecomposition (directions with eigenvalues below 1e-14 of the largest are dropped,
    giving the minimum-norm solution), then one step of iterative refinement on the
    residual, which restores the accuracy the squared conditioning costs. (LAPACK's
    lstsq gives the same answer but is ten times slower here when OpenBLAS threads
    compete for two cores, and the pole search solves thousands of these.) The scaling is
    folded back into theta.
    """
    p = np.asarray(phi, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if p.shape[0] <= p.shape[1] + 1:
        raise IdentificationError(
            f"least squares: {p.shape[0]} rows for {p.shape[1] + 1} parameters"
        )
    pm = p.mean(axis=0)
    tm = float(t.mean())
    pc = p - pm
    scale = np.sqrt(np.mean(pc * pc, axis=0))
    scale = np.where(scale > 0.0, scale, 1.0)
    ps = pc / scale
    tc = t - tm
    w, v = np.linalg.eigh(ps.T @ ps)
    keep = w > 1e-14 * max(float(w[-1]), 1e-300)
    inv_w = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)

    def solve(rhs: FloatArray) -> FloatArray:
        out: FloatArray = v @ (inv_w * (v.T @ rhs))
        return out

    sol = solve(ps.T @ tc)
    sol = sol + solve(ps.T @ (tc - ps @ sol))
    theta = sol / scale
    return theta, tm - float(pm @ theta)


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def fit_measures(
    y: FloatArray,
    one_step: FloatArray,
    ahead: FloatArray,
    rows: slice,
    horizon: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Sums of squares for the measures over `rows` (target indices k) of one segment.

    y, one_step (yhat(k|k-1)), ahead (yhat(k|k-H)): (T, J). Returns (sse_1, ssn_1, sse_h,
    ssn_h), each (J,): the squared errors and the squared naive errors (y(k) - y(k-1),
    y(k) - y(k-H)). For the H-step measure only rows whose start k-H is in `rows` count.
    """
    start = max(rows.start, 1)
    stop = y.shape[0] if rows.stop is None else rows.stop
    k1 = slice(start, stop)
    e1 = y[k1] - one_step[k1]
    n1 = y[k1] - y[start - 1 : stop - 1]
    kh_start = max(rows.start + horizon, horizon)
    if kh_start < stop:
        kh = slice(kh_start, stop)
        known = np.isfinite(ahead[kh])  # thinned predictions leave NaN rows out
        eh = np.where(known, y[kh] - np.where(known, ahead[kh], 0.0), 0.0)
        nh = np.where(known, y[kh] - y[kh_start - horizon : stop - horizon], 0.0)
    else:
        eh = nh = np.zeros((0, y.shape[1]))
    return (
        np.sum(e1 * e1, axis=0),
        np.sum(n1 * n1, axis=0),
        np.sum(eh * eh, axis=0),
        np.sum(nh * nh, axis=0),
    )


@dataclass
class Fit:
    """nrmse_1 and nrmse_h (J,) of one model over some rows, and the sample counts."""

    nrmse_1: FloatArray
    nrmse_h: FloatArray
    samples_1: int
    samples_h: int

    def criterion(self) -> FloatArray:
        """The selection criterion (J,): (nrmse_1^2 + nrmse_h^2) / 2 (squares, so that it
        is smooth in the poles where a fit becomes exact)."""
        out: FloatArray = 0.5 * (self.nrmse_1**2 + self.nrmse_h**2)
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"nrmse_1": joint_dict(self.nrmse_1), "nrmse_h": joint_dict(self.nrmse_h)}


class _Accumulator:
    def __init__(self, joints: int) -> None:
        self.sums = np.zeros((4, joints))
        self.n1 = 0
        self.nh = 0

    def add(self, y: FloatArray, one: FloatArray, ahead: FloatArray, rows: slice, h: int) -> None:
        self.sums += np.stack(fit_measures(y, one, ahead, rows, h))
        stop = y.shape[0] if rows.stop is None else rows.stop
        self.n1 += max(0, stop - max(rows.start, 1))
        self.nh += max(0, stop - max(rows.start + h, h))

    def fit(self) -> Fit:
        s = self.sums
        with np.errstate(divide="ignore", invalid="ignore"):
            r1 = np.sqrt(s[0] / s[1])
            rh = np.sqrt(s[2] / s[3])
        return Fit(r1, rh, self.n1, self.nh)


# --- one joint's linear model -------------------------------------------------------------


@dataclass(frozen=True)
class JointFit:
    """One joint's least-squares fit and its held-out measures (J = 1)."""

    theta: FloatArray
    c: float
    fit: Fit


def _joint_fit(
    splits: Sequence[SplitSegment],
    regressors: Sequence[FloatArray],
    j: int,
    mats: tuple[FloatArray, FloatArray, FloatArray],
    horizon: int,
    every: int = 1,
) -> JointFit:
    """Least squares for joint j on the training rows, measures on the validation rows.

    regressors[s] (T, n) are joint j's states of split s; mats = (A, B_u, B_y) of the
    joint's state recursion. `every` > 1 thins the H-step start points (for speed).
    """
    phi = np.concatenate([r[sp.train_rows()] for r, sp in zip(regressors, splits, strict=True)])
    target = np.concatenate([sp.y[sp.train_rows(), j] for sp in splits])
    theta, c = least_squares(phi, target)
    a, b_u, b_y = mats
    acc = _Accumulator(1)
    for reg, sp in zip(regressors, splits, strict=True):
        rows = sp.val_rows()
        lo = max(rows.start - horizon, 0)
        x = reg[lo:, None, :]
        y = sp.y[lo:, j : j + 1]
        one = x[:, 0, :] @ theta + c
        ahead = _ahead(x, sp.u[lo:], a, b_u, b_y, theta, c, horizon, every)
        acc.add(y, one[:, None], ahead, slice(rows.start - lo, None), horizon)
    return JointFit(theta, c, acc.fit())


def _ahead(
    x: FloatArray,
    u: FloatArray,
    a: FloatArray,
    b_u: FloatArray,
    b_y: FloatArray,
    theta: FloatArray,
    c: float,
    horizon: int,
    every: int,
) -> FloatArray:
    """H-step predictions (T, 1) of one joint (x (T, 1, n)), from every `every`-th start."""
    return predict_ahead_states(
        x,
        u,
        a[None],
        b_u[None],
        b_y[None],
        theta[None],
        np.array([c]),
        np.zeros((1, a.shape[0])),
        horizon,
        every=every,
    )


# --- ARX ----------------------------------------------------------------------------------


def _arx_joint_mats(na: int, nb: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    dummy = StateSpaceModel(
        ArxParams(np.zeros((N_JOINTS, na)), np.zeros((N_JOINTS, N_JOINTS, nb)), np.zeros(4))
    )
    return np.array(dummy.A[0]), np.array(dummy.B_u[0]), np.array(dummy.B_y[0])


def fit_arx(
    splits: Sequence[SplitSegment],
    na: int,
    nb: int,
    horizon: int = DEFAULT_HORIZON,
    every: int = 1,
) -> tuple[ArxParams, Fit]:
    """ARX of orders (na, nb) by least squares on the training rows, and its held-out fit
    (H-step measure from every `every`-th start)."""
    mats = _arx_joint_mats(na, nb)
    a = np.zeros((N_JOINTS, na))
    b = np.zeros((N_JOINTS, N_JOINTS, nb))
    c = np.zeros(N_JOINTS)
    fits = []
    for j in range(N_JOINTS):
        regs = [arx_regressors(sp.y[:, j], sp.u, na, nb) for sp in splits]
        jf = _joint_fit(splits, regs, j, mats, horizon, every)
        a[j] = jf.theta[:na]
        b[j] = jf.theta[na:].reshape(N_JOINTS, nb)
        c[j] = jf.c
        fits.append(jf.fit)
    return ArxParams(a, b, c), _stack_fits(fits)


def _stack_fits(fits: Sequence[Fit]) -> Fit:
    return Fit(
        np.concatenate([f.nrmse_1 for f in fits]),
        np.concatenate([f.nrmse_h for f in fits]),
        fits[0].samples_1,
        fits[0].samples_h,
    )


def select_arx_orders(
    splits: Sequence[SplitSegment],
    candidates: Sequence[tuple[int, int]],
    horizon: int = DEFAULT_HORIZON,
) -> tuple[tuple[int, int], dict[tuple[int, int], float]]:
    """The (na, nb) of `candidates` with the lowest held-out criterion (mean over joints);
    near-ties (within ORDER_TOLERANCE) go to the fewest parameters. Returns it and every score."""
    scores: dict[tuple[int, int], float] = {}
    for na, nb in candidates:
        _, fit_ = fit_arx(splits, na, nb, horizon, every=4)
        scores[(na, nb)] = float(np.mean(fit_.criterion()))
    return _best_orders(scores), scores


#: Orders whose criterion is within this factor of the best count as equally good; the
#: one with the fewest parameters is taken.
ORDER_TOLERANCE = 1.02


def _best_orders(scores: dict[tuple[int, int], float]) -> tuple[int, int]:
    best = min(scores.values())
    good = [o for o, s in scores.items() if s <= best * ORDER_TOLERANCE]
    return min(good, key=lambda o: (o[0] + N_JOINTS * o[1], o))


# --- ARX-Laguerre -------------------------------------------------------------------------


@dataclass(frozen=True)
class PoleSearch:
    """Bounds and effort of the pole optimisation."""

    pole_min: float = 1e-3
    pole_max: float = 0.99
    grid: tuple[float, ...] = (0.05, 0.5, 0.7, 0.8, 0.9, 0.95, 0.98)
    refine: bool = True
    max_evaluations: int = 60
    thin: int = 1


class LaguerreBanks:
    """Laguerre filter banks of the splits' signals, kept per pole for reuse.

    A bank of order n holds the banks of every lower order as its first columns, so one
    bank per pole (of the highest order asked so far) serves every order. The input banks
    are shared by the four joints (all joints see the same torques).
    """

    def __init__(self, splits: Sequence[SplitSegment], max_entries: int = 512) -> None:
        self.splits = list(splits)
        self._y: dict[tuple[int, float], list[FloatArray]] = {}
        self._u: dict[float, list[FloatArray]] = {}
        self.max_entries = max_entries

    def _trim(self) -> None:
        if len(self._y) + len(self._u) > self.max_entries:
            self._y.clear()
            self._u.clear()

    def output(self, j: int, zeta: float, n: int) -> list[FloatArray]:
        got = self._y.get((j, zeta))
        if got is None or got[0].shape[-1] < n:
            self._trim()
            got = [laguerre_bank(sp.y[:, j], zeta, n) for sp in self.splits]
            self._y[(j, zeta)] = got
        return [g[:, :n] for g in got]

    def inputs(self, zeta: float, n: int) -> list[FloatArray]:
        got = self._u.get(zeta)
        if got is None or got[0].shape[-1] < n:
            self._trim()
            got = [laguerre_bank(sp.u, zeta, n) for sp in self.splits]
            self._u[zeta] = got
        return [g[:, :, :n] for g in got]

    def regressors(
        self, j: int, zeta_a: float, zeta_b: float, na: int, nb: int
    ) -> list[FloatArray]:
        """Per split, joint j's ARX-Laguerre regressors (T, na + 4 nb)."""
        return [
            np.concatenate([ly, lu.reshape(lu.shape[0], -1)], axis=1)
            for ly, lu in zip(self.output(j, zeta_a, na), self.inputs(zeta_b, nb), strict=True)
        ]


def laguerre_joint(
    splits: Sequence[SplitSegment],
    j: int,
    zeta_a: float,
    zeta_b: float,
    na: int,
    nb: int,
    horizon: int = DEFAULT_HORIZON,
    every: int = 1,
    banks: LaguerreBanks | None = None,
) -> JointFit:
    """Joint j's ARX-Laguerre coefficients for poles (zeta_a, zeta_b) by least squares on
    the training rows, and the held-out fit."""
    if banks is not None:
        regs = banks.regressors(j, zeta_a, zeta_b, na, nb)
    else:
        regs = [laguerre_regressors(sp.y[:, j], sp.u, zeta_a, zeta_b, na, nb) for sp in splits]
    mats = laguerre_joint_matrices(zeta_a, zeta_b, na, nb)
    return _joint_fit(splits, regs, j, mats, horizon, every)


def optimise_poles(
    splits: Sequence[SplitSegment],
    j: int,
    na: int,
    nb: int,
    horizon: int = DEFAULT_HORIZON,
    search: PoleSearch | None = None,
    banks: LaguerreBanks | None = None,
) -> tuple[float, float, float]:
    """Joint j's poles (zeta_a, zeta_b) minimising the held-out criterion.

    Coarse grid over `search.grid` (clipped to the bounds), then bounded L-BFGS-B from the
    best grid point. Returns (zeta_a, zeta_b, criterion).
    """
    s = search or PoleSearch()
    lo, hi = s.pole_min, s.pole_max
    cache = banks if banks is not None else LaguerreBanks(splits)

    def cost(z: Sequence[float]) -> float:
        za = float(np.clip(z[0], lo, hi))
        zb = float(np.clip(z[1], lo, hi))
        try:
            value = float(
                laguerre_joint(splits, j, za, zb, na, nb, horizon, s.thin, cache).fit.criterion()[0]
            )
        except (np.linalg.LinAlgError, IdentificationError):
            return 1e6
        return value if math.isfinite(value) else 1e6

    grid = sorted({float(np.clip(g, lo, hi)) for g in s.grid})
    best = (math.inf, grid[0], grid[0])
    for za in grid:
        for zb in grid:
            value = cost((za, zb))
            if value < best[0]:
                best = (value, za, zb)
    if not s.refine:
        return best[1], best[2], best[0]
    res = optimize.minimize(
        cost,
        np.array([best[1], best[2]]),
        method="L-BFGS-B",
        bounds=[(lo, hi), (lo, hi)],
        options={"maxfun": s.max_evaluations, "eps": 1e-4},
    )
    if float(res.fun) < best[0]:
        za, zb = (float(np.clip(v, lo, hi)) for v in res.x)
        return za, zb, float(res.fun)
    return best[1], best[2], best[0]


def fit_laguerre(
    splits: Sequence[SplitSegment],
    na: int,
    nb: int,
    horizon: int = DEFAULT_HORIZON,
    search: PoleSearch | None = None,
    poles: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[LaguerreParams, Fit]:
    """ARX-Laguerre of orders (na, nb): poles per joint by `optimise_poles` (or given as
    (zeta_a (4,), zeta_b (4,))), coefficients by least squares; and the held-out fit."""
    za = np.zeros(N_JOINTS)
    zb = np.zeros(N_JOINTS)
    g_a = np.zeros((N_JOINTS, na))
    g_b = np.zeros((N_JOINTS, N_JOINTS, nb))
    c = np.zeros(N_JOINTS)
    fits = []
    for j in range(N_JOINTS):
        if poles is None:
            za[j], zb[j], _ = optimise_poles(splits, j, na, nb, horizon, search)
        else:
            za[j] = float(np.asarray(poles[0])[j])
            zb[j] = float(np.asarray(poles[1])[j])
        jf = laguerre_joint(splits, j, float(za[j]), float(zb[j]), na, nb, horizon)
        g_a[j] = jf.theta[:na]
        g_b[j] = jf.theta[na:].reshape(N_JOINTS, nb)
        c[j] = jf.c
        fits.append(jf.fit)
    return LaguerreParams(za, zb, g_a, g_b, c), _stack_fits(fits)


# --- evaluation of runtime models ---------------------------------------------------------


def evaluate(
    model: StateSpaceModel,
    splits: Sequence[SplitSegment],
    horizon: int = DEFAULT_HORIZON,
    fuzzy: FuzzyCorrector | None = None,
) -> Fit:
    """Held-out fit of a runtime model (fuzzy-corrected if given) on the validation rows,
    computed with the runtime form itself (StateSpaceModel.states / predict_ahead)."""
    acc = _Accumulator(N_JOINTS)
    for sp in splits:
        x = model.states(sp.y, sp.u)
        one = np.einsum("kjn,jn->kj", x, model.C) + model.c0
        corr = None
        if fuzzy is not None:
            corrected = fuzzy.correct(one, sp.y)
            corr = corrected - one
            one = corrected
        ahead = predict_ahead_states(
            x, sp.u, model.A, model.B_u, model.B_y, model.C, model.c0, model.d, horizon, corr
        )
        acc.add(sp.y, one, ahead, sp.val_rows(), horizon)
    return acc.fit()


# --- the fuzzy corrector ------------------------------------------------------------------


class FuzzySurface:
    """Table 3's f_fuzzy tabulated on a grid of its universes, bilinearly interpolated: a
    fast stand-in for fitting (the reported fits use the exact engine)."""

    def __init__(self, system: MamdaniSystem | None = None, points: int = 161) -> None:
        sys_ = system if system is not None else table3_system()
        self.e_axis = np.linspace(*TABLE3_ERROR_UNIVERSE, points)
        self.de_axis = np.linspace(*TABLE3_CHANGE_UNIVERSE, points)
        ee, dd = np.meshgrid(self.e_axis, self.de_axis, indexing="ij")
        self.values = sys_.evaluate(ee, dd)
        self._interp = RegularGridInterpolator(
            (self.e_axis, self.de_axis), self.values, method="linear"
        )

    def __call__(self, e: FloatArray, de: FloatArray) -> FloatArray:
        es = np.clip(e, *TABLE3_ERROR_UNIVERSE)
        ds = np.clip(de, *TABLE3_CHANGE_UNIVERSE)
        pts = np.stack([es.reshape(-1), ds.reshape(-1)], axis=1)
        out: FloatArray = self._interp(pts).reshape(es.shape)
        return out


@dataclass
class FuzzyFit:
    """The fitted corrector and what the fit found, per joint."""

    corrector: FuzzyCorrector
    train_rms_gain: FloatArray  # training one-step RMS ratio corrected / uncorrected
    disabled_reason: dict[str, str] = field(default_factory=dict)


def _recursive_correct(
    surface: FuzzySurface,
    base: FloatArray,
    y: FloatArray,
    e_scale: FloatArray,
    de_scale: FloatArray,
    alpha: FloatArray,
) -> FloatArray:
    """FuzzyCorrector.correct with the surrogate, for candidates (C, J) at once:
    base, y (T, J); scales and alpha (C, J). Returns corrected predictions (T, C, J)."""
    t_len = base.shape[0]
    out = np.broadcast_to(base[:, None, :], (t_len, *alpha.shape)).copy()
    e_prev = np.broadcast_to(y[0] - base[0], alpha.shape).copy()
    for k in range(t_len - 1):
        e = y[k] - out[k]
        out[k + 1] += alpha * surface(e * e_scale, (e - e_prev) * de_scale)
        e_prev = e
    return out


def fit_fuzzy(
    base: StateSpaceModel,
    splits: Sequence[SplitSegment],
    horizon: int = DEFAULT_HORIZON,
    spreads: Sequence[float] = (0.5, 1.0, 2.0, 4.0, 8.0),
    shrink: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25),
    surface: FuzzySurface | None = None,
) -> FuzzyFit:
    """Fit e_scale, de_scale, alpha_F (4,) of the corrector on `base`'s training residuals.

    For every pair of spreads (se, sd), e_scale = 0.1 / (se std(e)), de_scale =
    1 / (sd std(de)) (e, de the base model's one-step training residuals and their
    change), alpha_F is the least-squares gain of f_fuzzy on the next residual; each
    (se, sd, alpha_F * s) for s in `shrink` is then run as the real recursion on the
    training rows, and the best per joint kept. Finally, a joint whose held-out nrmse_1 or
    nrmse_h gets worse than the base model's gets alpha_F = 0.
    """
    surf = surface if surface is not None else FuzzySurface()
    ys, ones, rows = [], [], []
    for sp in splits:
        x = base.states(sp.y, sp.u)
        ones.append(np.einsum("kjn,jn->kj", x, base.C) + base.c0)
        ys.append(sp.y)
        rows.append(sp.train_rows())
    e_tr = np.concatenate([(y - o)[r] for y, o, r in zip(ys, ones, rows, strict=True)])
    de_tr = np.diff(e_tr, axis=0)
    std_e = np.maximum(np.std(e_tr, axis=0), 1e-12)
    std_de = np.maximum(np.std(de_tr, axis=0), 1e-12)

    # 1) feedforward least squares of alpha for every pair of spreads.
    cands_e, cands_d, cands_a = [], [], []
    for se in spreads:
        for sd in spreads:
            e_scale = 0.1 / (se * std_e)
            de_scale = 1.0 / (sd * std_de)
            num = np.zeros(N_JOINTS)
            den = np.zeros(N_JOINTS)
            for y, o, r in zip(ys, ones, rows, strict=True):
                e = (y - o)[r]
                if e.shape[0] < 3:
                    continue
                f = surf(e[1:-1] * e_scale, np.diff(e[:-1], axis=0) * de_scale)
                target = e[2:]
                num += np.sum(f * target, axis=0)
                den += np.sum(f * f, axis=0)
            alpha = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), 0.0)
            for s in shrink:
                cands_e.append(e_scale)
                cands_d.append(de_scale)
                cands_a.append(alpha * s)
    ce, cd, ca = np.array(cands_e), np.array(cands_d), np.array(cands_a)

    # 2) the recursion on the training rows, every candidate at once.
    sse = np.zeros(ca.shape)
    sse_base = np.zeros(N_JOINTS)
    for y, o, r in zip(ys, ones, rows, strict=True):
        corrected = _recursive_correct(surf, o, y, ce, cd, ca)
        err = y[:, None, :] - corrected
        sse += np.sum(err[r] ** 2, axis=0)
        sse_base += np.sum((y - o)[r] ** 2, axis=0)
    best = np.argmin(sse, axis=0)
    pick = (best, np.arange(N_JOINTS))
    corrector = FuzzyCorrector(ce[pick], cd[pick], ca[pick])
    gain = np.sqrt(sse[pick] / np.maximum(sse_base, 1e-300))

    # 3) held out: never worse than the base model.
    base_fit = evaluate(base, splits, horizon)
    fz_fit = evaluate(base, splits, horizon, corrector)
    reasons: dict[str, str] = {}
    alpha = np.array(corrector.alpha_f)
    for j, name in enumerate(JOINT_NAMES):
        if alpha[j] == 0.0:
            reasons[name] = "no gain on the training data"
        elif fz_fit.nrmse_1[j] > base_fit.nrmse_1[j] or fz_fit.nrmse_h[j] > base_fit.nrmse_h[j]:
            alpha[j] = 0.0
            reasons[name] = (
                f"not better on held-out data (with / without: nrmse_1 "
                f"{fz_fit.nrmse_1[j]:.5f} / {base_fit.nrmse_1[j]:.5f}, nrmse_h "
                f"{fz_fit.nrmse_h[j]:.5f} / {base_fit.nrmse_h[j]:.5f})"
            )
    corrector = FuzzyCorrector(corrector.e_scale, corrector.de_scale, alpha)
    return FuzzyFit(corrector, gain, reasons)


# --- the whole identification -------------------------------------------------------------


ARX_ORDER_CANDIDATES: tuple[tuple[int, int], ...] = tuple(
    (na, nb) for na in (2, 3, 4, 6, 8, 12, 16, 24) for nb in (1, 2, 3, 4, 6)
)
LAGUERRE_ORDER_CANDIDATES: tuple[tuple[int, int], ...] = tuple(
    (na, nb) for na in (2, 3, 4, 6, 8) for nb in (1, 2, 3, 4)
)


@dataclass(frozen=True)
class IdentifyOptions:
    """What `identify` does. Orders None = chosen on the validation data."""

    dt: float = 0.002
    validation_fraction: float = 0.3
    skip_s: float = 0.5
    warmup_s: float = 0.2
    horizon: int = DEFAULT_HORIZON
    arx_orders: tuple[int, int] | None = None
    laguerre_orders: tuple[int, int] | None = None
    arx_candidates: tuple[tuple[int, int], ...] = ARX_ORDER_CANDIDATES
    laguerre_candidates: tuple[tuple[int, int], ...] = LAGUERRE_ORDER_CANDIDATES
    search: PoleSearch = field(default_factory=PoleSearch)
    fuzzy: bool = True

    @property
    def skip(self) -> int:
        return round(self.skip_s / self.dt)

    @property
    def warmup(self) -> int:
        return round(self.warmup_s / self.dt)


@dataclass
class IdentificationResult:
    model: IdentifiedModel
    held_out: dict[str, Fit]
    arx_scores: dict[tuple[int, int], float]
    laguerre_scores: dict[tuple[int, int], float]
    fuzzy: FuzzyFit | None
    timings: dict[str, float]


def _min_rows(splits: Sequence[SplitSegment], n_params: int, horizon: int) -> None:
    train = sum(sp.split - sp.start for sp in splits)
    val = sum(len(sp.segment) - sp.split for sp in splits)
    need_train = 10 * (n_params + 1)
    need_val = horizon + 50
    if train < need_train or val < need_val:
        raise IdentificationError(
            f"too few samples: {train} training and {val} validation samples after "
            f"skipping and warm-up; need at least {need_train} and {need_val}"
        )


def _usable_splits(segments: Sequence[Segment], opt: IdentifyOptions) -> list[SplitSegment]:
    """The segments split into fit and held-out parts; IdentificationError when there
    is too little data to fit the largest candidate or a command never moves."""
    splits = split_segments(segments, opt.validation_fraction, opt.skip, opt.warmup)
    if opt.validation_fraction <= 0.0:
        raise IdentificationError("validation fraction must be > 0 (the fits are held out)")
    arx_sizes = [opt.arx_orders] if opt.arx_orders else list(opt.arx_candidates)
    lag_sizes = [opt.laguerre_orders] if opt.laguerre_orders else list(opt.laguerre_candidates)
    largest = max(na + N_JOINTS * nb for na, nb in (*arx_sizes, *lag_sizes))
    if not splits:
        raise IdentificationError(
            f"too few samples: no segment is longer than skip + warm-up "
            f"({opt.skip + opt.warmup} samples)"
        )
    _min_rows(splits, largest, opt.horizon)
    for j, name in enumerate(JOINT_NAMES):
        if max(float(np.ptp(sp.u[:, j])) for sp in splits) == 0.0:
            raise IdentificationError(f"the torque command of {name} is constant: no excitation")
    return splits


def _laguerre_orders(
    splits: Sequence[SplitSegment], opt: IdentifyOptions, say: Progress
) -> tuple[tuple[int, int], dict[tuple[int, int], float]]:
    """The ARX-Laguerre orders (given, or the best candidate on a coarse pole search)
    and the candidates' scores (empty when given)."""
    lag_scores: dict[tuple[int, int], float] = {}
    if opt.laguerre_orders is None:
        say(f"ARX-Laguerre: choosing orders among {len(opt.laguerre_candidates)} candidates")
        coarse = PoleSearch(
            opt.search.pole_min, opt.search.pole_max, opt.search.grid, refine=False, thin=4
        )
        for orders in opt.laguerre_candidates:
            crit = [
                optimise_poles(splits, j, *orders, opt.horizon, coarse)[2] for j in range(N_JOINTS)
            ]
            lag_scores[orders] = float(np.mean(crit))
        return _best_orders(lag_scores), lag_scores
    return opt.laguerre_orders, lag_scores


def identify(
    segments: Sequence[Segment],
    options: IdentifyOptions | None = None,
    progress: Progress | None = None,
) -> IdentificationResult:
    """ARX, ARX-Laguerre and fuzzy ARX-Laguerre from healthy data (module doc)."""
    opt = options or IdentifyOptions()
    say = progress or (lambda _msg: None)
    timings: dict[str, float] = {}
    splits = _usable_splits(segments, opt)

    t0 = time.perf_counter()
    if opt.arx_orders is None:
        say(f"ARX: choosing orders among {len(opt.arx_candidates)} candidates")
        arx_orders, arx_scores = select_arx_orders(splits, opt.arx_candidates, opt.horizon)
    else:
        arx_orders, arx_scores = opt.arx_orders, {}
    arx_params, _ = fit_arx(splits, *arx_orders, opt.horizon)
    arx = StateSpaceModel(arx_params)
    timings["arx"] = time.perf_counter() - t0
    say(f"ARX: na = {arx_orders[0]}, nb = {arx_orders[1]} ({timings['arx']:.1f} s)")

    t0 = time.perf_counter()
    lag_orders, lag_scores = _laguerre_orders(splits, opt, say)
    say(f"ARX-Laguerre: na = {lag_orders[0]}, nb = {lag_orders[1]}; optimising the poles")
    lag_params, _ = fit_laguerre(splits, *lag_orders, opt.horizon, opt.search)
    lag = StateSpaceModel(lag_params)
    timings["arx_laguerre"] = time.perf_counter() - t0
    say(
        "ARX-Laguerre poles (zeta_a, zeta_b): "
        + ", ".join(
            f"{n} ({lag_params.zeta_a[j]:.3f}, {lag_params.zeta_b[j]:.3f})"
            for j, n in enumerate(JOINT_NAMES)
        )
        + f" ({timings['arx_laguerre']:.1f} s)"
    )

    t0 = time.perf_counter()
    fuzzy_fit: FuzzyFit | None = None
    if opt.fuzzy:
        say("fuzzy ARX-Laguerre: fitting the Table 3 corrector")
        fuzzy_fit = fit_fuzzy(lag, splits, opt.horizon)
        corrector = fuzzy_fit.corrector
    else:
        corrector = FuzzyCorrector.disabled()
    timings["fuzzy"] = time.perf_counter() - t0
    say(
        f"fuzzy ARX-Laguerre: alpha_F = {np.round(corrector.alpha_f, 6).tolist()} "
        f"({timings['fuzzy']:.1f} s)"
    )

    t0 = time.perf_counter()
    say("validating on the held-out data")
    held = {
        "arx": evaluate(arx, splits, opt.horizon),
        "arx_laguerre": evaluate(lag, splits, opt.horizon),
        "fuzzy_arx_laguerre": evaluate(lag, splits, opt.horizon, corrector),
    }
    timings["validation"] = time.perf_counter() - t0
    validation = {
        "horizon_steps": opt.horizon,
        "definition": NRMSE_DEFINITION,
        "held_out": fit_block(held),
    }
    meta: dict[str, Any] = {
        "validation_fraction": opt.validation_fraction,
        "skip_s": opt.skip_s,
        "warmup_s": opt.warmup_s,
        "selection_criterion": "(nrmse_1^2 + nrmse_h^2) / 2 on the held-out data",
        "arx_order_scores": {f"{k[0]},{k[1]}": v for k, v in arx_scores.items()},
        "laguerre_order_scores": {f"{k[0]},{k[1]}": v for k, v in lag_scores.items()},
        "pole_bounds": [opt.search.pole_min, opt.search.pole_max],
    }
    if fuzzy_fit is not None and fuzzy_fit.disabled_reason:
        meta["fuzzy_disabled"] = dict(fuzzy_fit.disabled_reason)
    model = IdentifiedModel(arx, lag, corrector, opt.dt, validation, meta)
    return IdentificationResult(model, held, arx_scores, lag_scores, fuzzy_fit, timings)


def fit_block(fits: dict[str, Fit]) -> dict[str, Any]:
    """The YAML block of a set of fits: samples and per-model per-joint measures."""
    first = next(iter(fits.values()))
    return {
        "samples": int(first.samples_1),
        "samples_h": int(first.samples_h),
        "fits": {k: fits[k].as_dict() for k in MODEL_KINDS if k in fits},
    }


def evaluate_all(
    model: IdentifiedModel, splits: Sequence[SplitSegment], horizon: int = DEFAULT_HORIZON
) -> dict[str, Fit]:
    """The three models' fits on the validation rows of `splits`."""
    return {
        "arx": evaluate(model.arx, splits, horizon),
        "arx_laguerre": evaluate(model.arx_laguerre, splits, horizon),
        "fuzzy_arx_laguerre": evaluate(model.arx_laguerre, splits, horizon, model.fuzzy),
    }
