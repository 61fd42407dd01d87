"""What the controller node computes for one state, without ROS (pure core).

The controller node and the batch engine (`sinus_bringup.batch`) share this, so a state,
its setpoint and the observer's estimates give the same command in the graph and in
process:

* `build_law`: the control law (`flc`, eq. 33; `oflc`, eq. 34; `adaptive`, eqs. 35-36)
  from the node's parameters, on the nominal model;
* `ControllerCore.command`: the desired acceleration as the finite difference of
  successive setpoint velocities (JointState carries no acceleration), the step's dt
  from successive state stamps, the law (with the estimates; without them, for the
  observer-based laws, the FLC on the measurement with the base gains: the node's
  fallback), then the identification dither: a PRBS level per joint from
  ``numpy.random.default_rng([seed, 0xD17])``, redrawn every `dither_hold_steps`
  commands, added to the command and clipped at max_torque.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from sinus_robot_sim.dynamics import PlantParams
from sinus_robot_sim.joints import N_JOINTS

from sinus_ftc_controller.flc import FeedbackLinearizationController, FlcConfig
from sinus_ftc_controller.oflc import (
    DEFAULT_CHANGE_FULL_SCALE,
    DEFAULT_ERROR_FULL_SCALE,
    DEFAULT_INTEGRAL_LIMIT,
    DEFAULT_KD,
    DEFAULT_KI,
    DEFAULT_KP,
    AdaptiveConfig,
    AdaptiveFuzzyOflc,
    ObserverBasedFlc,
)

FloatArray = npt.NDArray[np.float64]
ControlLaw = FeedbackLinearizationController | ObserverBasedFlc | AdaptiveFuzzyOflc

CONTROLLERS = ("flc", "oflc", "adaptive")
#: Laws that use the observer's estimates.
OBSERVER_BASED = ("oflc", "adaptive")
#: Table 4 input conventions (oflc.AdaptiveConfig): symmetric, or signed with the
#: paper's e = measured - desired, or signed with the FLC's e = desired - measured.
FUZZY_INPUTS = {"symmetric": (True, -1.0), "paper": (False, -1.0), "tracking": (False, 1.0)}
#: The node's default number of commands each dither level is held for.
DEFAULT_DITHER_HOLD_STEPS = 5


def build_law(
    kind: str,
    nominal: PlantParams,
    *,
    kp: Sequence[float] = (DEFAULT_KP,) * N_JOINTS,
    kd: Sequence[float] = (DEFAULT_KD,) * N_JOINTS,
    ki: Sequence[float] = (DEFAULT_KI,) * N_JOINTS,
    integral_limit: Sequence[float] = DEFAULT_INTEGRAL_LIMIT,
    fuzzy_inputs: str = "symmetric",
    error_full_scale: Sequence[float] = DEFAULT_ERROR_FULL_SCALE,
    change_full_scale: Sequence[float] = DEFAULT_CHANGE_FULL_SCALE,
    alpha_reference: float = 0.0,
    alpha_smoothing_s: float = 0.02,
) -> ControlLaw:
    """The control law `kind` with the node's parameters (saturation at max_torque).

    `alpha_reference` 0 takes alpha_online(0, 0). Raises ValueError on a bad value.
    """
    if kind not in CONTROLLERS:
        raise ValueError(f"parameter controller: '{kind}' is not one of {', '.join(CONTROLLERS)}")
    config = FlcConfig(
        kp=np.asarray(kp),
        kd=np.asarray(kd),
        ki=np.asarray(ki),
        torque_limit=np.asarray(nominal.max_torque),
        integral_limit=np.asarray(integral_limit),
    )
    if fuzzy_inputs not in FUZZY_INPUTS:
        raise ValueError(
            f"parameter fuzzy_inputs: '{fuzzy_inputs}' is not one of {', '.join(FUZZY_INPUTS)}"
        )
    symmetric, error_sign = FUZZY_INPUTS[fuzzy_inputs]
    adaptive = AdaptiveConfig(
        error_full_scale=np.asarray(error_full_scale, dtype=float),
        change_full_scale=np.asarray(change_full_scale, dtype=float),
        error_sign=error_sign,
        symmetric=symmetric,
        alpha_reference=None if alpha_reference == 0.0 else float(alpha_reference),
        smoothing_s=float(alpha_smoothing_s),
    )
    if kind == "flc":
        return FeedbackLinearizationController(config, nominal)
    if kind == "oflc":
        return ObserverBasedFlc(config, nominal)
    return AdaptiveFuzzyOflc(config, nominal, adaptive)


class ControllerCore:
    """One command per answered state (module docstring); stamps in integer ns.

    After each `command`: `gain_scale` (4,) is the factor the PID gains were multiplied
    by (ones for flc and oflc, and on fallback steps of adaptive), `alpha` Table 4's
    factor (adaptive only, else None), `commands` the number of commands computed.
    """

    def __init__(
        self,
        law: ControlLaw,
        torque_limit: npt.ArrayLike,
        *,
        dither_nm: npt.ArrayLike = (0.0,) * N_JOINTS,
        seed: int = 0,
        dither_hold_steps: int = DEFAULT_DITHER_HOLD_STEPS,
    ) -> None:
        dither = np.asarray(dither_nm, dtype=float)
        if dither.shape != (N_JOINTS,) or np.any(dither < 0.0):
            raise ValueError("parameter dither_nm: expected four non-negative torques")
        self.law = law
        self.uses_estimates = not isinstance(law, FeedbackLinearizationController)
        self.torque_limit = np.asarray(torque_limit, dtype=float)
        self.dither = dither
        self.dithered = bool(np.any(dither > 0.0))
        self.dither_hold = int(dither_hold_steps)
        self.dither_rng = np.random.default_rng([seed, 0xD17])
        self.dither_signs = np.ones(N_JOINTS)
        self.prev_setpoint: tuple[int, FloatArray] | None = None
        self.prev_state_ns: int | None = None
        self.commands = 0
        self.gain_scale: FloatArray = np.ones(N_JOINTS)
        self.alpha: FloatArray | None = None

    @property
    def saturated(self) -> npt.NDArray[np.bool_]:
        """Joints whose torque hit the limit in the last command."""
        result: npt.NDArray[np.bool_] = self.law.saturated
        return result

    def command(
        self,
        t_ns: int,
        q: FloatArray,
        qd: FloatArray,
        q_d: FloatArray,
        qd_d: FloatArray,
        estimates: tuple[FloatArray, FloatArray] | None = None,
    ) -> FloatArray:
        """Motor torques (4,) [N*m] for the state (q, qd) and setpoint (q_d, qd_d) stamped
        `t_ns`; `estimates`: (actuator-fault, encoder-fault) estimates for oflc/adaptive,
        None for the FLC on the measurement."""
        # Desired acceleration from the setpoint's velocity (JointState has no such field).
        qdd_d = np.zeros(N_JOINTS)
        if self.prev_setpoint is not None and t_ns > self.prev_setpoint[0]:
            qdd_d = (qd_d - self.prev_setpoint[1]) / ((t_ns - self.prev_setpoint[0]) * 1e-9)
        self.prev_setpoint = (t_ns, qd_d)
        dt = 0.0 if self.prev_state_ns is None else (t_ns - self.prev_state_ns) * 1e-9
        self.prev_state_ns = t_ns
        alpha: FloatArray | None = None
        law = self.law
        if isinstance(law, FeedbackLinearizationController):
            tau = law.step(q, qd, q_d, qd_d, qdd_d, dt)
        else:
            f_hat, s_hat = estimates if estimates is not None else (None, None)
            if isinstance(law, AdaptiveFuzzyOflc):
                # A fallback step is the FLC on the measurement: the base gains too.
                forced = None if estimates is not None else np.full(N_JOINTS, law.reference)
                tau = law.step(
                    q,
                    qd,
                    q_d,
                    qd_d,
                    qdd_d,
                    dt,
                    actuator_fault=f_hat,
                    encoder_fault=s_hat,
                    alpha=forced,
                )
                self.gain_scale = law.gain_scale
                alpha = law.alpha
            else:
                tau = law.step(
                    q, qd, q_d, qd_d, qdd_d, dt, actuator_fault=f_hat, encoder_fault=s_hat
                )
        self.alpha = alpha
        if self.dithered:
            if self.commands % self.dither_hold == 0:
                self.dither_signs = np.where(self.dither_rng.random(N_JOINTS) < 0.5, -1.0, 1.0)
            tau = np.clip(
                tau + self.dither_signs * self.dither, -self.torque_limit, self.torque_limit
            )
        self.commands += 1
        result: FloatArray = tau
        return result
