"""Fault observers on the identified model: FLO, RFLO, T-S fuzzy RFLO, and the momentum observer.

All four estimate, per joint, an additive fault torque ``delta`` (motor N*m, the paper's
fault estimate) from the position encoder and the torque that drives the joint. They run
one step per measurement: ``step(y, v, u, torque_z)`` takes the encoder reading y(k) and
velocity v(k), the torques u(k-1) that acted during the step that led to y(k), and the
torque channel's normalised magnitude (the T-S rules need it).

Reading of the paper's eqs. 17-27 (DESIGN.md §5, docs/architecture.md):

- The model is the identified ARX / ARX-Laguerre state-space form (`model.py`),
  ``x(k+1) = A x + B_u u + B_y y + d``, ``yhat = C x + c0``. Inside an observer the
  measured y is replaced by the estimate (the paper's ``alpha_Y Yhat``), so the model runs
  as ``x(k+1) = F x + B_u (u + delta e_j) + B_y c0 + d`` with ``F = A + B_y C``, plus the
  correction ``K_x (Y - Yhat)`` (the paper's ``alpha_P (Y - Yhat)`` terms).
- FLO (eqs. 17-18): the fault estimate integrates the output error,
  ``delta(k+1) = delta(k) + K_d (Y - Yhat)``; ``K_d`` includes the paper's ``I^{-1}``
  scaling (output error back to torque). The gains (K_x, K_d) are the steady-state
  Kalman gains of the model augmented with a random-walk fault, so they follow from the
  noise levels instead of being hand-tuned per joint.
- RFLO (eqs. 20-22): adds the variable-structure term
  ``kappa |e|^0.5 sgn(e)`` to the fault update (e normalised by the position threshold,
  then scaled back by K_d so kappa is dimensionless).
- T-S fuzzy RFLO (eqs. 24-27): the fault update gain is blended by T-S rules on the two
  residual channels (position and torque, as multiples of their thresholds): "position
  high and torque high" is the actuator pattern and speeds the estimate up (alpha_1),
  "position high, torque near zero" is the encoder pattern and holds it (alpha_2, an
  encoder jump must not be read as a torque), "position near zero, torque high" is the
  torque-sensor pattern (alpha_3), and both near zero is normal operation (no extra gain).
- GMO: the generalized-momentum observer of De Luca and Mattone (ICRA 2003) on the nominal
  physical model (eq. 3), the industrial baseline. It needs no identified model; its
  residual is the estimated fault torque itself.

The fuzzy ARX-Laguerre corrector (eq. 16) is applied to the output estimate when the model
in use has one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import scipy.linalg

from sinus_common.joints import N_JOINTS
from sinus_fdi_observer.kernels import (
    KIND_FLO,
    KIND_RFLO,
    KIND_TS_RFLO,
    observer_step,
    rule_weights,
)
from sinus_robot_sim.dynamics import PlantParams, dynamics_terms

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

OBSERVERS = ("flo", "rflo", "ts_rflo", "gmo")
OFFSET_GAIN = 0.01  # per step: how fast an identified encoder offset may change
VS_LAYER = 1.0  # boundary layer of the variable-structure term, in residual thresholds

#: The model-based kinds as `kernels.observer_step` takes them.
_KINDS = {"flo": KIND_FLO, "rflo": KIND_RFLO, "ts_rflo": KIND_TS_RFLO}


class StateSpaceModel(Protocol):
    """The stacked per-joint model of `model.py` (only what the observers need)."""

    A: FloatArray  # (4, n, n)
    B_u: FloatArray  # (4, n, 4)
    B_y: FloatArray  # (4, n)
    C: FloatArray  # (4, n)
    d: FloatArray  # (4, n)
    c0: FloatArray  # (4,)

    def initial_state(self, y0: FloatArray, u0: FloatArray) -> FloatArray: ...


class OutputCorrector(Protocol):
    def correction(self, e: FloatArray, de: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class ObserverGains:
    """Noise levels the Kalman design of the FLO family starts from, per joint.

    ``encoder_std``: measurement noise [m, rad]; ``model_std``: per-step model error of the
    position [m, rad]; ``fault_rate``: how fast a fault torque may change [N*m/s]; with
    ``dt`` these give the covariances R, Q_x and Q_delta.
    """

    encoder_std: FloatArray
    model_std: FloatArray
    fault_rate: FloatArray
    kappa: float = 0.3  # RFLO variable-structure gain (dimensionless)
    # T-S rules' fault-rate multipliers: actuator, encoder, torque-sensor pattern
    ts_alpha: tuple[float, float, float] = (30.0, 0.01, 30.0)
    ts_sharpness: float = 6.0  # slope of the T-S memberships around the threshold


@dataclass
class ObserverOutput:
    """One step of an observer, every field (4,)."""

    residual: FloatArray  # Y - Yhat before the update (eq. 29) [m, rad]; GMO: = fault
    position: FloatArray  # updated position estimate [m, rad]
    velocity: FloatArray  # velocity estimate [m/s, rad/s]
    fault: FloatArray  # fault torque estimate [N*m, motor side]


def _kalman_gains(
    model: StateSpaceModel, gains: ObserverGains, dt: float, rate_factor: float = 1.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per joint: F (4,n,n), the state gains K_x (4,n) and the fault gains K_d (4,)."""
    n = model.A.shape[1]
    f_all = model.A + model.B_y[:, :, None] * model.C[:, None, :]
    k_x = np.zeros((N_JOINTS, n))
    k_d = np.zeros(N_JOINTS)
    for j in range(N_JOINTS):
        a_aug = np.zeros((n + 1, n + 1))
        a_aug[:n, :n] = f_all[j]
        a_aug[:n, n] = model.B_u[j, :, j]
        a_aug[n, n] = 1.0
        c_aug = np.zeros((1, n + 1))
        c_aug[0, :n] = model.C[j]
        # Model error enters the state along the output direction (C^+), so Q_x is
        # expressed in output units whatever the realisation's state coordinates are.
        c_pinv = np.linalg.pinv(model.C[j][None, :])
        q_x = (c_pinv @ c_pinv.T) * gains.model_std[j] ** 2 + np.eye(n) * 1e-18
        q = np.zeros((n + 1, n + 1))
        q[:n, :n] = q_x
        q[n, n] = (rate_factor * gains.fault_rate[j] * dt) ** 2
        r = np.array([[gains.encoder_std[j] ** 2]])
        p = scipy.linalg.solve_discrete_are(a_aug.T, c_aug.T, q, r)
        k = p @ c_aug.T / float((c_aug @ p @ c_aug.T + r)[0, 0])
        k_x[j] = k[:n, 0]
        k_d[j] = k[n, 0]
    return f_all, k_x, k_d


class ModelObserver:
    """FLO, RFLO or T-S fuzzy RFLO on the identified model (see the module docstring)."""

    def __init__(
        self,
        kind: str,
        model: StateSpaceModel,
        gains: ObserverGains,
        dt: float,
        *,
        corrector: OutputCorrector | None = None,
        residual_scale: FloatArray | None = None,
    ) -> None:
        if kind not in ("flo", "rflo", "ts_rflo"):
            raise ValueError(f"observer kind '{kind}' is not one of flo, rflo, ts_rflo")
        self.kind = kind
        self.model = model
        self.gains = gains
        self.dt = dt
        self.corrector = corrector
        enabled = getattr(corrector, "alpha_f", None)
        self._corrects = corrector is not None and (
            enabled is None or bool(np.any(np.asarray(enabled) != 0.0))
        )
        self.residual_scale = np.ascontiguousarray(
            residual_scale if residual_scale is not None else 5.0 * np.asarray(gains.encoder_std),
            dtype=np.float64,
        )
        self.F, self.K_x, self.K_d = _kalman_gains(model, gains, dt)
        # T-S fuzzy RFLO: one local observer per rule (normal, actuator, encoder, torque
        # sensor), each a Kalman design with its own fault rate; the rules' weights blend
        # their gains (eqs. 24-27: alpha_1..3 of the rules scale the fault estimate's gain).
        if kind == "ts_rflo":
            factors = (1.0, *gains.ts_alpha)
            sets = [_kalman_gains(model, gains, dt, f) for f in factors]
            self.rule_K_x = np.stack([k_x for _, k_x, _ in sets])  # (4 rules, 4, n)
            self.rule_K_d = np.stack([k_d for _, _, k_d in sets])  # (4 rules, 4)
        self.const = model.B_y * model.c0[:, None] + model.d
        self._b_own = np.stack([model.B_u[j, :, j] for j in range(N_JOINTS)])
        # What `kernels.observer_step` takes before the observer's state, contiguous.
        n = model.A.shape[1]
        rule_k_x = self.rule_K_x if kind == "ts_rflo" else np.zeros((0, N_JOINTS, n))
        rule_k_d = self.rule_K_d if kind == "ts_rflo" else np.zeros((0, N_JOINTS))
        self._kernel_args: tuple[Any, ...] = (
            _KINDS[kind],
            *(
                np.ascontiguousarray(a, dtype=np.float64)
                for a in (
                    self.F,
                    model.B_u,
                    self._b_own,
                    self.const,
                    model.C,
                    model.c0,
                    self.K_x,
                    self.K_d,
                    rule_k_x,
                    rule_k_d,
                )
            ),
            float(gains.kappa),
            float(gains.ts_sharpness),
            VS_LAYER,
            OFFSET_GAIN,
            float(dt),
        )
        self.x = np.zeros_like(model.d)
        self.fault = np.zeros(N_JOINTS)
        self.e_prev = np.zeros(N_JOINTS)
        self.correction = np.zeros(N_JOINTS)
        self.position = np.zeros(N_JOINTS)
        # Encoder faults identified by the diagnosis: the reading's offset is removed before
        # it corrects the state, and the offset itself follows slowly (a random-walk
        # sensor-fault model, gain OFFSET_GAIN per step).
        self.sensor_hold = np.zeros(N_JOINTS, dtype=bool)
        self.sensor_offset = np.zeros(N_JOINTS)

    def start(self, y0: FloatArray, v0: FloatArray, u0: FloatArray) -> None:
        """`plugins.ObserverBank.start`: the model's state from the reading and torque."""
        self.reset(y0, u0)

    def reset(self, y0: FloatArray, u0: FloatArray) -> None:
        self.x = self.model.initial_state(np.asarray(y0, float), np.asarray(u0, float)).copy()
        self.fault = np.zeros(N_JOINTS)
        self.e_prev = np.zeros(N_JOINTS)
        self.correction = np.zeros(N_JOINTS)
        self.position = np.einsum("jn,jn->j", self.model.C, self.x) + self.model.c0

    def _propagate(self, x: FloatArray, u: FloatArray, fault: FloatArray) -> FloatArray:
        drive = self.model.B_u @ u + self._b_own * fault[:, None]
        result: FloatArray = (self.F @ x[:, :, None])[:, :, 0] + drive + self.const
        return result

    def ts_weights(
        self, position_z: FloatArray, torque_z: FloatArray, torque_raw_z: FloatArray
    ) -> FloatArray:
        """T-S rule weights (4 joints, 4 rules): [normal, actuator, encoder, torque sensor].

        Inputs in multiples of their thresholds: the position residual (P), the torque
        channel (T) and the part of it the fault estimates do not explain yet (U). Rules:
        P high and T high: a torque-side fault moves the joint (actuator, alpha_1);
        P high and T low: the encoder jumped (alpha_2, hold the estimate); P low and U high:
        the torque sensor disagrees before the joint has moved (alpha_3); P low and U low:
        normal. The weights sum to one.
        """
        out = np.empty((4, N_JOINTS))
        rule_weights(
            np.ascontiguousarray(position_z, dtype=np.float64),
            np.ascontiguousarray(torque_raw_z, dtype=np.float64),
            np.ascontiguousarray(torque_z, dtype=np.float64),
            float(self.gains.ts_sharpness),
            out,
        )
        return out.T.copy()

    def step(
        self,
        y: FloatArray,
        v: FloatArray,
        u: FloatArray,
        torque_z: FloatArray,
        torque_raw_z: FloatArray | None = None,
    ) -> ObserverOutput:
        """One step on the encoder reading y(k), the torque u(k-1) that drove the step
        to it and the T-S inputs (torque_raw_z None: torque_z for both); v(k) is not
        used (the velocity is the estimate's difference). Compiled
        (`kernels.observer_step`)."""
        torque_z = np.ascontiguousarray(torque_z, dtype=np.float64)
        raw_z = (
            torque_z
            if torque_raw_z is None
            else np.ascontiguousarray(torque_raw_z, dtype=np.float64)
        )
        x_next = np.empty_like(self.x)
        rows = np.empty((5, N_JOINTS))
        inputs = (
            np.ascontiguousarray(y, dtype=np.float64),
            np.ascontiguousarray(u, dtype=np.float64),
        )
        args: tuple[Any, ...] = (
            *self._kernel_args,
            *self.kernel_state(),
            *inputs,
            torque_z,
            raw_z,
            x_next,
            rows,
        )
        observer_step(*args)
        return self.advance(x_next, rows)

    def kernel_state(
        self,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, BoolArray, FloatArray, FloatArray]:
        """The state `kernels.observer_step` takes after the model (`_kernel_args`)."""
        return (
            self.x,
            self.fault,
            self.correction,
            self.position,
            self.sensor_hold,
            self.sensor_offset,
            self.residual_scale,
        )

    def advance(self, x_next: FloatArray, rows: FloatArray) -> ObserverOutput:
        """Take the step `kernels.observer_step` computed (next state (4, n), rows
        [residual, fault, position, velocity, offset] (5, 4)), and the corrector's
        correction for the next step; the step's output."""
        e, fault, position, velocity, offset = rows
        if self.corrector is not None and self._corrects:
            self.correction = np.ascontiguousarray(
                self.corrector.correction(e, e - self.e_prev), dtype=np.float64
            )
        self.x, self.fault, self.e_prev, self.position = x_next, fault, e, position
        self.sensor_offset = offset
        return ObserverOutput(e, position.copy(), velocity, fault.copy())

    def steps_with(self, other: ModelObserver) -> bool:
        """Whether `step_together` can step this observer and `other` as one (one kind,
        one model, one set of gains, one period)."""
        return (
            other.kind == self.kind
            and other.model is self.model
            and other.gains is self.gains
            and other.dt == self.dt
        )


def step_together(
    observers: Sequence[ModelObserver],
    ys: Sequence[FloatArray],
    us: Sequence[FloatArray],
    torque_z: FloatArray,
    torque_raw_z: FloatArray | None = None,
) -> list[ObserverOutput]:
    """One `ModelObserver.step` of each observer (encoder reading ys[i], driving torque
    us[i]; the T-S inputs shared): since the steps are compiled, a loop of them (it
    stepped a numpy stack once, for speed). The observers must be of one kind on one
    model with one set of gains (`steps_with`), as the residual bank's O_u and O_tau
    are.
    """
    return [
        o.step(y, y, u, torque_z, torque_raw_z) for o, y, u in zip(observers, ys, us, strict=True)
    ]


_TERMS_CACHE: dict[tuple[bytes, bytes, int], tuple[FloatArray, ...]] = {}


def _terms(q: FloatArray, v: FloatArray, params: PlantParams) -> tuple[FloatArray, ...]:
    """dynamics_terms, remembered for the last few states: the bank's two momentum
    observers evaluate the same measured states."""
    key = (q.tobytes(), v.tobytes(), id(params))
    hit = _TERMS_CACHE.get(key)
    if hit is None:
        if len(_TERMS_CACHE) > 8:
            _TERMS_CACHE.clear()
        hit = _TERMS_CACHE[key] = dynamics_terms(q, v, params)
    return hit


class MomentumObserver:
    """Generalized-momentum residual (De Luca and Mattone 2003) on eq. 3's nominal model.

    ``p = I(q) qd``; ``r(k) = K_O (p(k) - p(0) - sum dt (F_c u + dI/dt qd - N - G + r))``
    estimates the generalized fault force; returned in motor torque (F_c^{-1} r). The
    measured velocity is used as is (no estimated state), which is what makes it cheap and
    popular, and blind to faults that leave the momentum balance intact.
    """

    kind = "gmo"

    def __init__(self, nominal: PlantParams, dt: float, bandwidth_hz: float = 20.0) -> None:
        self.params = nominal
        self.dt = dt
        self.k_o = 2.0 * np.pi * bandwidth_hz
        self.p0 = np.zeros(N_JOINTS)
        self.integral = np.zeros(N_JOINTS)
        self.r = np.zeros(N_JOINTS)
        self.inertia_prev: FloatArray | None = None
        self.fault = np.zeros(N_JOINTS)
        self.residual_scale = np.ones(N_JOINTS)

    def start(self, y0: FloatArray, v0: FloatArray, u0: FloatArray) -> None:
        """`plugins.ObserverBank.start`: the momentum from the reading and velocity."""
        self.reset(y0, v0)

    def reset(self, y0: FloatArray, v0: FloatArray) -> None:
        inertia, _, _, _ = dynamics_terms(y0, v0, self.params)
        self.p0 = inertia @ np.asarray(v0, float)
        self.integral = np.zeros(N_JOINTS)
        self.r = np.zeros(N_JOINTS)
        self.inertia_prev = inertia
        self.fault = np.zeros(N_JOINTS)
        self.q_prev = np.asarray(y0, float).copy()
        self.v_prev = np.asarray(v0, float).copy()

    def step(
        self, y: FloatArray, v: FloatArray, u: FloatArray, *_ts_inputs: FloatArray | None
    ) -> ObserverOutput:
        """`ModelObserver.step` for the momentum balance: the T-S inputs (torque_z,
        torque_raw_z) are taken and not used."""
        # The balance over the step k-1 -> k uses the state at k-1 and the torque u(k-1).
        inertia_prev, velocity_prev, gravity_prev, fc_prev = _terms(
            self.q_prev, self.v_prev, self.params
        )
        y = np.asarray(y, dtype=float)
        v = np.asarray(v, dtype=float)
        inertia = _terms(y, v, self.params)[0]
        inertia_dot = (inertia - inertia_prev) / self.dt
        rate = fc_prev @ u + inertia_dot @ self.v_prev - velocity_prev - gravity_prev
        self.integral = self.integral + self.dt * (rate + self.r)
        momentum = inertia @ np.asarray(v, float)
        self.r = self.k_o * (momentum - self.p0 - self.integral)
        # r is the fault as a generalized force acting with the motors; report it as the
        # motor torque that would produce it.
        self.fault = np.asarray(np.linalg.solve(fc_prev, self.r), dtype=np.float64)
        self.q_prev = np.asarray(y, float).copy()
        self.v_prev = np.asarray(v, float).copy()
        return ObserverOutput(
            self.fault.copy(), self.q_prev.copy(), self.v_prev.copy(), self.fault.copy()
        )
