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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS
from sinus_ftc_controller.law_kernels import flc_law
from sinus_robot_sim.dynamics import ModelTerms, PlantParams

_NO_FAULT = np.zeros(N_JOINTS)
_NO_FAULT.setflags(write=False)


def warm_up(law: object) -> None:
    """Step a copy of a control law once, with and without estimates: its kernels load
    from numba's cache here (the first call in a process also starts LLVM, ~1 s on a busy
    machine), not at a node's first state."""
    zero = np.zeros(N_JOINTS)
    twin: Any = copy.deepcopy(law)
    twin.step(zero, zero, zero, zero, zero, 0.002)
    if not isinstance(law, FeedbackLinearizationController):
        twin.step(zero, zero, zero, zero, zero, 0.002, actuator_fault=zero, encoder_fault=zero)


def _float_vector(value: object) -> np.ndarray:
    """`value` as a C-contiguous float64 array (itself when it is one already)."""
    return np.ascontiguousarray(value, dtype=np.float64)


def _vector(name: str, value: object) -> np.ndarray:
    out = np.ascontiguousarray(value, dtype=float)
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
    """Eq. 33 on the nominal model; one `step` per control period.

    `gain_scale` (4,), ones unless the adaptive law (eq. 36) sets it, multiplies the
    PID gains of `config` for the steps that follow.
    """

    def __init__(self, config: FlcConfig, nominal: PlantParams) -> None:
        self.config = config
        self.nominal = nominal
        # the nominal model's I, N, G and F_c, compiled (the plant's own formulas), into
        # arrays of this law's own that the kernel overwrites every step
        self.terms = ModelTerms(nominal)
        self._inertia = np.empty((N_JOINTS, N_JOINTS))
        self._coefficients = np.empty((N_JOINTS, N_JOINTS))
        self._velocity = np.empty(N_JOINTS)
        self._gravity = np.empty(N_JOINTS)
        self.gain_scale = np.ones(N_JOINTS)
        self._integral = np.zeros(N_JOINTS)
        self.saturated = np.zeros(N_JOINTS, dtype=bool)
        warm_up(self)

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
        return self.compensated_step(q, qd, q_d, qd_d, qdd_d, dt, _NO_FAULT)[0]

    def compensated_step(
        self,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        q_d: npt.ArrayLike,
        qd_d: npt.ArrayLike,
        qdd_d: npt.ArrayLike,
        dt: float,
        actuator_fault: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One `step`, and eq. 34's compensation of `actuator_fault` (4,) [N*m] in the
        same pass: (the torque this law wants, the command = wanted - actuator_fault
        clipped at the torque limit, where either clip acted). `saturated` is set to
        where the wanted torque was clipped, as `step` sets it."""
        return self._law(
            _float_vector(q),
            _float_vector(qd),
            _float_vector(q_d),
            _float_vector(qd_d),
            _float_vector(qdd_d),
            float(dt),
            actuator_fault,
        )

    def _law(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        q_d: np.ndarray,
        qd_d: np.ndarray,
        qdd_d: np.ndarray,
        dt: float,
        actuator_fault: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`compensated_step` on (4,) float64 C-contiguous arrays and a float dt, as the
        control laws of this package pass them (no conversion)."""
        cfg = self.config
        # I, N, G and F_c from one evaluation of the model (dynamics.ModelTerms: what
        # dynamics_terms gives, compiled).
        inertia, velocity, gravity = self._inertia, self._velocity, self._gravity
        coefficients = self._coefficients
        self.terms.into(q, qd, inertia, velocity, gravity, coefficients)
        wanted = np.empty(N_JOINTS)
        command = np.empty(N_JOINTS)
        saturated = np.empty(N_JOINTS, dtype=bool)
        saturated_any = np.empty(N_JOINTS, dtype=bool)
        integral = np.empty(N_JOINTS)
        # eq. 33 and the anti-windup (a saturated joint does not wind its integral up)
        flc_law(
            q,
            qd,
            q_d,
            qd_d,
            qdd_d,
            dt,
            cfg.kp,
            cfg.kd,
            cfg.ki,
            self.gain_scale,
            self._integral,
            inertia,
            velocity,
            gravity,
            coefficients,
            cfg.torque_limit,
            cfg.integral_limit,
            actuator_fault,
            wanted,
            command,
            saturated,
            saturated_any,
            integral,
        )
        self.saturated = saturated
        self._integral = integral
        return wanted, command, saturated_any
