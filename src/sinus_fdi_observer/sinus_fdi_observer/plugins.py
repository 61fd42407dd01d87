"""Observer plug-ins: the interface an observer bank offers, and the installed ones by name.

The residual bank (`diagnosis.DiagnosisCore`) holds the chosen observer twice, O_u driven
by the command and O_tau by the joint torque sensor; each is an `ObserverBank`: four
per-joint fault observers stepped together, every array (4,) in joint order. The
built-in `observers.ModelObserver` (flo, rflo, ts_rflo) and `observers.MomentumObserver`
(gmo) satisfy it. A package adds one under the entry point group `GROUP`
(``sinus_fdi_observer.observers``), naming a class (an `ObserverPlugin`) that is built
once per channel as ``cls(context, params)``:

- `context` (`ObserverContext`): the period, the nominal plant (eq. 3's parameters), the
  identified model when the class says ``needs_model = True``, the noise levels of its
  diagnosis section and which torque drives this copy;
- `params`: an instance of the class's ``Params`` (a frozen dataclass of
  `sinus_common.params.param` fields), or None without one. They are ROS parameters of
  the diagnosis node under ``<name>.`` (``luenberger.bandwidth_hz``), and overrides of
  the batch engine and the benchmarks by the same names, checked as the built-ins'.
- ``settings`` (optional class attribute): its section of the diagnosis settings file
  (threshold minimums and noise levels, `settings.OBSERVER_KEYS`), used when the file
  has no ``observers.<name>`` section of its own.

What the bank gets from a plug-in passes `PluginObserver` first: an exception, an
output of the wrong shape or a value that is not finite raises `PluginError` naming the
plug-in on one line. The core steps a copy of itself when built, so a plug-in that fails
on the first step fails at build; the node reports one that fails later as a failed
observer (every joint STALE, no estimates: the controller falls back to the FLC).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS
from sinus_common.plugins import Plugin, PluginError, installed_names, load, one_line
from sinus_fdi_observer.observers import (
    OBSERVERS,
    ModelObserver,
    MomentumObserver,
    ObserverGains,
    ObserverOutput,
    OutputCorrector,
    StateSpaceModel,
)
from sinus_robot_sim.dynamics import PlantParams

FloatArray = npt.NDArray[np.float64]

GROUP = "sinus_fdi_observer.observers"
#: Which torque drives a copy of the observer in the residual bank.
DRIVEN_BY = ("command", "torque_sensor")


@runtime_checkable
class ObserverBank(Protocol):
    """Four per-joint fault observers stepped as one (arrays (4,), joint order).

    ``start(y0, v0, u0)``: initialise on the first encoder reading, velocity and driving
    torque. ``step(y, v, u, torque_z, torque_raw_z)``: one step on the encoder reading
    y(k) [m, rad], the velocity v(k) [m/s, rad/s], the torque u(k-1) [motor N*m] that
    drove the step to y(k), and the torque channel in multiples of its threshold (what
    the T-S rules read: the part the fault estimates do not explain yet, and all of it;
    others may ignore them); returns the step's `ObserverOutput` (residual = output
    error, position and velocity estimates, fault torque estimate [motor N*m, applied
    minus commanded]). ``fault``: the current fault estimate.
    """

    fault: FloatArray

    def start(self, y0: FloatArray, v0: FloatArray, u0: FloatArray, /) -> None: ...

    def step(
        self,
        y: FloatArray,
        v: FloatArray,
        u: FloatArray,
        torque_z: FloatArray,
        torque_raw_z: FloatArray | None = None,
        /,
    ) -> ObserverOutput: ...


def _builtins_are_banks(
    model: ModelObserver, momentum: MomentumObserver, plugin: PluginObserver
) -> tuple[ObserverBank, ObserverBank, ObserverBank]:
    """Never called: mypy checks here that the built-ins satisfy the protocol."""
    return model, momentum, plugin


@dataclass(frozen=True)
class ObserverContext:
    """What a plug-in observer is built with (one per copy in the bank)."""

    dt: float  # the period [s]
    nominal: PlantParams | None  # eq. 3's nominal parameters (sinus_robot_sim.dynamics)
    model: StateSpaceModel | None  # the identified model (needs_model), else None
    corrector: OutputCorrector | None  # its fuzzy output corrector, if any
    gains: ObserverGains  # noise levels of its diagnosis section
    residual_scale: FloatArray  # (4,) the position threshold minimums of this channel
    driven_by: str  # "command" (O_u) or "torque_sensor" (O_tau)


class ObserverPlugin(Protocol):
    """What the entry point names: a class built as ``cls(context, params)``."""

    def __call__(self, context: ObserverContext, params: Any) -> ObserverBank: ...


def observer_names() -> tuple[str, ...]:
    """Every name the diagnosis node takes: the built-ins, then the installed plug-ins."""
    return OBSERVERS + installed_names(GROUP, OBSERVERS)


def is_builtin(name: str) -> bool:
    return name in OBSERVERS


def observer_plugin(name: str) -> Plugin:
    """The installed observer plug-in `name` (PluginError, one line, if it is missing or
    cannot be loaded)."""
    return load(GROUP, name, kind="observer", builtins=OBSERVERS)


def needs_model(name: str) -> bool:
    """Whether the observer `name` runs on the identified model (then a model file is
    read): the built-ins but gmo; a plug-in when it says ``needs_model = True``."""
    if is_builtin(name):
        return name != "gmo"
    return bool(getattr(observer_plugin(name).target, "needs_model", False))


def plugin_settings(name: str) -> Mapping[str, Any] | None:
    """The plug-in's own diagnosis section (``settings``), None when it has none."""
    section = getattr(observer_plugin(name).target, "settings", None)
    if section is not None and not isinstance(section, Mapping):
        raise PluginError(
            f"observer plug-in '{name}' ({GROUP}): settings must be a mapping of "
            f"diagnosis keys, got {type(section).__name__}"
        )
    return section


def _vector(plugin: Plugin, what: str, value: Any) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PluginError(f"{plugin.label}: {what}: not numbers ({one_line(exc)})") from None
    if arr.shape != (N_JOINTS,):
        raise PluginError(
            f"{plugin.label}: {what} has shape {arr.shape}, expected ({N_JOINTS},) "
            "(one value per joint)"
        )
    if not np.all(np.isfinite(arr)):
        raise PluginError(f"{plugin.label}: {what} is not finite: {arr.tolist()}")
    return np.ascontiguousarray(arr)


class PluginObserver:
    """A plug-in's `ObserverBank`, checked: what it returns has the bank's shapes and is
    finite, or `PluginError` says which plug-in did what (one line)."""

    def __init__(self, plugin: Plugin, context: ObserverContext, params: Any) -> None:
        self.plugin = plugin
        self.kind = plugin.name
        try:
            self.inner = plugin.target(context, params)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"{plugin.label}: cannot build: {one_line(exc)}") from None
        for method in ("start", "step"):
            if not callable(getattr(self.inner, method, None)):
                raise PluginError(
                    f"{plugin.label}: {type(self.inner).__name__} has no {method}() "
                    "(see sinus_fdi_observer.plugins.ObserverBank)"
                )
        self.fault = np.zeros(N_JOINTS)

    def start(self, y0: FloatArray, v0: FloatArray, u0: FloatArray) -> None:
        try:
            self.inner.start(y0.copy(), v0.copy(), u0.copy())
        except Exception as exc:
            raise PluginError(f"{self.plugin.label}: start failed: {one_line(exc)}") from None
        self.fault = np.zeros(N_JOINTS)

    def step(
        self,
        y: FloatArray,
        v: FloatArray,
        u: FloatArray,
        torque_z: FloatArray,
        torque_raw_z: FloatArray | None = None,
    ) -> ObserverOutput:
        raw = torque_z if torque_raw_z is None else torque_raw_z
        try:
            out = self.inner.step(y.copy(), v.copy(), u.copy(), torque_z.copy(), raw.copy())
        except Exception as exc:
            raise PluginError(f"{self.plugin.label}: step failed: {one_line(exc)}") from None
        fields = ("residual", "position", "velocity", "fault")
        if not all(hasattr(out, f) for f in fields):
            raise PluginError(
                f"{self.plugin.label}: step returned {type(out).__name__}, expected an "
                "ObserverOutput (residual, position, velocity, fault)"
            )
        checked = [_vector(self.plugin, f"step's {f}", getattr(out, f)) for f in fields]
        self.fault = checked[3]
        return ObserverOutput(*checked)
