"""What the controller node computes for one state, without ROS (pure core).

The controller node and the batch engine (`sinus_bringup.engine`) share this, so a state,
its setpoint and the observer's estimates give the same command in the graph and in
process:

* `build_controller(config, nominal)`: the law and its `ControllerCore` from the node's
  parameter struct (`params.ControllerConfig`), on the nominal model; `build_law`: the
  control law (`flc`, eq. 33; `oflc`, eq. 34; `adaptive`, eqs. 35-36) from options;
* `ControllerCore.command`: the desired acceleration as the finite difference of
  successive setpoint velocities (JointState carries no acceleration), the step's dt
  from successive state stamps, the law (with the estimates; without them, for the
  observer-based laws, the FLC on the measurement with the base gains: the node's
  fallback), then the identification dither: a PRBS level per joint from
  ``numpy.random.default_rng([seed, 0xD17])``, redrawn every `dither_hold_steps`
  commands, added to the command and clipped at max_torque.

And the node's fail-safe pieces, pure so that the batch engine can use them too:

* `HoldReference`: the frozen reference the controller holds with (the tracked position
  when the hold began, zero velocity) and the smoothstep way back to the live setpoint
  over `recover_s` (no jump);
* `LinkMonitor`: missing, late and reordered setpoints seen on the master link, for the
  node's `controller: master link` status.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS
from sinus_common.plugins import PluginError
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
from sinus_ftc_controller.plugins import LawContext, PluginLaw, law_plugin
from sinus_robot_sim.dynamics import PlantParams

if TYPE_CHECKING:  # params imports this module's names
    from sinus_ftc_controller.params import ControllerConfig

FloatArray = npt.NDArray[np.float64]
ControlLaw = FeedbackLinearizationController | ObserverBasedFlc | AdaptiveFuzzyOflc | PluginLaw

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
    rate_hz: float = 500.0,
    law_params: Any = None,
) -> ControlLaw:
    """The control law `kind` with the node's parameters (saturation at max_torque): a
    built-in (`CONTROLLERS`) or an installed plug-in (`plugins.law_plugin`, built with
    its checked parameter struct `law_params` at `rate_hz`).

    `alpha_reference` 0 takes alpha_online(0, 0). Raises ValueError on a bad value
    (PluginError, one line naming it, for a plug-in).
    """
    if kind not in CONTROLLERS:
        plugin = law_plugin(kind)
        if law_params is None:
            law_params = plugin.parameters({})  # its defaults (None without Params)
        context = LawContext(nominal, np.asarray(nominal.max_torque, dtype=float), 1.0 / rate_hz)
        return PluginLaw(plugin, context, law_params)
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


def law_from_config(
    config: ControllerConfig, nominal: PlantParams, law_params: Any = None
) -> ControlLaw:
    """The control law `config.controller` with the struct's options (as the node);
    `law_params`: a plug-in law's parameter struct."""
    return build_law(
        config.controller,
        nominal,
        kp=config.kp,
        kd=config.kd,
        ki=config.ki,
        integral_limit=config.integral_limit,
        fuzzy_inputs=config.fuzzy_inputs,
        error_full_scale=config.fuzzy_error_full_scale,
        change_full_scale=config.fuzzy_change_full_scale,
        alpha_reference=config.alpha_reference,
        alpha_smoothing_s=config.alpha_smoothing_s,
        rate_hz=config.rate_hz,
        law_params=law_params,
    )


def fallback_law(config: ControllerConfig, nominal: PlantParams) -> FeedbackLinearizationController:
    """The FLC with the struct's base gains: what replaces a plug-in law that failed."""
    law = build_law("flc", nominal, kp=config.kp, kd=config.kd, ki=config.ki)
    assert isinstance(law, FeedbackLinearizationController)
    return law


def build_controller(
    config: ControllerConfig, nominal: PlantParams, law_params: Any = None
) -> ControllerCore:
    """The node's ControllerCore for `config` (law, dither, seed) on the nominal model:
    what the batch engine builds to compute the graph's commands bit for bit.
    `law_params`: a plug-in law's parameter struct (`params.law_parameters`)."""
    law = law_from_config(config, nominal, law_params)
    return ControllerCore(
        law,
        nominal.max_torque,
        dither_nm=config.dither_nm,
        seed=config.seed,
        dither_hold_steps=config.dither_hold_steps,
        fallback=fallback_law(config, nominal) if isinstance(law, PluginLaw) else None,
    )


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
        fallback: FeedbackLinearizationController | None = None,
    ) -> None:
        dither = np.asarray(dither_nm, dtype=float)
        if dither.shape != (N_JOINTS,) or np.any(dither < 0.0):
            raise ValueError("parameter dither_nm: expected four non-negative torques")
        self.law = law
        self.uses_estimates = not isinstance(law, FeedbackLinearizationController)
        # A plug-in law: its name, the FLC that replaces it if it fails, and the failure
        # (PluginError's line; None while it works).
        self.plugin = law.kind if isinstance(law, PluginLaw) else None
        if isinstance(law, PluginLaw):
            self.uses_estimates = law.uses_estimates
            if fallback is None:
                raise ValueError(f"control law plug-in '{law.kind}': no fallback law given")
        self.fallback = fallback
        self.law_failure: str | None = None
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
        *,
        desired_acceleration: FloatArray | None = None,
    ) -> FloatArray:
        """Motor torques (4,) [N*m] for the state (q, qd) and setpoint (q_d, qd_d) stamped
        `t_ns`; `estimates`: (actuator-fault, encoder-fault) estimates for oflc/adaptive,
        None for the FLC on the measurement. `desired_acceleration` replaces the finite
        difference of the setpoint velocities for this step (the node passes zeros while it
        holds a frozen reference: its velocity drops to zero, which is no acceleration to
        feed forward). A step stamped before the previous one integrates over dt = 0."""
        # Desired acceleration from the setpoint's velocity (JointState has no such field).
        previous = self.prev_setpoint
        if desired_acceleration is not None:
            qdd_d = np.asarray(desired_acceleration, dtype=np.float64)
        elif previous is not None and t_ns > previous[0]:
            qdd_d = (qd_d - previous[1]) / ((t_ns - previous[0]) * 1e-9)
        else:
            qdd_d = np.zeros(N_JOINTS)
        self.prev_setpoint = (t_ns, qd_d)
        dt = 0.0 if self.prev_state_ns is None else max(0.0, (t_ns - self.prev_state_ns) * 1e-9)
        self.prev_state_ns = t_ns
        alpha: FloatArray | None = None
        law = self.law
        if isinstance(law, PluginLaw):
            try:
                tau = law.step(q, qd, q_d, qd_d, qdd_d, dt, estimates)
            except PluginError as exc:
                # Never a torque from it: the FLC on the measurement from now on.
                self.law_failure = f"control law failed at {t_ns * 1e-9:.3f} s: {exc}"
                assert self.fallback is not None  # (__init__)
                self.law = self.fallback
                tau = self.fallback.step(q, qd, q_d, qd_d, qdd_d, dt)
        elif isinstance(law, FeedbackLinearizationController):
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


def smoothstep(x: float) -> float:
    """3x^2 - 2x^3 on [0, 1] (0 below, 1 above): value and slope continuous at both ends."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


class HoldReference:
    """The reference the controller tracks while it holds, and on its way back.

    `hold(q, t_ns)` freezes the reference at q (the position the law tracks when the hold
    began: the measurement, less the encoder-fault estimate where one is used), velocity
    zero; while held, `reference` returns that whatever the live setpoint. `release(t_ns)`
    starts the way back: over `recover_s` the reference goes from the hold point to the
    live setpoint, q = q_hold + s (q_live - q_hold) with s = smoothstep((t - t_release) /
    recover_s), and its velocity is the derivative, s qd_live + s' (q_live - q_hold), so
    position and velocity are continuous at both ends (no jump). Afterwards, and before
    any hold, `reference` returns the live setpoint itself (the same arrays: bit for bit).
    A hold during the way back freezes at the position given then. Stamps in integer ns.

    `velocity_limit` (per joint, > 0; None: none) stretches the way back when the live
    setpoint went far while held: it lasts at least 1.5 |q_live - q_hold| / limit (the
    smoothstep's peak rate is 1.5 times its mean), so the reference never moves faster
    than the console lets the surgeon move it.
    """

    def __init__(self, recover_s: float, velocity_limit: npt.ArrayLike | None = None) -> None:
        if not recover_s >= 0.0:
            raise ValueError(f"parameter recover_s: expected >= 0, got {recover_s}")
        self.base_recover_ns = round(recover_s * 1e9)
        self.recover_ns = self.base_recover_ns
        self.velocity_limit = (
            None if velocity_limit is None else np.asarray(velocity_limit, dtype=np.float64)
        )
        if self.velocity_limit is not None and not np.all(self.velocity_limit > 0.0):
            raise ValueError("parameter recover_velocity: expected positive values")
        self._stretched = True
        self.holding = False
        self.hold_point: FloatArray | None = None
        self.held_at_ns: int | None = None
        self.released_at_ns: int | None = None
        self.holds = 0

    def hold(self, q: npt.ArrayLike, t_ns: int) -> bool:
        """Freeze at q from t_ns; True when this starts a hold (False: holding already)."""
        if self.holding:
            return False
        self.holding = True
        self.hold_point = np.array(q, dtype=np.float64)
        self.held_at_ns = int(t_ns)
        self.released_at_ns = None
        self.holds += 1
        return True

    def release(self, t_ns: int) -> bool:
        """The cause cleared at t_ns: back to the live setpoint over recover_s. True when
        this ends a hold."""
        if not self.holding:
            return False
        self.holding = False
        self.released_at_ns = int(t_ns)
        self.recover_ns = self.base_recover_ns
        self._stretched = self.velocity_limit is None
        return True

    def blend(self, t_ns: int) -> float:
        """How far the reference is back on the live setpoint: 0 holding, 1 live."""
        if self.holding:
            return 0.0
        if self.released_at_ns is None or self.recover_ns == 0:
            return 1.0
        return smoothstep((t_ns - self.released_at_ns) / self.recover_ns)

    def phase(self, t_ns: int) -> str:
        """ "holding", "recovering" or "live"."""
        if self.holding:
            return "holding"
        return "live" if self.blend(t_ns) >= 1.0 else "recovering"

    def reference(
        self, t_ns: int, live_q_d: FloatArray | None, live_qd_d: FloatArray | None
    ) -> tuple[FloatArray, FloatArray]:
        """(q_d, qd_d) to track at t_ns. The live setpoint may be None only while held."""
        if self.holding:
            assert self.hold_point is not None
            return self.hold_point.copy(), np.zeros(N_JOINTS)
        if live_q_d is None or live_qd_d is None:
            raise ValueError("no live setpoint to track outside a hold")
        if not self._stretched and self.hold_point is not None:
            # The first reference of the way back: as long as the distance asks for.
            assert self.velocity_limit is not None
            far = 1.5 * np.abs(live_q_d - self.hold_point) / self.velocity_limit
            self.recover_ns = max(self.base_recover_ns, round(float(far.max()) * 1e9))
            self._stretched = True
        s = self.blend(t_ns)
        if s >= 1.0 or self.hold_point is None or self.released_at_ns is None:
            return live_q_d, live_qd_d
        tau = (t_ns - self.released_at_ns) / self.recover_ns
        slope = 6.0 * tau * (1.0 - tau) / (self.recover_ns * 1e-9)  # ds/dt [1/s]
        offset = live_q_d - self.hold_point
        q_d: FloatArray = self.hold_point + s * offset
        qd_d: FloatArray = s * live_qd_d + slope * offset
        return q_d, qd_d


class LinkMonitor:
    """What the controller sees of the master link (its `controller: master link` status).

    Events: `delivered(stamp, now)` for each setpoint taken (with `age_ns` = arrival time
    minus stamp in real time: late past `age_warn_ns`; `count_gaps`: a stamp gap of more
    than 1.5 periods counts the setpoints missing in it, real time), `missed(stamp)` for a
    lock-step tick the link delivered nothing in, `reordered(now)` for a setpoint older
    than one already taken. A gap is the stamp difference of successive setpoints taken
    (or, while none comes, from the last one to the tick that missed it). Any event is a
    fault: the level is WARN until `clean_ns` of `now` passed without one, then OK; the
    message counts what the current episode saw, the values also the totals. `now` is
    message time in lock-step, the node clock in real time. Pure; stamps in integer ns.
    """

    def __init__(self, period_ns: int, age_warn_ns: int, clean_ns: int) -> None:
        self.period_ns = int(period_ns)
        self.age_warn_ns = int(age_warn_ns)
        self.clean_ns = int(clean_ns)
        self.last_delivered_ns: int | None = None
        self.missed_since_delivery = False
        self.last_fault_ns: int | None = None
        self.delivered_total = 0
        self.totals = {"missing": 0, "reordered": 0, "late": 0}
        self.episode = {"missing": 0, "reordered": 0, "late": 0}
        self.longest_gap_ns = 0
        self.episode_gap_ns = 0
        self.max_age_ns = 0
        self.episode_age_ns = 0
        self.episodes = 0

    def faulty(self, now_ns: int) -> bool:
        return self.last_fault_ns is not None and now_ns - self.last_fault_ns < self.clean_ns

    def _fault(self, now_ns: int, kind: str, n: int = 1) -> None:
        if not self.faulty(now_ns):
            self.episodes += 1
            self.episode = dict.fromkeys(self.episode, 0)
            self.episode_gap_ns = 0
            self.episode_age_ns = 0
        if self.last_fault_ns is None or now_ns > self.last_fault_ns:
            self.last_fault_ns = now_ns
        self.totals[kind] += n
        self.episode[kind] += n

    def _gap(self, gap_ns: int) -> None:
        self.longest_gap_ns = max(self.longest_gap_ns, gap_ns)
        self.episode_gap_ns = max(self.episode_gap_ns, gap_ns)

    def delivered(
        self, stamp_ns: int, now_ns: int, *, age_ns: int | None = None, count_gaps: bool = False
    ) -> None:
        if self.last_delivered_ns is not None:
            gap = stamp_ns - self.last_delivered_ns
            self.longest_gap_ns = max(self.longest_gap_ns, gap)
            if self.missed_since_delivery:
                self._gap(gap)
            elif count_gaps and self.period_ns > 0 and 2 * gap > 3 * self.period_ns:
                self._fault(now_ns, "missing", max(1, round(gap / self.period_ns) - 1))
                self._gap(gap)
        self.missed_since_delivery = False
        if age_ns is not None and age_ns > self.age_warn_ns:
            self._fault(now_ns, "late")
            self.max_age_ns = max(self.max_age_ns, age_ns)
            self.episode_age_ns = max(self.episode_age_ns, age_ns)
        self.last_delivered_ns = stamp_ns
        self.delivered_total += 1

    def missed(self, stamp_ns: int) -> None:
        self._fault(stamp_ns, "missing")
        self.missed_since_delivery = True
        if self.last_delivered_ns is not None:
            self._gap(stamp_ns - self.last_delivered_ns)

    def reordered(self, now_ns: int) -> None:
        self._fault(now_ns, "reordered")

    def message(self, now_ns: int) -> str:
        if not self.faulty(now_ns):
            return "master link clean" if self.episodes == 0 else "master link clean again"
        e = self.episode
        parts = []
        if e["missing"]:
            gap = ""
            if self.episode_gap_ns:
                gap = f" (longest gap {self.episode_gap_ns * 1e-6:.0f} ms)"
            parts.append(f"{e['missing']} setpoint(s) missing{gap}")
        if e["late"]:
            parts.append(
                f"{e['late']} late (up to {self.episode_age_ns * 1e-6:.0f} ms old, "
                f"limit {self.age_warn_ns * 1e-6:g} ms)"
            )
        if e["reordered"]:
            parts.append(f"{e['reordered']} reordered")
        return "communication fault: " + ", ".join(parts)

    def values(self) -> dict[str, object]:
        return {
            "delivered": self.delivered_total,
            "missing": self.totals["missing"],
            "reordered": self.totals["reordered"],
            "late": self.totals["late"],
            "longest_gap_ms": round(self.longest_gap_ns * 1e-6, 3),
            "max_age_ms": round(self.max_age_ns * 1e-6, 3),
            "episodes": self.episodes,
            "age_warn_ms": self.age_warn_ns * 1e-6,
            "clean_ms": self.clean_ns * 1e-6,
        }
