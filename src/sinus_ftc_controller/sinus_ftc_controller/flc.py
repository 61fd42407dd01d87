"""Classical feedback-linearization control, paper eq. 33.

Computed torque on the nominal model with PID on the joint error:

    F_c(q) tau = I(q) (qdd_d + K_p e + K_d de + K_i sum(e) dt) + N(q, qd) + G(q),
    e = q_d - q,

which is eq. 33 with the paper's signs arranged so that e is the tracking error (the
paper writes the same law with e = Y - Y_hat and a leading minus). The model terms are
the plant's own functions (sinus_robot_sim.dynamics) evaluated with the nominal
parameters, so the controller's model is never the true one.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sinus_common.joints import N_JOINTS
from sinus_robot_sim.dynamics import PlantParams, dynamics_terms


def _vector_solver() -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """np.linalg.solve's own gufunc for one right-hand side: the same LAPACK solve, the
    same numbers, without the wrapper's checks, which cost more than the 4x4 solve
    itself. F_c is upper triangular with a positive diagonal, never singular."""
    try:
        from numpy.linalg import _umath_linalg

        solver: Callable[[np.ndarray, np.ndarray], np.ndarray] = _umath_linalg.solve1
    except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
        solver = np.linalg.solve
    return solver


_solve_vector = _vector_solver()


def _vector(name: str, value: object) -> np.ndarray:
    out = np.asarray(value, dtype=float)
    if out.shape != (N_JOINTS,) or not np.all(np.isfinite(out)):
        raise ValueError(f"FLC config: {name} must be {N_JOINTS} finite numbers, got {value!r}")
    return out


@dataclass(frozen=True)
class FlcConfig:
    """Gains per joint (order: translation, rotation, deflection, gripper).

    kp [1/s^2], kd [1/s], ki [1/s^3] act on the joint error in joint units, so one set
    of gains gives every joint the same closed-loop poles after linearization.
    `integral_limit` bounds the integral of the error (anti-windup) in joint units * s.
    """

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray
    torque_limit: np.ndarray
    integral_limit: np.ndarray = field(default_factory=lambda: np.full(N_JOINTS, 0.05))

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "ki", "torque_limit", "integral_limit"):
            value = _vector(name, getattr(self, name))
            if np.any(value < 0.0):
                raise ValueError(f"FLC config: {name} must not be negative, got {value}")
            object.__setattr__(self, name, value)

    def with_gains_scaled(self, factor: np.ndarray) -> FlcConfig:
        """These gains times `factor` per joint (limits unchanged), as
        ``dataclasses.replace(self, kp=kp * factor, ...)`` gives them, without checking
        them again: `factor` must be non-negative and finite (the adaptive law's gain scale),
        so the scaled gains stay valid. Called every control period, where the checks
        would cost more than the law."""
        scaled = copy.copy(self)
        object.__setattr__(scaled, "kp", self.kp * factor)
        object.__setattr__(scaled, "kd", self.kd * factor)
        object.__setattr__(scaled, "ki", self.ki * factor)
        return scaled

    @staticmethod
    def from_poles(
        natural_frequency_hz: float, torque_limit: np.ndarray, *, integral_ratio: float = 0.2
    ) -> FlcConfig:
        """Gains that put the linearized error dynamics at a triple pole.

        (s + w)^3 = s^3 + 3w s^2 + 3w^2 s + w^3 gives kd = 3w, kp = 3w^2, ki = w^3; the
        integral part is scaled by `integral_ratio` to keep it from dominating.
        """
        w = 2.0 * np.pi * natural_frequency_hz
        ones = np.ones(N_JOINTS)
        return FlcConfig(
            kp=3.0 * w**2 * ones,
            kd=3.0 * w * ones,
            ki=integral_ratio * w**3 * ones,
            torque_limit=np.asarray(torque_limit, dtype=float),
        )


class FeedbackLinearizationController:
    """Eq. 33 on the nominal model; one `step` per control period."""

    def __init__(self, config: FlcConfig, nominal: PlantParams) -> None:
        self.config = config
        self.nominal = nominal
        self._integral = np.zeros(N_JOINTS)
        self.saturated = np.zeros(N_JOINTS, dtype=bool)

    def reset(self) -> None:
        self._integral[:] = 0.0

    def step(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        q_d: np.ndarray,
        qd_d: np.ndarray,
        qdd_d: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Motor torques (4,) [N*m] for the measured state and the desired trajectory."""
        cfg = self.config
        e = q_d - q
        de = qd_d - qd
        v = qdd_d + cfg.kp * e + cfg.kd * de + cfg.ki * self._integral
        # I, N, G and F_c from one evaluation of the model (dynamics_terms gives the same
        # numbers as inertia_matrix, velocity_forces, gravity_elastic, force_coefficients).
        inertia, velocity, gravity, coefficients = dynamics_terms(q, qd, self.nominal)
        generalized = inertia @ v + velocity + gravity
        tau: np.ndarray = _solve_vector(coefficients, generalized)
        # np.clip's values (here and below) without its wrapper
        limited: np.ndarray = np.minimum(np.maximum(tau, -cfg.torque_limit), cfg.torque_limit)
        self.saturated = limited != tau
        # Conditional integration: a saturated joint does not wind its integral up.
        grow = ~self.saturated | (np.sign(e) != np.sign(self._integral))
        integral = np.where(grow, self._integral + e * dt, self._integral)
        np.maximum(integral, -cfg.integral_limit, out=integral)
        self._integral = np.minimum(integral, cfg.integral_limit)
        return limited
