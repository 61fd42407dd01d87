"""Fault-tolerant control laws: the observer-based FLC (paper eq. 34) and its adaptive fuzzy
form (eqs. 35-36, Table 4).

Both compose `flc.FeedbackLinearizationController` (eq. 33: computed torque on the nominal
model, PID on the joint error, saturation at max_torque, conditional-integration
anti-windup); nothing of it is copied here.

OFLC (eq. 34)
-------------
Eq. 34 feeds the FLC with the observer instead of the raw measurement and adds the
observer's fault estimate to the torque. Read with the estimates the diagnosis node
publishes (architecture.md, "The observers"):

* encoder-fault estimate ``s_hat`` (joint units, measured minus true position, from
  /fdi/sensor_fault_estimate ``position``): the FLC tracks on the corrected position
  ``q_hat = q - s_hat``. The velocity stays the drive's measured one: the encoder faults
  the diagnosis estimates (biases) leave it unchanged, and the observer's own velocity is
  a model output, noisier than the drive's.
* actuator-fault estimate ``f_hat`` (motor N*m, applied minus commanded, additive, from
  /fdi/state_estimate ``effort``): the command is ``u = clip(u_flc - f_hat, +-max_torque)``,
  so that the torque the faulty drive applies, ``u + f``, is the one the FLC wanted
  (``u_flc``) as long as neither clip acts. The FLC clips its own wanted torque at
  +-max_torque first (the applied torque stays within what a healthy drive would give);
  the second clip keeps the command within the motor's range. Its anti-windup is the
  FLC's: a joint whose *wanted* torque saturates stops integrating; a joint saturated
  only by the compensation is bounded by the FLC's integral limit.

With zero estimates the OFLC is the FLC exactly (same numbers, bit for bit).

Adaptive fuzzy OFLC (eqs. 35-36, Table 4)
-----------------------------------------
Eq. 36 scales all three PID gains by one fuzzy factor per joint, here
``kp_new = kp * s``, ``kd_new = kd * s``, ``ki_new = ki * s`` with the gain scale
``s = alpha / alpha_ref`` and ``alpha = alpha_online(e_n, de_n)`` from
`fuzzy.table4_system()` (seven Gaussian sets on e in +-0.1 and de in +-2, three on alpha
in [0.1, 2], Table 4 as printed). The integral term is ``s * ki * sum(e) dt`` on the FLC's
own error integral (eq. 36 literally; the anti-windup bound is unchanged).

Decision (alpha_ref): Table 4 gives alpha_online(0, 0) = 0.53 at rest (rule Z/Z -> PS),
so eq. 36 read literally (alpha_ref = 1) runs a healthy robot on half the FLC's gains. On
the seeded plants that is not only less accurate but unstable in places: the nominal
model over-compensates the true Coulomb friction by up to 15 %, a negative damping near
zero velocity that kd = 160 /s overcomes and 0.53 * 160 does not (seed 0's rotation
joint grows a limit cycle to ~4e-3 rad within 2 s, against ~1e-5 rad at s = 1). The
default alpha_ref is therefore the table's own resting value alpha_online(0, 0): at rest
the gains are the FLC's, Table 4 raises them up to 3.2x (PB) while an error grows and
lowers them to 0.8x (PS) while it shrinks. `AdaptiveConfig(alpha_reference=1.0)` is
eq. 36 literally.

Fuzzy inputs (the paper gives only the universes, not what they mean in joint units):

* the error ``e = q_d - q_hat`` on the corrected position and, as its change, the error
  rate ``de = qd_d - qd`` (per second: the FLC's own derivative term; a per-step
  difference at 500 Hz is 1/500 of it and would never leave the centre set).
* normalisation per joint: ``e_n = 0.1 * e / error_full_scale``, ``de_n = 2 * de /
  change_full_scale``; a full-scale error (rate) sits on the universe's edge, beyond it
  the fuzzy engine clips. Defaults: errors of 1 mm / 0.05 rad and rates of 0.05 m/s /
  2.5 rad/s are full scale, the size an uncompensated actuator fault causes (the paper's
  deflection bias: 0.3 rad under the FLC); a healthy run's errors (~1e-5 m, ~1e-3 rad)
  stay in the centre set.
* Decision (symmetric, the default): Table 4's printed rows for e = PS, PM, PB repeat
  those for NB, NM, NS (see fuzzy.py), so on a signed error the factor treats the two
  error signs differently, and which sign gets the sensible behaviour hangs on a sign
  convention the paper does not pin down. The rows NB..Z read consistently: high gains
  (PB) while the error's magnitude grows, low (PS) while it shrinks and at rest. The
  symmetric reading evaluates the table at ``(-|e|, -d|e|/dt)``, ``d|e|/dt = sign(e) de``,
  i.e. on those rows for either sign. `symmetric=False` evaluates the table as printed on
  the signed error: `error_sign` -1 with the paper's e = measured - desired (eq. 33's
  leading minus), +1 with the FLC's e = desired - measured. Measured on seed 0's plant
  (sinus_access, deflection actuator bias +0.0012 N*m = 30 % of max_torque from 1 s,
  encoder noise, no fault compensation, 500 Hz): mean deflection error over 1-3 s
  0.30 rad with the FLC, 0.05 rad symmetric, 0.05 rad signed with the FLC's sign,
  0.21 rad signed with the paper's sign (a -0.0012 bias drives the joint onto its stop
  at 0 rad with every law, so it tells them apart less).

The factor alpha is smoothed by a first-order filter (`AdaptiveConfig.smoothing_s`,
default 20 ms, 10 control periods): gains that jump every step make a time-varying loop
that the frozen-gain analysis below does not cover, and the integral term
``s * ki * sum(e)`` would jump with them.

Stability: after linearization each joint's error obeys
``e''' + s kd e'' + s kp e' + s ki e = 0`` for a frozen scale s; Routh-Hurwitz needs
``s kd * s kp > s ki``, i.e. ``s > ki / (kp kd)`` = 0.042 for the default gains (kp 3000,
kd 160, ki 20000), far below the smallest scale 0.1 / 0.53 = 0.19. Discretely (500 Hz,
zero-order hold, state [e, de, sum(e)]) the spectral radius of the error loop stays
below 0.989 for every s in [0.15, 4.5] with the loop gain off by up to +-15 % (model error)
(it exceeds 1 only beyond s = 5); the largest possible scale is 2 / 0.53 = 3.8 (3.2
reached in practice). Whatever the inputs, alpha stays in [0.1, 2].

numpy, the per-step arithmetic compiled (`law_kernels`); no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sinus_common.joints import N_JOINTS
from sinus_fdi_observer.fuzzy import (
    TABLE4_CHANGE_UNIVERSE,
    TABLE4_ERROR_UNIVERSE,
    TABLE4_OUTPUT_UNIVERSE,
    MamdaniSystem,
    table4_system,
)
from sinus_fdi_observer.kernels import mamdani_evaluate
from sinus_ftc_controller.flc import FeedbackLinearizationController, FlcConfig, warm_up
from sinus_ftc_controller.law_kernels import adaptive_filter, adaptive_inputs, all_finite
from sinus_robot_sim.dynamics import PlantParams

FloatArray = NDArray[np.float64]

#: The controller node's default gains (the same on every joint) and anti-windup bounds.
DEFAULT_KP = 3000.0  # 1/s^2
DEFAULT_KD = 160.0  # 1/s
DEFAULT_KI = 20000.0  # 1/s^3
DEFAULT_INTEGRAL_LIMIT: tuple[float, ...] = (0.002, 0.02, 0.02, 0.02)  # m*s, rad*s x3

#: Default fuzzy full scales per joint [translation m, rotation, deflection, gripper rad].
DEFAULT_ERROR_FULL_SCALE: tuple[float, ...] = (1.0e-3, 0.05, 0.05, 0.05)
DEFAULT_CHANGE_FULL_SCALE: tuple[float, ...] = (0.05, 2.5, 2.5, 2.5)  # per second

ALPHA_RANGE: tuple[float, float] = TABLE4_OUTPUT_UNIVERSE


def default_flc_config(torque_limit: ArrayLike) -> FlcConfig:
    """The controller node's default FLC gains with saturation at `torque_limit`."""
    return FlcConfig(
        kp=np.full(N_JOINTS, DEFAULT_KP),
        kd=np.full(N_JOINTS, DEFAULT_KD),
        ki=np.full(N_JOINTS, DEFAULT_KI),
        torque_limit=np.asarray(torque_limit, dtype=float),
        integral_limit=np.asarray(DEFAULT_INTEGRAL_LIMIT, dtype=float),
    )


_ZERO: FloatArray = np.zeros(N_JOINTS)
_ZERO.setflags(write=False)


def _float(value: ArrayLike) -> FloatArray:
    """`value` as a C-contiguous float64 array (itself when it is one already)."""
    return np.ascontiguousarray(value, dtype=np.float64)


def _vector(name: str, value: ArrayLike | None) -> FloatArray:
    """`value` as (4,) finite float64 (C-contiguous), zeros (read-only) for None."""
    if value is None:
        return _ZERO
    out = np.ascontiguousarray(value, dtype=np.float64)
    if out.shape != (N_JOINTS,) or not all_finite(out):
        raise ValueError(f"OFLC: {name} must be {N_JOINTS} finite numbers, got {value!r}")
    return out


class ObserverBasedFlc:
    """Eq. 34: the FLC on the encoder-corrected position, the actuator fault compensated.

    One `step` per control period. `wanted` is the FLC's torque (what the drive should
    apply), `saturated` flags joints where either the wanted torque or the compensated
    command hit the limit.
    """

    def __init__(self, config: FlcConfig, nominal: PlantParams) -> None:
        self.flc = FeedbackLinearizationController(config, nominal)
        self.wanted: FloatArray = np.zeros(N_JOINTS)
        self.saturated: NDArray[np.bool_] = np.zeros(N_JOINTS, dtype=bool)
        warm_up(self)

    @property
    def config(self) -> FlcConfig:
        return self.flc.config

    def reset(self) -> None:
        self.flc.reset()

    def step(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        q_d: ArrayLike,
        qd_d: ArrayLike,
        qdd_d: ArrayLike,
        dt: float,
        *,
        actuator_fault: ArrayLike | None = None,
        encoder_fault: ArrayLike | None = None,
    ) -> FloatArray:
        """Motor torque commands (4,) [N*m].

        `q`, `qd`: the measurement; `actuator_fault` (motor N*m, applied minus commanded)
        and `encoder_fault` (joint units, measured minus true): the observer's estimates,
        zero if None.
        """
        f_hat = _vector("actuator_fault", actuator_fault)
        q_hat = _float(q)
        if encoder_fault is not None:
            q_hat = q_hat - _vector("encoder_fault", encoder_fault)
        return self._step(q_hat, _float(qd), _float(q_d), _float(qd_d), _float(qdd_d), dt, f_hat)

    def _step(
        self,
        q_hat: FloatArray,
        qd: FloatArray,
        q_d: FloatArray,
        qd_d: FloatArray,
        qdd_d: FloatArray,
        dt: float,
        f_hat: FloatArray,
    ) -> FloatArray:
        """`step` on the corrected position and checked (4,) float64 C-contiguous arrays."""
        # the FLC and the compensation u = clip(u_flc - f_hat) in one pass (flc_law)
        self.wanted, command, self.saturated = self.flc._law(
            q_hat, qd, q_d, qd_d, qdd_d, float(dt), f_hat
        )
        return command


def _positive_vector(name: str, value: object) -> FloatArray:
    out = np.asarray(value, dtype=np.float64)
    if out.shape != (N_JOINTS,) or not np.all(np.isfinite(out)) or np.any(out <= 0.0):
        raise ValueError(
            f"adaptive config: {name} must be {N_JOINTS} positive numbers, got {value!r}"
        )
    return out


@dataclass(frozen=True)
class AdaptiveConfig:
    """How the tracking error reaches Table 4's universes, and how alpha scales the gains.

    `error_full_scale` [m, rad, rad, rad]: the error mapped to the error universe's edge
    (0.1); `change_full_scale` [m/s, rad/s, ...]: the error rate mapped to the change
    universe's edge (2). `error_sign` -1: the paper's e = measured - desired; +1: the
    FLC's e = desired - measured. `symmetric`: evaluate Table 4 at (-|e|, -d|e|/dt), its
    rows NB..Z only, so errors of both signs get the same factor (see the module text).
    `alpha_reference`: the gains are scaled by alpha / alpha_reference; None takes
    alpha_online(0, 0), the factor at rest, so the resting gains are the base gains; 1 is
    eq. 36 literally. `smoothing_s`: time constant of the first-order filter on alpha [s]
    (0: none). `overlap`: Gaussian set overlap (fuzzy.GaussianSets.evenly).
    """

    error_full_scale: FloatArray = field(
        default_factory=lambda: np.asarray(DEFAULT_ERROR_FULL_SCALE, dtype=np.float64)
    )
    change_full_scale: FloatArray = field(
        default_factory=lambda: np.asarray(DEFAULT_CHANGE_FULL_SCALE, dtype=np.float64)
    )
    error_sign: float = -1.0
    symmetric: bool = True
    alpha_reference: float | None = None
    smoothing_s: float = 0.02
    overlap: float = 1.0

    def __post_init__(self) -> None:
        for name in ("error_full_scale", "change_full_scale"):
            object.__setattr__(self, name, _positive_vector(name, getattr(self, name)))
        if self.error_sign not in (-1.0, 1.0):
            raise ValueError(f"adaptive config: error_sign must be -1 or +1, got {self.error_sign}")
        low, high = ALPHA_RANGE
        ref = self.alpha_reference
        if ref is not None and not (np.isfinite(ref) and low <= ref <= high):
            raise ValueError(
                f"adaptive config: alpha_reference must be in [{low}, {high}] or None, got {ref}"
            )
        if not (np.isfinite(self.smoothing_s) and self.smoothing_s >= 0.0):
            raise ValueError(
                f"adaptive config: smoothing_s must be >= 0 and finite, got {self.smoothing_s}"
            )
        if not (np.isfinite(self.overlap) and self.overlap > 0.0):
            raise ValueError(f"adaptive config: overlap must be positive, got {self.overlap}")


class AdaptiveFuzzyOflc:
    """Eqs. 35-36: the OFLC with its PID gains scaled per joint by Table 4's alpha_online.

    After each `step`: `alpha` is the (smoothed) Table 4 factor in [0.1, 2], `gain_scale`
    = alpha / reference the factor the gains were multiplied by, `alpha_raw` the fuzzy
    output before smoothing (all ones / 1 / 1 before the first step). Each step evaluates
    the fuzzy system once for the four joints (one vectorised call).
    """

    def __init__(
        self,
        config: FlcConfig,
        nominal: PlantParams,
        adaptive: AdaptiveConfig | None = None,
        fuzzy: MamdaniSystem | None = None,
    ) -> None:
        self.base = config
        self.adaptive = adaptive if adaptive is not None else AdaptiveConfig()
        self.fuzzy = fuzzy if fuzzy is not None else table4_system(self.adaptive.overlap)
        ref = self.adaptive.alpha_reference
        #: alpha at which the gains are the base gains.
        self.reference: float = float(self.fuzzy.evaluate(0.0, 0.0)) if ref is None else ref
        self.oflc = ObserverBasedFlc(config, nominal)
        self._e_scale = TABLE4_ERROR_UNIVERSE[1] / self.adaptive.error_full_scale
        self._de_scale = TABLE4_CHANGE_UNIVERSE[1] / self.adaptive.change_full_scale
        self.alpha: FloatArray = np.full(N_JOINTS, self.reference)
        self.alpha_raw: FloatArray = self.alpha.copy()
        self.gain_scale: FloatArray = np.ones(N_JOINTS)
        self._filtered: FloatArray | None = None
        self._gain_dt: float | None = None
        self._gain: float = 0.0
        warm_up(self)

    @property
    def saturated(self) -> NDArray[np.bool_]:
        return self.oflc.saturated

    def _smoothing_gain(self, dt: float) -> float:
        """The first-order filter's gain for a step of dt (remembered for the last dt)."""
        if dt != self._gain_dt:
            tau = self.adaptive.smoothing_s
            self._gain_dt = dt
            self._gain = 1.0 - np.exp(-dt / tau) if dt > 0.0 else 0.0
        return self._gain

    @property
    def wanted(self) -> FloatArray:
        return self.oflc.wanted

    def reset(self) -> None:
        self.oflc.reset()
        self._filtered = None
        self.alpha = np.full(N_JOINTS, self.reference)
        self.alpha_raw = self.alpha.copy()
        self.gain_scale = np.ones(N_JOINTS)

    def fuzzy_inputs(self, e: ArrayLike, de: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Table 4's inputs for the FLC's error e = q_d - q_hat and its rate de = qd_d - qd.

        Shapes (..., 4) broadcast; in universe units, not yet clipped (the engine clips).
        """
        ev = np.asarray(e, dtype=np.float64)
        dev = np.asarray(de, dtype=np.float64)
        if self.adaptive.symmetric:
            # (-|e|, -d|e|/dt): the rows NB..Z, whatever the error's sign.
            e_n: FloatArray = -np.abs(ev) * self._e_scale
            de_n: FloatArray = -np.sign(ev) * dev * self._de_scale
            return e_n, de_n
        sign = self.adaptive.error_sign
        return sign * ev * self._e_scale, sign * dev * self._de_scale

    def alpha_online(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """Table 4's factor in [0.1, 2] for the FLC's errors (vectorised, unsmoothed)."""
        e_n, de_n = self.fuzzy_inputs(e, de)
        out: FloatArray = self.fuzzy.evaluate(e_n, de_n)
        return out

    def scaled_config(self, gain_scale: ArrayLike) -> FlcConfig:
        """Eq. 36: the base gains times `gain_scale` per joint (limits unchanged)."""
        a = np.asarray(gain_scale, dtype=np.float64)
        if a.shape != (N_JOINTS,) or not (np.all(np.isfinite(a)) and np.all(a >= 0.0)):
            raise ValueError(f"OFLC: gain_scale must be {N_JOINTS} non-negative numbers, got {a}")
        return self.base.with_gains_scaled(a)

    def step(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        q_d: ArrayLike,
        qd_d: ArrayLike,
        qdd_d: ArrayLike,
        dt: float,
        *,
        actuator_fault: ArrayLike | None = None,
        encoder_fault: ArrayLike | None = None,
        alpha: ArrayLike | None = None,
    ) -> FloatArray:
        """Motor torque commands (4,) [N*m]; arguments as `ObserverBasedFlc.step`.

        `alpha` (4,) forces Table 4's factor for this step instead of the fuzzy one (the
        filter is left alone): the gains are then scaled by alpha / reference, so
        alpha = reference is the OFLC with the base gains.
        """
        q, qd, q_d, qd_d = _float(q), _float(qd), _float(q_d), _float(qd_d)
        s_hat = _vector("encoder_fault", encoder_fault)
        f_hat = _vector("actuator_fault", actuator_fault)
        if alpha is None:
            # Table 4 at the error, the filter, the clip and the scale (law_kernels).
            restart = self._filtered is None or self.adaptive.smoothing_s == 0.0
            previous = self.alpha_raw if self._filtered is None else self._filtered
            e_n, de_n, raw, filtered, used, gain_scale = np.empty((6, N_JOINTS))
            adaptive_inputs(
                q,
                qd,
                q_d,
                qd_d,
                s_hat,
                self._e_scale,
                self._de_scale,
                self.adaptive.symmetric,
                self.adaptive.error_sign,
                e_n,
                de_n,
            )
            mamdani_evaluate(e_n, de_n, *self.fuzzy._kernel_args, raw)
            adaptive_filter(
                raw,
                previous,
                restart,
                0.0 if restart else self._smoothing_gain(dt),
                ALPHA_RANGE[0],
                ALPHA_RANGE[1],
                self.reference,
                filtered,
                used,
                gain_scale,
            )
            self.alpha_raw = raw
            self._filtered = filtered
        else:
            used = _vector("alpha", alpha)
            low, high = ALPHA_RANGE
            if np.any(used < low) or np.any(used > high):
                raise ValueError(f"OFLC: alpha must be in [{low}, {high}], got {used}")
            gain_scale = used / self.reference
        self.alpha = used
        self.gain_scale = gain_scale
        # Eq. 36: the FLC's gains times the scale for this step (positive and finite by
        # construction: alpha in ALPHA_RANGE).
        self.oflc.flc.gain_scale = gain_scale
        # the OFLC (eq. 34) on the arrays checked above: q - s_hat as ObserverBasedFlc.step
        q_hat = q if encoder_fault is None else q - s_hat
        return self.oflc._step(q_hat, qd, q_d, qd_d, _float(qdd_d), dt, f_hat)
