"""Control-law plug-ins: the interface a control law offers, and the installed ones by name.

A control law answers one state with four motor torques. The built-in
`flc.FeedbackLinearizationController` (eq. 33) satisfies `ControlLaw`;
`oflc.ObserverBasedFlc` and `oflc.AdaptiveFuzzyOflc` (eqs. 34-36) satisfy
`EstimateLaw`, which also takes the diagnosis node's estimates. A package adds one
under the entry point group `GROUP` (``sinus_ftc_controller.laws``), naming a class
built once per controller as ``cls(context, params)``:

- `context` (`LawContext`): the nominal plant (eq. 3's parameters, for a model-based
  law: `sinus_robot_sim.dynamics.dynamics_terms`), the torque limit per motor and the
  control period;
- `params`: an instance of the class's ``Params`` (a frozen dataclass of
  `sinus_common.params.param` fields), or None without one: ROS parameters of the
  controller node under ``<name>.`` (``pd_gravity.kp``), and the batch engine's and the
  benchmarks' overrides by the same names, checked as the built-ins' are;
- ``uses_estimates`` (class attribute, default False): the law takes the estimates, so
  the controller subscribes to them and, in lock-step, waits for them (as for oflc).

What the controller gets from a plug-in passes `PluginLaw`: an exception, a command of
the wrong shape or one that is not finite raises `PluginError` naming the plug-in on one
line, and a finite command is clipped at the torque limit. The controller core steps a
copy when built, so a law that fails on its first step fails at build; one that fails
later is replaced by the FLC on the measurement for the rest of the run and reported
(`controller: law` ERROR): a torque from it is never sent.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS
from sinus_common.plugins import Plugin, PluginError, installed_names, load, one_line
from sinus_robot_sim.dynamics import PlantParams

if TYPE_CHECKING:  # controller_core imports this module
    from sinus_ftc_controller.flc import FeedbackLinearizationController
    from sinus_ftc_controller.oflc import AdaptiveFuzzyOflc, ObserverBasedFlc

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

GROUP = "sinus_ftc_controller.laws"
#: The built-in laws (controller_core.CONTROLLERS; not imported: that module imports this).
BUILTIN_LAWS = ("flc", "oflc", "adaptive")


@runtime_checkable
class ControlLaw(Protocol):
    """Four motor torques for one state (arrays (4,), joint order).

    ``step(q, qd, q_d, qd_d, qdd_d, dt)``: the measured position and velocity [m, rad;
    m/s, rad/s], the desired position, velocity and acceleration, and the time since the
    last step [s] (0 at the first); returns the motor torques [N*m], within the torque
    limit. ``saturated``: the joints whose torque hit the limit in the last step.
    """

    @property
    def saturated(self) -> BoolArray: ...

    def step(
        self,
        q: FloatArray,
        qd: FloatArray,
        q_d: FloatArray,
        qd_d: FloatArray,
        qdd_d: FloatArray,
        dt: float,
        /,
    ) -> FloatArray: ...


@runtime_checkable
class EstimateLaw(Protocol):
    """A `ControlLaw` that also takes the observer's estimates (keyword arguments, None
    when there are none): ``actuator_fault`` [motor N*m, applied minus commanded] and
    ``encoder_fault`` [m, rad, measured minus true]."""

    @property
    def saturated(self) -> BoolArray: ...

    def step(
        self,
        q: FloatArray,
        qd: FloatArray,
        q_d: FloatArray,
        qd_d: FloatArray,
        qdd_d: FloatArray,
        dt: float,
        /,
        *,
        actuator_fault: FloatArray | None = None,
        encoder_fault: FloatArray | None = None,
    ) -> FloatArray: ...


def _builtins_are_laws(
    flc: FeedbackLinearizationController, oflc: ObserverBasedFlc, adaptive: AdaptiveFuzzyOflc
) -> tuple[ControlLaw, EstimateLaw, EstimateLaw]:
    """Never called: mypy checks here that the built-ins satisfy the protocols."""
    return flc, oflc, adaptive


@dataclass(frozen=True)
class LawContext:
    """What a plug-in law is built with."""

    nominal: PlantParams  # eq. 3's nominal parameters (the controller's params_file)
    torque_limit: FloatArray  # (4,) the commands' bound [N*m] (nominal.max_torque)
    dt: float  # the control period [s] (1 / rate_hz)


def law_names() -> tuple[str, ...]:
    """Every name the controller takes: the built-ins, then the installed plug-ins."""
    return BUILTIN_LAWS + installed_names(GROUP, BUILTIN_LAWS)


def is_builtin(name: str) -> bool:
    return name in BUILTIN_LAWS


def law_plugin(name: str) -> Plugin:
    """The installed control-law plug-in `name` (PluginError, one line, if it is missing
    or cannot be loaded)."""
    return load(GROUP, name, kind="control law", builtins=BUILTIN_LAWS)


def uses_estimates(name: str) -> bool:
    """Whether the law `name` takes the observer's estimates."""
    if is_builtin(name):
        return name in ("oflc", "adaptive")
    return bool(getattr(law_plugin(name).target, "uses_estimates", False))


class PluginLaw:
    """A plug-in's control law, checked (module docstring)."""

    def __init__(self, plugin: Plugin, context: LawContext, params: Any) -> None:
        self.plugin = plugin
        self.kind = plugin.name
        self.uses_estimates = bool(getattr(plugin.target, "uses_estimates", False))
        self.torque_limit = np.asarray(context.torque_limit, dtype=np.float64)
        try:
            self.inner = plugin.target(context, params)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"{plugin.label}: cannot build: {one_line(exc)}") from None
        if not callable(getattr(self.inner, "step", None)):
            raise PluginError(
                f"{plugin.label}: {type(self.inner).__name__} has no step() "
                "(see sinus_ftc_controller.plugins.ControlLaw)"
            )
        self.saturated: BoolArray = np.zeros(N_JOINTS, dtype=bool)
        # One step of a copy on a resting state: a law that cannot run fails here, at
        # build, with its line, not at the first state of a run.
        zeros = np.zeros(N_JOINTS)
        copy.deepcopy(self).step(zeros, zeros, zeros, zeros, zeros, 0.0, None)

    def step(
        self,
        q: FloatArray,
        qd: FloatArray,
        q_d: FloatArray,
        qd_d: FloatArray,
        qdd_d: FloatArray,
        dt: float,
        estimates: tuple[FloatArray, FloatArray] | None,
    ) -> FloatArray:
        """The law's torques (4,) for the state, clipped at the limit; `estimates`
        (actuator, encoder) for a law that uses them. PluginError on anything else."""
        args = tuple(np.array(a, dtype=np.float64) for a in (q, qd, q_d, qd_d, qdd_d))
        try:
            if self.uses_estimates:
                f_hat, s_hat = estimates if estimates is not None else (None, None)
                tau = self.inner.step(*args, float(dt), actuator_fault=f_hat, encoder_fault=s_hat)
            else:
                tau = self.inner.step(*args, float(dt))
        except Exception as exc:
            raise PluginError(f"{self.plugin.label}: step failed: {one_line(exc)}") from None
        try:
            tau = np.asarray(tau, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise PluginError(
                f"{self.plugin.label}: step returned no torques ({one_line(exc)})"
            ) from None
        if tau.shape != (N_JOINTS,):
            raise PluginError(
                f"{self.plugin.label}: step returned torques of shape {tau.shape}, "
                f"expected ({N_JOINTS},)"
            )
        if not np.all(np.isfinite(tau)):
            raise PluginError(f"{self.plugin.label}: step returned torques {tau.tolist()}")
        clipped: FloatArray = np.clip(tau, -self.torque_limit, self.torque_limit)
        own = getattr(self.inner, "saturated", None)
        saturated = clipped != tau
        if own is not None and np.shape(own) == (N_JOINTS,):
            saturated = saturated | np.asarray(own, dtype=bool)
        self.saturated = saturated
        return clipped
