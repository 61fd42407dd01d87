"""Identified models of the slave (paper section 2.2) and their runtime form.

Three models predict each joint's position y_j from the four motor torque commands u
(joint order translation, rotation, deflection, gripper; y in m / rad, u in N*m):

* ARX (eqs. 6-10), per joint j::

      y_j(k+1) = sum_i a[j, i] y_j(k-i) + sum_m sum_i b[j, m, i] u_m(k-i) + c[j]

  with i = 0..na-1 for the output and 0..nb-1 for each input (`ArxParams`).
* ARX-Laguerre (eqs. 12-13, Fig. 7): the same regression on discrete Laguerre filter
  banks instead of plain lags, L_0(z) = sqrt(1 - zeta^2) / (z - zeta) and
  L_n(z) = L_0(z) ((1 - zeta z) / (z - zeta))^n, pole zeta_a[j] on the output bank and
  zeta_b[j] on the four input banks of joint j, Fourier coefficients g_a, g_b
  (`LaguerreParams`).
* Fuzzy ARX-Laguerre (eqs. 14-16, Table 3): the ARX-Laguerre prediction plus
  alpha_F * f_fuzzy(e, de) (`FuzzyCorrector`).

Runtime form. Both linear models are one stacked state-space system over the four
joints with a common state size n (`StateSpaceModel`)::

    x(k+1)    = A x(k) + B_u u(k) + B_y y(k) + d     A (4,n,n), B_u (4,n,4), B_y (4,n), d (4,n)
    yhat(k+1) = C x(k+1) + c0                        C (4,n), c0 (4,)

x[j] is joint j's regressor state, built from data up to step k:

* ARX, n = na + 4 nb: x[j] = [y_j(k), ..., y_j(k-na+1), u_0(k), ..., u_0(k-nb+1), ...,
  u_3(k), ..., u_3(k-nb+1)];
* ARX-Laguerre, n = na + 4 nb: x[j] = [the na Laguerre states of y_j (pole zeta_a[j]),
  then for each input m the nb Laguerre states of u_m (pole zeta_b[j])].

y(k) is the measured joint position (inside an observer: the estimated or corrected
one), u(k) the four torque commands stamped k. The Laguerre bank's own state update is
``l(k+1) = A_l l(k) + b_l v(k)`` (`laguerre_state_matrices`), whose n-th state is v
filtered by L_n(z).

The fuzzy corrector acts on the one-step prediction:
``yhat_F(k+1) = yhat(k+1) + alpha_F * f(clip(e(k) e_scale), clip((e(k) - e(k-1)) de_scale))``
with e(k) = y(k) - yhat_F(k) and f Table 3's Mamdani system (`fuzzy.table3_system`).
`Predictor` runs any of the three one step at a time.

Model files are YAML (`load_model`, `save_model`): plain lists and numbers, the compact
parameters above (the matrices are rebuilt on loading), a header comment saying how the
file was made. Pure numpy (plus PyYAML); no rclpy.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from sinus_common.joints import JOINT_NAMES, N_JOINTS, ConfigError
from sinus_common.yaml_errors import describe
from sinus_fdi_observer.fuzzy import (
    TABLE3_CHANGE_UNIVERSE,
    TABLE3_ERROR_UNIVERSE,
    MamdaniSystem,
    table3_system,
)

FloatArray = NDArray[np.float64]

#: Horizon of the multi-step validation fit nrmse_h: 25 steps = 50 ms at 500 Hz.
DEFAULT_HORIZON = 25
MODEL_FORMAT = "sinus_fdi_observer/model"
MODEL_VERSION = 1
#: Model names, in the order reports list them.
MODEL_KINDS: tuple[str, ...] = ("arx", "arx_laguerre", "fuzzy_arx_laguerre")

NRMSE_DEFINITION = (
    "nrmse_1 = RMS(y(k+1) - yhat(k+1|k)) / RMS(y(k+1) - y(k)), the one-step-ahead "
    "prediction from measured data (1 = no better than 'no change'); nrmse_h = "
    "RMS(y(k+H) - yhat(k+H|k)) / RMS(y(k+H) - y(k)), the model run on its own predictions "
    "for H steps from the measured state (torques known); on held-out data"
)


class ModelError(ConfigError):
    """A model file (or mapping) is unreadable or malformed; names the file and the key."""


# --- parameters ---------------------------------------------------------------------------


def _array(values: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    out = np.array(values, dtype=np.float64)
    if out.shape != shape:
        raise ValueError(f"{name}: must have shape {shape}, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: must be finite")
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ArxParams:
    """ARX coefficients in SI units: a (4, na), b (4, 4, nb) = [joint, input, lag], c (4,)."""

    a: FloatArray
    b: FloatArray
    c: FloatArray

    def __post_init__(self) -> None:
        a = np.asarray(self.a, dtype=np.float64)
        b = np.asarray(self.b, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] != N_JOINTS or a.shape[1] < 1:
            raise ValueError(f"a: must have shape (4, na >= 1), got {a.shape}")
        if b.ndim != 3 or b.shape[:2] != (N_JOINTS, N_JOINTS) or b.shape[2] < 1:
            raise ValueError(f"b: must have shape (4, 4, nb >= 1), got {b.shape}")
        object.__setattr__(self, "a", _array(a, a.shape, "a"))
        object.__setattr__(self, "b", _array(b, b.shape, "b"))
        object.__setattr__(self, "c", _array(self.c, (N_JOINTS,), "c"))

    @property
    def na(self) -> int:
        return int(self.a.shape[1])

    @property
    def nb(self) -> int:
        return int(self.b.shape[2])


@dataclass(frozen=True, eq=False)
class LaguerreParams:
    """ARX-Laguerre parameters: poles zeta_a, zeta_b (4,) in [0, 1), Fourier coefficients
    g_a (4, na), g_b (4, 4, nb) = [joint, input, filter], constant c (4,), SI units."""

    zeta_a: FloatArray
    zeta_b: FloatArray
    g_a: FloatArray
    g_b: FloatArray
    c: FloatArray

    def __post_init__(self) -> None:
        g_a = np.asarray(self.g_a, dtype=np.float64)
        g_b = np.asarray(self.g_b, dtype=np.float64)
        if g_a.ndim != 2 or g_a.shape[0] != N_JOINTS or g_a.shape[1] < 1:
            raise ValueError(f"g_a: must have shape (4, na >= 1), got {g_a.shape}")
        if g_b.ndim != 3 or g_b.shape[:2] != (N_JOINTS, N_JOINTS) or g_b.shape[2] < 1:
            raise ValueError(f"g_b: must have shape (4, 4, nb >= 1), got {g_b.shape}")
        for name in ("zeta_a", "zeta_b"):
            z = _array(getattr(self, name), (N_JOINTS,), name)
            if np.any(z < 0.0) or np.any(z >= 1.0):
                raise ValueError(f"{name}: poles must lie in [0, 1), got {z.tolist()}")
            object.__setattr__(self, name, z)
        object.__setattr__(self, "g_a", _array(g_a, g_a.shape, "g_a"))
        object.__setattr__(self, "g_b", _array(g_b, g_b.shape, "g_b"))
        object.__setattr__(self, "c", _array(self.c, (N_JOINTS,), "c"))

    @property
    def na(self) -> int:
        return int(self.g_a.shape[1])

    @property
    def nb(self) -> int:
        return int(self.g_b.shape[2])


def laguerre_state_matrices(zeta: float, n: int) -> tuple[FloatArray, FloatArray]:
    """(A_l (n, n), b_l (n,)) of the Laguerre bank ``l(k+1) = A_l l(k) + b_l v(k)``.

    l_i is v filtered by L_i(z) = L_0(z) ((1 - zeta z) / (z - zeta))^i with
    L_0(z) = sqrt(1 - zeta^2) / (z - zeta): A_l is lower triangular with zeta on the
    diagonal and (1 - zeta^2) (-zeta)^(i-j-1) below it, b_l[i] = sqrt(1 - zeta^2) (-zeta)^i.
    """
    if n < 1:
        raise ValueError(f"Laguerre order must be >= 1, got {n}")
    if not (0.0 <= zeta < 1.0):
        raise ValueError(f"Laguerre pole must lie in [0, 1), got {zeta}")
    beta = 1.0 - zeta * zeta
    powers = np.power(-zeta, np.arange(n), dtype=np.float64)
    a_l = np.zeros((n, n))
    for i in range(n):
        a_l[i, i] = zeta
        for j in range(i):
            a_l[i, j] = beta * powers[i - j - 1]
    b_l: FloatArray = np.sqrt(beta) * powers
    return a_l, b_l


# --- the stacked state-space runtime form -------------------------------------------------


def _stacked_arx(p: ArxParams) -> tuple[FloatArray, ...]:
    na, nb = p.na, p.nb
    n = na + N_JOINTS * nb
    a_j = np.zeros((n, n))
    for i in range(1, na):
        a_j[i, i - 1] = 1.0
    b_u_j = np.zeros((n, N_JOINTS))
    for m in range(N_JOINTS):
        s = na + m * nb
        b_u_j[s, m] = 1.0
        for i in range(1, nb):
            a_j[s + i, s + i - 1] = 1.0
    b_y_j = np.zeros(n)
    b_y_j[0] = 1.0
    a = np.broadcast_to(a_j, (N_JOINTS, n, n)).copy()
    b_u = np.broadcast_to(b_u_j, (N_JOINTS, n, N_JOINTS)).copy()
    b_y = np.broadcast_to(b_y_j, (N_JOINTS, n)).copy()
    c = np.concatenate([p.a, p.b.reshape(N_JOINTS, N_JOINTS * nb)], axis=1)
    return a, b_u, b_y, np.zeros((N_JOINTS, n)), c, np.array(p.c)


def laguerre_joint_matrices(
    zeta_a: float, zeta_b: float, na: int, nb: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(A (n, n), B_u (n, 4), B_y (n,)) of one joint's ARX-Laguerre state, n = na + 4 nb."""
    n = na + N_JOINTS * nb
    a = np.zeros((n, n))
    b_u = np.zeros((n, N_JOINTS))
    b_y = np.zeros(n)
    a_y, b_ly = laguerre_state_matrices(zeta_a, na)
    a_u, b_lu = laguerre_state_matrices(zeta_b, nb)
    a[:na, :na] = a_y
    b_y[:na] = b_ly
    for m in range(N_JOINTS):
        s = na + m * nb
        a[s : s + nb, s : s + nb] = a_u
        b_u[s : s + nb, m] = b_lu
    return a, b_u, b_y


def _stacked_laguerre(p: LaguerreParams) -> tuple[FloatArray, ...]:
    na, nb = p.na, p.nb
    mats = [
        laguerre_joint_matrices(float(p.zeta_a[j]), float(p.zeta_b[j]), na, nb)
        for j in range(N_JOINTS)
    ]
    a = np.stack([m[0] for m in mats])
    b_u = np.stack([m[1] for m in mats])
    b_y = np.stack([m[2] for m in mats])
    c = np.concatenate([p.g_a, p.g_b.reshape(N_JOINTS, N_JOINTS * nb)], axis=1)
    return a, b_u, b_y, np.zeros_like(b_y), c, np.array(p.c)


def predict_ahead_states(
    x: FloatArray,
    u: FloatArray,
    a: FloatArray,
    b_u: FloatArray,
    b_y: FloatArray,
    c: FloatArray,
    c0: FloatArray,
    d: FloatArray,
    horizon: int,
    first_correction: FloatArray | None = None,
    every: int = 1,
) -> FloatArray:
    """H-step-ahead predictions from measured states, for J joints at once.

    x (T, J, n): x[k] the state built from measured data up to k-1 (so C x[k] + c0 is
    yhat(k|k-1)); u (T, 4); a (J, n, n), b_u (J, n, 4), b_y, c, d (J, n), c0 (J,).
    Returns p (T, J) with p[k] = yhat(k | k-H), the model run on its own predictions for
    the last H-1 steps, and NaN for k < H. `first_correction` (T, J), if given, is added
    to the first (one-step) prediction made from each x[s] (the fuzzy corrector).
    `every` > 1 predicts from every `every`-th start only (NaN elsewhere), for speed.
    """
    t_len = x.shape[0]
    out = np.full((t_len, x.shape[1]), np.nan)
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if t_len < horizon:
        return out
    # Start states s predict y(s + H - 1); s = 0..T-H.
    starts = np.arange(0, t_len - horizon + 1, max(1, int(every)))
    for j in range(x.shape[1]):  # joints are independent: plain 2-D products per joint
        z = np.array(x[starts, j, :])
        a_t = np.ascontiguousarray(a[j].T)
        drive = u @ b_u[j].T + d[j]  # (T, n)
        for i in range(1, horizon + 1):
            yh = z @ c[j] + c0[j]
            if i == 1 and first_correction is not None:
                yh = yh + first_correction[starts, j]
            if i == horizon:
                out[starts + horizon - 1, j] = yh
                break
            z = z @ a_t + drive[starts + i - 1] + yh[:, None] * b_y[j]
    return out


class StateSpaceModel:
    """An ARX or ARX-Laguerre model in the stacked state-space runtime form (module doc).

    Build it from its parameters: ``StateSpaceModel(ArxParams(...))`` or
    ``StateSpaceModel(LaguerreParams(...))``. The matrices are read-only arrays.
    """

    def __init__(self, params: ArxParams | LaguerreParams) -> None:
        self.params = params
        if isinstance(params, ArxParams):
            self.kind = "arx"
            mats = _stacked_arx(params)
        elif isinstance(params, LaguerreParams):
            self.kind = "arx_laguerre"
            mats = _stacked_laguerre(params)
        else:
            raise TypeError(f"unknown model parameters {type(params).__name__}")
        for arr in mats:
            arr.setflags(write=False)
        self.A, self.B_u, self.B_y, self.d, self.C, self.c0 = mats
        self.n_state = int(self.A.shape[1])
        self.orders = (params.na, params.nb)

    def __repr__(self) -> str:
        return f"StateSpaceModel(kind={self.kind!r}, orders={self.orders}, n={self.n_state})"

    def step(self, x: ArrayLike, y: ArrayLike, u: ArrayLike) -> FloatArray:
        """x(k+1) from x(k) (4, n), y(k) (4,) and u(k) (4,)."""
        xs = np.asarray(x, dtype=np.float64)
        out: FloatArray = (
            np.einsum("jnm,jm->jn", self.A, xs)
            + self.B_u @ np.asarray(u, dtype=np.float64)
            + self.B_y * np.asarray(y, dtype=np.float64)[:, None]
            + self.d
        )
        return out

    def output(self, x: ArrayLike) -> FloatArray:
        """yhat = C x + c0 (4,) of a state x (4, n)."""
        out: FloatArray = np.einsum("jn,jn->j", self.C, np.asarray(x, dtype=np.float64))
        return out + self.c0

    def initial_state(self, y0: ArrayLike, u0: ArrayLike) -> FloatArray:
        """The steady state x0 = step(x0, y0, u0) for constant y0 (4,), u0 (4,)."""
        rhs = (
            self.B_u @ np.asarray(u0, dtype=np.float64)
            + self.B_y * np.asarray(y0, dtype=np.float64)[:, None]
            + self.d
        )
        eye = np.eye(self.n_state)
        out: FloatArray = np.linalg.solve(eye - self.A, rhs[..., None])[..., 0].astype(np.float64)
        return out

    def markov_parameters(self, count: int) -> FloatArray:
        """h (count, 4, 4): h[i-1][j, m] = d yhat_j(k+i) / d u_m(k), i = 1..count.

        The model runs on its own predictions (y fed back as yhat), so
        h_i = C (A + B_y C)^(i-1) B_u per joint.
        """
        closed = self.A + self.B_y[:, :, None] * self.C[:, None, :]
        out = np.zeros((count, N_JOINTS, N_JOINTS))
        g = np.array(self.B_u)
        for i in range(count):
            out[i] = np.einsum("jn,jnm->jm", self.C, g)
            g = closed @ g
        return out

    def input_gain(self) -> FloatArray:
        """d yhat_j(k+2) / d u_j(k) (4,), in (m or rad) per N*m.

        The second Markov parameter's diagonal (`markov_parameters`): how far one step of
        extra torque on motor j moves joint j two steps later. The observers scale their
        fault estimates by its inverse (the paper's I^-1 times the period squared).
        """
        out: FloatArray = np.diagonal(self.markov_parameters(2)[1]).copy()
        return out

    def states(self, y: ArrayLike, u: ArrayLike) -> FloatArray:
        """x (T, 4, n) driven by measured y (T, 4), u (T, 4): x[0] = initial_state(y[0], u[0]),
        x[k+1] = step(x[k], y[k], u[k])."""
        ys = np.asarray(y, dtype=np.float64)
        us = np.asarray(u, dtype=np.float64)
        _check_series(ys, us)
        out = np.empty((ys.shape[0], N_JOINTS, self.n_state))
        x = self.initial_state(ys[0], us[0])
        drive = np.einsum("jnm,km->kjn", self.B_u, us) + ys[:, :, None] * self.B_y[None] + self.d
        for k in range(ys.shape[0]):
            out[k] = x
            x = np.einsum("jnm,jm->jn", self.A, x) + drive[k]
        return out

    def simulate(self, y: ArrayLike, u: ArrayLike) -> FloatArray:
        """One-step-ahead predictions yhat (T, 4): yhat[k] = yhat(k | k-1) from measured y, u
        (T, 4), starting at the steady state of the first sample (yhat[0] = its output)."""
        out: FloatArray = np.einsum("kjn,jn->kj", self.states(y, u), self.C) + self.c0
        return out

    def predict_ahead(self, y: ArrayLike, u: ArrayLike, horizon: int) -> FloatArray:
        """H-step-ahead predictions p (T, 4): p[k] = yhat(k | k-H), the model run on its own
        output for H-1 steps from the measured state (u known); NaN for k < H."""
        return predict_ahead_states(
            self.states(y, u),
            np.asarray(u, dtype=np.float64),
            self.A,
            self.B_u,
            self.B_y,
            self.C,
            self.c0,
            self.d,
            horizon,
        )


def _check_series(y: FloatArray, u: FloatArray) -> None:
    if y.ndim != 2 or y.shape[1] != N_JOINTS or y.shape[0] < 1:
        raise ValueError(f"y must have shape (T >= 1, 4), got {y.shape}")
    if u.shape != y.shape:
        raise ValueError(f"u must have the shape of y {y.shape}, got {u.shape}")


# --- the fuzzy corrector ------------------------------------------------------------------


class FuzzyCorrector:
    """alpha_F * f_fuzzy(e, de) of eq. 16, with Table 3's Mamdani system.

    ``correction(e, de) = alpha_f * table3(clip(e * e_scale, +-0.1), clip(de * de_scale,
    +-1))`` per joint; e_scale and de_scale map a joint's error (m or rad) to the rule
    base's universes. alpha_f = 0 on a joint switches the corrector off there.
    """

    def __init__(
        self,
        e_scale: ArrayLike,
        de_scale: ArrayLike,
        alpha_f: ArrayLike,
        system: MamdaniSystem | None = None,
    ) -> None:
        self.e_scale = _array(e_scale, (N_JOINTS,), "e_scale")
        self.de_scale = _array(de_scale, (N_JOINTS,), "de_scale")
        self.alpha_f = _array(alpha_f, (N_JOINTS,), "alpha_f")
        if np.any(self.e_scale <= 0.0) or np.any(self.de_scale <= 0.0):
            raise ValueError("e_scale, de_scale: must be positive")
        self.system = system if system is not None else table3_system()

    def __repr__(self) -> str:
        return (
            f"FuzzyCorrector(e_scale={self.e_scale.tolist()}, de_scale="
            f"{self.de_scale.tolist()}, alpha_f={self.alpha_f.tolist()})"
        )

    @classmethod
    def disabled(cls) -> FuzzyCorrector:
        """A corrector that adds nothing (alpha_f = 0)."""
        return cls(np.ones(N_JOINTS), np.ones(N_JOINTS), np.zeros(N_JOINTS))

    @property
    def enabled(self) -> NDArray[np.bool_]:
        """Per joint: does the corrector act (alpha_f != 0)?"""
        return np.asarray(self.alpha_f != 0.0)

    def correction(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """alpha_f * f_fuzzy for errors e and changes de of shape (..., 4)."""
        es = np.clip(np.asarray(e, dtype=np.float64) * self.e_scale, *TABLE3_ERROR_UNIVERSE)
        ds = np.clip(np.asarray(de, dtype=np.float64) * self.de_scale, *TABLE3_CHANGE_UNIVERSE)
        out: FloatArray = self.alpha_f * self.system.evaluate(es, ds)
        return out

    def correct(self, base: FloatArray, y: FloatArray) -> FloatArray:
        """Corrected one-step predictions (T, 4) from the base model's yhat (T, 4) and y.

        yhat_F[0] = base[0]; yhat_F[k+1] = base[k+1] + correction(e[k], e[k] - e[k-1]),
        e[k] = y[k] - yhat_F[k], e[-1] = e[0].
        """
        out = np.array(base, dtype=np.float64)
        if not np.any(self.enabled) or out.shape[0] < 2:
            return out
        e_prev = y[0] - out[0]
        for k in range(out.shape[0] - 1):
            e = y[k] - out[k]
            out[k + 1] += self.correction(e, e - e_prev)
            e_prev = e
        return out

    def simulate(self, base: StateSpaceModel, y: ArrayLike, u: ArrayLike) -> FloatArray:
        """One-step-ahead fuzzy-corrected predictions (T, 4) of `base` on measured y, u."""
        ys = np.asarray(y, dtype=np.float64)
        return self.correct(base.simulate(ys, u), ys)

    def predict_ahead(
        self, base: StateSpaceModel, y: ArrayLike, u: ArrayLike, horizon: int
    ) -> FloatArray:
        """H-step-ahead predictions (T, 4) of the fuzzy-corrected model, as
        `StateSpaceModel.predict_ahead`. The corrector acts on the first step (from the
        measured errors); on the H-1 free-run steps there is no measurement, hence no
        error, and f_fuzzy(0, 0) = 0 adds nothing."""
        ys = np.asarray(y, dtype=np.float64)
        us = np.asarray(u, dtype=np.float64)
        x = base.states(ys, us)
        one = np.einsum("kjn,jn->kj", x, base.C) + base.c0
        corr = self.correct(one, ys) - one
        return predict_ahead_states(
            x, us, base.A, base.B_u, base.B_y, base.C, base.c0, base.d, horizon, corr
        )


class Predictor:
    """One-step-ahead predictor run one step at a time (fuzzy-corrected if `fuzzy` given).

    ``reset(y0, u0)`` starts at the steady state; each ``update(y, u)`` takes y(k), u(k)
    and returns yhat(k+1); ``prediction`` holds the latest.
    """

    def __init__(self, model: StateSpaceModel, fuzzy: FuzzyCorrector | None = None) -> None:
        self.model = model
        self.fuzzy = fuzzy
        self.x = np.zeros((N_JOINTS, model.n_state))
        self.prediction = np.zeros(N_JOINTS)
        self._e_prev: FloatArray | None = None

    def reset(self, y0: ArrayLike, u0: ArrayLike) -> FloatArray:
        self.x = self.model.initial_state(y0, u0)
        self.prediction = self.model.output(self.x)
        self._e_prev = None
        return self.prediction

    def update(self, y: ArrayLike, u: ArrayLike) -> FloatArray:
        ys = np.asarray(y, dtype=np.float64)
        e = ys - self.prediction
        e_prev = e if self._e_prev is None else self._e_prev
        self.x = self.model.step(self.x, ys, u)
        pred = self.model.output(self.x)
        if self.fuzzy is not None:
            pred = pred + self.fuzzy.correction(e, e - e_prev)
        self._e_prev = e
        self.prediction = pred
        return pred


# --- the identified model and its file ----------------------------------------------------


@dataclass(eq=False)
class IdentifiedModel:
    """The three models of section 2.2, as identified, with their validation fits.

    `validation`: ``{"horizon_steps": H, "definition": ..., "held_out": {...},
    "transfer": [...]}``, each fit block ``{"samples": N, "fits": {kind: {"nrmse_1":
    {joint: v}, "nrmse_h": {joint: v}}}}``. `meta`: how it was made (command, source
    bags, options).
    """

    arx: StateSpaceModel
    arx_laguerre: StateSpaceModel
    fuzzy: FuzzyCorrector
    dt: float
    validation: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.arx.kind != "arx" or self.arx_laguerre.kind != "arx_laguerre":
            raise ValueError("arx / arx_laguerre: models of the wrong kind")
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise ValueError(f"dt: must be positive, got {self.dt}")

    def predictor(self, kind: str = "fuzzy_arx_laguerre") -> Predictor:
        """A step-by-step predictor of one of MODEL_KINDS."""
        if kind == "arx":
            return Predictor(self.arx)
        if kind == "arx_laguerre":
            return Predictor(self.arx_laguerre)
        if kind == "fuzzy_arx_laguerre":
            return Predictor(self.arx_laguerre, self.fuzzy)
        raise ValueError(f"unknown model kind {kind!r}; have {MODEL_KINDS}")

    def simulate(self, y: ArrayLike, u: ArrayLike, kind: str = "fuzzy_arx_laguerre") -> FloatArray:
        """One-step-ahead predictions (T, 4) of one of MODEL_KINDS on measured y, u."""
        if kind == "arx":
            return self.arx.simulate(y, u)
        if kind == "arx_laguerre":
            return self.arx_laguerre.simulate(y, u)
        if kind == "fuzzy_arx_laguerre":
            return self.fuzzy.simulate(self.arx_laguerre, y, u)
        raise ValueError(f"unknown model kind {kind!r}; have {MODEL_KINDS}")

    def predict_ahead(
        self, y: ArrayLike, u: ArrayLike, horizon: int, kind: str = "fuzzy_arx_laguerre"
    ) -> FloatArray:
        """H-step-ahead predictions (T, 4) of one of MODEL_KINDS (NaN for k < H)."""
        if kind == "arx":
            return self.arx.predict_ahead(y, u, horizon)
        if kind == "arx_laguerre":
            return self.arx_laguerre.predict_ahead(y, u, horizon)
        if kind == "fuzzy_arx_laguerre":
            return self.fuzzy.predict_ahead(self.arx_laguerre, y, u, horizon)
        raise ValueError(f"unknown model kind {kind!r}; have {MODEL_KINDS}")


def default_model_path() -> Path:
    """The installed share/sinus_fdi_observer/config/model.yaml, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = (
            Path(get_package_share_directory("sinus_fdi_observer")) / "config" / "model.yaml"
        )
        if installed.is_file():
            return installed
    except Exception:  # not installed, or no ament index: use the source tree
        pass
    return Path(__file__).resolve().parent.parent / "config" / "model.yaml"


def _plain(value: Any) -> Any:
    """Numpy values and tuples as plain YAML-able Python values."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def model_to_mapping(model: IdentifiedModel) -> dict[str, Any]:
    """The YAML content of a model (plain lists and numbers)."""
    arx = model.arx.params
    lag = model.arx_laguerre.params
    assert isinstance(arx, ArxParams) and isinstance(lag, LaguerreParams)
    out: dict[str, Any] = _plain(
        {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "dt": float(model.dt),
            "joints": list(JOINT_NAMES),
            "arx": {
                "orders": {"na": arx.na, "nb": arx.nb},
                "joints": {
                    name: {"a": arx.a[j], "b": arx.b[j], "c": float(arx.c[j])}
                    for j, name in enumerate(JOINT_NAMES)
                },
            },
            "arx_laguerre": {
                "orders": {"na": lag.na, "nb": lag.nb},
                "joints": {
                    name: {
                        "zeta_a": float(lag.zeta_a[j]),
                        "zeta_b": float(lag.zeta_b[j]),
                        "g_a": lag.g_a[j],
                        "g_b": lag.g_b[j],
                        "c": float(lag.c[j]),
                    }
                    for j, name in enumerate(JOINT_NAMES)
                },
            },
            "fuzzy_arx_laguerre": {
                "e_scale": model.fuzzy.e_scale,
                "de_scale": model.fuzzy.de_scale,
                "alpha_f": model.fuzzy.alpha_f,
            },
            "validation": model.validation,
            "meta": model.meta,
        }
    )
    return out


def _fit_lines(block: Mapping[str, Any], indent: str) -> list[str]:
    fits = block.get("fits", {}) if isinstance(block, Mapping) else {}
    lines = [f"{indent}{'model':<20}{'fit':<9}" + "".join(f"{n:>13}" for n in JOINT_NAMES)]
    for kind in MODEL_KINDS:
        for key in ("nrmse_1", "nrmse_h"):
            values = fits.get(kind, {}).get(key, {})
            row = "".join(
                f"{values[n]:>13.4f}" if isinstance(values.get(n), float) else f"{'-':>13}"
                for n in JOINT_NAMES
            )
            lines.append(f"{indent}{kind:<20}{key:<9}{row}")
    return lines


def model_header(model: IdentifiedModel) -> str:
    """The header comment of a model file: how it was made, orders, poles, fits."""
    arx = model.arx.params
    lag = model.arx_laguerre.params
    assert isinstance(arx, ArxParams) and isinstance(lag, LaguerreParams)
    meta = model.meta
    lines = [
        "Identified models of the sinus slave (paper section 2.2): ARX, ARX-Laguerre and",
        "fuzzy ARX-Laguerre, per joint, output = joint position y_j [m | rad], inputs = the",
        "four motor torque commands u [N*m] (/slave/servo_jf effort), sample time dt.",
        "Made by sinus_fdi_observer.identify (do not edit by hand; regenerate instead).",
    ]
    if meta.get("command"):
        lines.append(f"Command: {meta['command']}")
    for label, bags_key, runs_key in (
        ("Source bag", "source_bags", "source_runs"),
        ("Transfer (evaluation only) bag", "transfer_bags", "transfer_runs"),
    ):
        runs = list(meta.get(runs_key, []))
        for i, bag in enumerate(meta.get(bags_key, [])):
            what = f" ({runs[i]})" if i < len(runs) and runs[i] else ""
            lines.append(f"{label}: {bag}{what}")
    if "validation_fraction" in meta:
        lines.append(
            f"Training: the first {1 - float(meta['validation_fraction']):.0%} of each bag "
            f"(after {meta.get('skip_s', 0)} s skipped); validation: the last "
            f"{float(meta['validation_fraction']):.0%} (held out)."
        )
    lines.append(f"ARX orders: na = {arx.na}, nb = {arx.nb}.")
    lines.append(f"ARX-Laguerre orders: na = {lag.na} (output bank), nb = {lag.nb} (input banks).")
    lines.append("Laguerre poles per joint (zeta_a output bank, zeta_b input banks):")
    for j, name in enumerate(JOINT_NAMES):
        lines.append(f"  {name:<12} zeta_a = {lag.zeta_a[j]:.4f}  zeta_b = {lag.zeta_b[j]:.4f}")
    fz = model.fuzzy
    lines.append(
        "Fuzzy corrector alpha_F per joint: "
        + ", ".join(f"{n} {a:.4g}" for n, a in zip(JOINT_NAMES, fz.alpha_f, strict=True))
        + ("  (0 = off: no gain on validation data)" if not np.all(fz.enabled) else "")
    )
    val = model.validation
    horizon = val.get("horizon_steps", DEFAULT_HORIZON)
    lines.append(
        "Validation fits. " + NRMSE_DEFINITION.replace("H steps", f"H = {horizon} steps") + "."
    )
    held = val.get("held_out")
    if isinstance(held, Mapping):
        lines.append(f"Held-out validation data ({held.get('samples', '?')} samples):")
        lines.extend(_fit_lines(held, "  "))
    for block in val.get("transfer", []) or []:
        if isinstance(block, Mapping):
            lines.append(
                f"Transfer to {block.get('bag', '?')} ({block.get('samples', '?')} samples):"
            )
            lines.extend(_fit_lines(block, "  "))
    return "".join(f"# {line}".rstrip() + "\n" for line in lines)


def save_model(model: IdentifiedModel, path: str | os.PathLike[str]) -> None:
    """Write `model` as YAML (header comment + plain lists) to `path`."""
    text = model_header(model) + yaml.safe_dump(
        model_to_mapping(model), sort_keys=False, default_flow_style=None, width=100
    )
    Path(path).write_text(text, encoding="utf-8")


# --- loading ------------------------------------------------------------------------------


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, problem: str) -> ModelError:
        return ModelError(self.source, key, problem)

    def mapping(self, parent: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
        if key not in parent:
            raise self.fail(where, "missing key")
        value = parent[key]
        if not isinstance(value, Mapping):
            raise self.fail(where, f"must be a mapping, got {type(value).__name__}")
        return value

    def number(self, parent: Mapping[str, Any], key: str, where: str) -> float:
        if key not in parent:
            raise self.fail(where, "missing key")
        value = parent[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            hint = " (YAML reads 1.0e5 as text: write 1.0e+5)" if isinstance(value, str) else ""
            raise self.fail(where, f"must be a number, got {value!r}{hint}")
        if not math.isfinite(float(value)):
            raise self.fail(where, f"must be finite, got {value!r}")
        return float(value)

    def integer(self, parent: Mapping[str, Any], key: str, where: str, low: int) -> int:
        if key not in parent:
            raise self.fail(where, "missing key")
        value = parent[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.fail(where, f"must be an integer >= {low}, got {value!r}")
        return int(value)

    def array(
        self, parent: Mapping[str, Any], key: str, where: str, shape: tuple[int, ...]
    ) -> FloatArray:
        if key not in parent:
            raise self.fail(where, "missing key")
        value = parent[key]
        try:
            out = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(where, f"must be a list of numbers of shape {shape}") from None
        if out.shape != shape or _has_non_numbers(value):
            raise self.fail(where, f"must be a list of numbers of shape {shape}, got {value!r}")
        if not np.all(np.isfinite(out)):
            raise self.fail(where, "must be finite")
        return out

    def orders(self, section: Mapping[str, Any], name: str) -> tuple[int, int]:
        orders = self.mapping(section, "orders", f"{name}.orders")
        return (
            self.integer(orders, "na", f"{name}.orders.na", 1),
            self.integer(orders, "nb", f"{name}.orders.nb", 1),
        )

    def joints(self, section: Mapping[str, Any], name: str) -> list[Mapping[str, Any]]:
        joints = self.mapping(section, "joints", f"{name}.joints")
        unknown = sorted(set(joints) - set(JOINT_NAMES))
        if unknown:
            raise self.fail(f"{name}.joints.{unknown[0]}", f"unknown joint (have {JOINT_NAMES})")
        return [self.mapping(joints, j, f"{name}.joints.{j}") for j in JOINT_NAMES]


def _has_non_numbers(value: Any) -> bool:
    if isinstance(value, list | tuple):
        return any(_has_non_numbers(v) for v in value)
    return isinstance(value, bool) or not isinstance(value, int | float)


def model_from_mapping(data: Any, source: str | os.PathLike[str] = "<mapping>") -> IdentifiedModel:
    """An IdentifiedModel from the YAML layout of `save_model`; ModelError naming the key."""
    r = _Reader(os.fspath(source))
    if not isinstance(data, Mapping):
        raise r.fail("<top level>", "must be a mapping (a model file made by identify)")
    if data.get("format") != MODEL_FORMAT:
        raise r.fail("format", f"must be {MODEL_FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") != MODEL_VERSION:
        raise r.fail("version", f"must be {MODEL_VERSION}, got {data.get('version')!r}")
    if list(data.get("joints", [])) != list(JOINT_NAMES):
        raise r.fail("joints", f"must be {list(JOINT_NAMES)}, got {data.get('joints')!r}")
    dt = r.number(data, "dt", "dt")
    if dt <= 0.0:
        raise r.fail("dt", f"must be positive, got {dt}")

    arx_sec = r.mapping(data, "arx", "arx")
    na, nb = r.orders(arx_sec, "arx")
    a, b, c = [], [], []
    for name, joint in zip(JOINT_NAMES, r.joints(arx_sec, "arx"), strict=True):
        w = f"arx.joints.{name}"
        a.append(r.array(joint, "a", f"{w}.a", (na,)))
        b.append(r.array(joint, "b", f"{w}.b", (N_JOINTS, nb)))
        c.append(r.number(joint, "c", f"{w}.c"))
    arx = StateSpaceModel(ArxParams(np.array(a), np.array(b), np.array(c)))

    lag_sec = r.mapping(data, "arx_laguerre", "arx_laguerre")
    na, nb = r.orders(lag_sec, "arx_laguerre")
    za: list[float] = []
    zb: list[float] = []
    ga, gb, cl = [], [], []
    for name, joint in zip(JOINT_NAMES, r.joints(lag_sec, "arx_laguerre"), strict=True):
        w = f"arx_laguerre.joints.{name}"
        for key, dest in (("zeta_a", za), ("zeta_b", zb)):
            z = r.number(joint, key, f"{w}.{key}")
            if not 0.0 <= z < 1.0:
                raise r.fail(f"{w}.{key}", f"a Laguerre pole must lie in [0, 1), got {z}")
            dest.append(z)
        ga.append(r.array(joint, "g_a", f"{w}.g_a", (na,)))
        gb.append(r.array(joint, "g_b", f"{w}.g_b", (N_JOINTS, nb)))
        cl.append(r.number(joint, "c", f"{w}.c"))
    lag = StateSpaceModel(
        LaguerreParams(np.array(za), np.array(zb), np.array(ga), np.array(gb), np.array(cl))
    )

    fz_sec = r.mapping(data, "fuzzy_arx_laguerre", "fuzzy_arx_laguerre")
    scales = {}
    for key in ("e_scale", "de_scale", "alpha_f"):
        scales[key] = r.array(fz_sec, key, f"fuzzy_arx_laguerre.{key}", (N_JOINTS,))
        if key != "alpha_f" and np.any(scales[key] <= 0.0):
            raise r.fail(f"fuzzy_arx_laguerre.{key}", "must be positive")
    fuzzy = FuzzyCorrector(scales["e_scale"], scales["de_scale"], scales["alpha_f"])

    validation = data.get("validation", {})
    if not isinstance(validation, Mapping):
        raise r.fail("validation", "must be a mapping")
    meta = data.get("meta", {})
    if not isinstance(meta, Mapping):
        raise r.fail("meta", "must be a mapping")
    return IdentifiedModel(arx, lag, fuzzy, dt, dict(validation), dict(meta))


def load_model(path: str | os.PathLike[str] | None = None) -> IdentifiedModel:
    """Read a model file (default: `default_model_path()`).

    Raises ModelError (naming the file and the key) for invalid YAML and for a missing,
    mistyped or ill-shaped entry; OSError if the file cannot be read.
    """
    source = Path(path) if path is not None else default_model_path()
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ModelError(source, "<file>", "no such model file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ModelError(source, "<yaml>", f"not valid YAML: {describe(exc)}") from exc
    return model_from_mapping(data, source)


def fit_table(block: Mapping[str, Any]) -> str:
    """A printable table of one validation block's fits (rows model x measure)."""
    return "\n".join(_fit_lines(block, ""))


def joint_dict(values: Sequence[float] | FloatArray) -> dict[str, float]:
    """{joint name: float} of a (4,) vector."""
    return {n: float(v) for n, v in zip(JOINT_NAMES, values, strict=True)}
