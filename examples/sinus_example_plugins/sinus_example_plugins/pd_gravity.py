"""A PD law with gravity compensation on eq. 3's nominal model, as a plug-in.

    F_c(q) tau = G(q) + I_d(q) (w^2 (q_d - q) + 2 zeta w (qd_d - qd)),  w = 2 pi bandwidth_hz

with I_d the diagonal of the nominal inertia at the measurement, so each joint's gains
are in its own units of force; no feedforward of the desired acceleration, no
Coriolis, friction or elastic compensation beyond G (which holds the backbone's elastic
moment and the gripper's spring as well as gravity), no integral: the classic baseline
the FLC (eq. 33) improves on. The command is clipped at the torque limit (the
controller clips what any law returns as well).

It satisfies `sinus_ftc_controller.plugins.ControlLaw` and takes no estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sinus_common.params import param
from sinus_ftc_controller.plugins import LawContext
from sinus_robot_sim.dynamics import dynamics_terms


@dataclass(frozen=True)
class PdGravityParams:
    bandwidth_hz: float = param(
        8.0, "Closed-loop bandwidth of each joint's PD [Hz].", low=0.1, high=100.0
    )
    damping: float = param(1.0, "Damping ratio of each joint's PD [-].", low=0.05, high=5.0)


class PdGravityLaw:
    """The `ControlLaw`: PD plus gravity compensation (module docstring)."""

    Params = PdGravityParams
    uses_estimates = False

    def __init__(self, context: LawContext, params: PdGravityParams) -> None:
        self.nominal = context.nominal
        self.limit = np.asarray(context.torque_limit, dtype=float)
        w = 2.0 * math.pi * params.bandwidth_hz
        self.kp, self.kd = w * w, 2.0 * params.damping * w
        self.saturated = np.zeros(4, dtype=bool)

    def step(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        q_d: np.ndarray,
        qd_d: np.ndarray,
        qdd_d: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        inertia, _, gravity, fc = dynamics_terms(q, qd, self.nominal)
        force = gravity + np.diag(inertia) * (self.kp * (q_d - q) + self.kd * (qd_d - qd))
        wanted = np.linalg.solve(fc, force)
        tau = np.clip(wanted, -self.limit, self.limit)
        self.saturated = tau != wanted
        return tau
