"""Plug-ins by entry point: algorithms other packages install, chosen by name (no rclpy).

A package registers an observer or a control law under an entry point group
(`sinus_fdi_observer.observers`, `sinus_ftc_controller.laws`), e.g. in its
pyproject.toml::

    [project.entry-points."sinus_fdi_observer.observers"]
    luenberger = "sinus_example_plugins.luenberger:LuenbergerObserver"

The name is what the nodes' `observer` / `controller` parameter, the batch engine,
`reanalyze` and the benchmarks take, beside the built-in names. What the object must
offer is the group's protocol (`sinus_fdi_observer.plugins`, `sinus_ftc_controller.
plugins`); this module only finds, loads and describes plug-ins, and gives their
parameters the checks of the built-in nodes' (`sinus_common.params`), under the prefix
``<name>.`` (``luenberger.bandwidth_hz``).

Everything that goes wrong with a plug-in is a `PluginError` whose message is one line
naming the plug-in, its group and what went wrong.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from sinus_common import params


class PluginError(ValueError):
    """A plug-in that is missing, cannot be loaded or built, or misbehaves; the message
    is one line naming it."""


def one_line(exc: BaseException) -> str:
    """`Type: message` of an exception on one line (a plug-in's own text may span
    several)."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def entry_points(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    """The entry points installed under `group`, by name (the first of a duplicated
    name wins, as importlib.metadata lists them)."""
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=group):
        found.setdefault(ep.name, ep)
    return found


def installed_names(group: str, builtins: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The names of the plug-ins installed under `group`, sorted; a plug-in may not take
    a built-in name (it is left out: the built-in wins everywhere)."""
    return tuple(sorted(n for n in entry_points(group) if n not in builtins))


@dataclass(frozen=True)
class Plugin:
    """A loaded plug-in: its `name`, entry point `group`, the `target` object the entry
    point names, where it comes from (`origin`: distribution and version, entry point
    value) and its parameter struct class (`params_cls`, None: no parameters)."""

    group: str
    name: str
    target: Any
    origin: str
    params_cls: type | None

    @property
    def label(self) -> str:
        """How errors name it: `plug-in 'luenberger' (sinus_fdi_observer.observers)`."""
        return f"plug-in '{self.name}' ({self.group})"

    @property
    def prefix(self) -> str:
        """Its parameters' prefix in a node: ``<name>.``."""
        return f"{self.name}."

    def parameters(self, values: Mapping[str, Any] | None = None, *, source: str = "") -> Any:
        """Its parameter struct from `values` (names without the prefix), checked as a
        node's parameters are (`params.from_mapping`: kind, range, `validate()`);
        None when it declares none (and then `values` must be empty)."""
        values = dict(values or {})
        where = f"{source}: " if source else ""
        if self.params_cls is None:
            if values:
                raise PluginError(
                    f"{where}{self.label} has no parameters, given "
                    f"{', '.join(self.prefix + k for k in sorted(values))}"
                )
            return None
        try:
            return params.from_mapping(self.params_cls, values)
        except params.ParameterError as exc:
            raise PluginError(f"{where}{self.label}: parameter {self.prefix}{exc}") from None

    def fields(self) -> list[tuple[str, Any, params.ParamInfo]]:
        """(prefixed name, default, info) of each of its parameters."""
        if self.params_cls is None:
            return []
        return [(self.prefix + n, d, i) for n, d, i in params.fields(self.params_cls)]


def load(group: str, name: str, *, kind: str, builtins: tuple[str, ...]) -> Plugin:
    """The plug-in `name` of `group`: its entry point loaded and its parameter struct
    checked. `kind` ("observer", "control law") and `builtins` word the error for a name
    that is neither built in nor installed."""
    found = entry_points(group)
    ep = found.get(name)
    if ep is None:
        installed = ", ".join(sorted(found)) or "none"
        raise PluginError(
            f"{kind} '{name}' is not one of {', '.join(builtins)} nor an installed plug-in "
            f"(entry points {group}: {installed})"
        )
    dist = getattr(ep, "dist", None)
    origin = f"{ep.value}" + (f" from {dist.name} {dist.version}" if dist is not None else "")
    label = f"plug-in '{name}' ({group}, {origin})"
    try:
        target = ep.load()
    except Exception as exc:  # whatever importing someone else's module raises
        raise PluginError(f"{label}: cannot load: {one_line(exc)}") from None
    params_cls = getattr(target, "Params", None)
    if params_cls is not None:
        if not (isinstance(params_cls, type) and dataclasses.is_dataclass(params_cls)):
            raise PluginError(f"{label}: Params must be a dataclass of sinus_common.params fields")
        bare = [f.name for f in dataclasses.fields(params_cls) if "param" not in f.metadata]
        if bare:
            raise PluginError(
                f"{label}: Params field(s) {', '.join(bare)} not made with "
                "sinus_common.params.param (no description, unit or range)"
            )
    return Plugin(group, name, target, origin, params_cls)


def split_prefixed(values: Mapping[str, Any], prefix: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the values not under `prefix`, those under it without the prefix)."""
    own = {k: v for k, v in values.items() if not k.startswith(prefix)}
    under = {k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)}
    return own, under


def declare_parameters(
    declare: Callable[..., Any], plugin: Plugin, node_name: str, *, source: str = ""
) -> Any:
    """Declare the plug-in's parameters on a node through its `declare(name, default,
    description, low=, high=, read_only=)` (`GraphNode.declare`), prefixed, with their
    descriptors and ranges, and return the struct built from the values given."""
    values = {}
    for name, default, info in plugin.fields():
        ros_default = list(default) if isinstance(default, tuple) else default
        arrays = isinstance(default, tuple)
        values[name[len(plugin.prefix) :]] = declare(
            name,
            ros_default,
            info.description,
            low=None if arrays else info.low,
            high=None if arrays else info.high,
            read_only=info.read_only,
        )
    return plugin.parameters(values, source=source or f"node {node_name}")
