"""Node parameters as one frozen, validated struct per node.

A node's parameters are the fields of a frozen dataclass; each field carries its default,
its unit and description, and its range (`param(...)`). The same struct is built

- by the node, from its ROS parameters (`sinus_common.node.GraphNode.declare_struct`
  declares every field with a descriptor and range and reads the values back);
- by the batch engine, the orchestration's parameter files, `reanalyze` and the
  benchmarks, from a plain mapping (`from_mapping`), with the same checks and the same
  one-line errors.

Cross-field rules live in the struct's `validate()`, which both paths call. Pure Python:
no rclpy here.

    @dataclass(frozen=True)
    class PlantConfig:
        rate_hz: float = param(500.0, "Plant step rate [Hz].", low=1.0, high=20000.0)

        def validate(self) -> None:
            ...
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any, TypeVar

T = TypeVar("T")

#: Scalar kinds a ROS parameter can have (lists of them are arrays).
_SCALARS = (bool, int, float, str)


class ParameterError(ValueError):
    """A parameter value is unknown, of the wrong kind or out of range; the message names
    the parameter (and the source it came from)."""


@dataclasses.dataclass(frozen=True)
class ParamInfo:
    """What a field declares: its ROS description and range, and whether it is read-only."""

    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = True


def param(
    default: Any,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    read_only: bool = True,
) -> Any:
    """A struct field with a ROS parameter's default, description (units in brackets) and
    closed range [low, high] (numbers and arrays of numbers only)."""
    if (low is None) != (high is None):
        raise TypeError("a range needs both low and high")
    if low is not None and not _numeric(default):
        raise TypeError(f"a range needs a number or array of numbers, not {default!r}")
    info = ParamInfo(description, low, high, read_only)
    if isinstance(default, list):
        raise TypeError("array defaults are tuples (the struct is frozen)")
    return dataclasses.field(default=default, metadata={"param": info})


def _numeric(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(_numeric(v) for v in value) and len(value) > 0
    return isinstance(value, int | float) and not isinstance(value, bool)


def fields(cls: type) -> Iterator[tuple[str, Any, ParamInfo]]:
    """(name, default, info) of every parameter field of the struct class `cls`."""
    for f in dataclasses.fields(cls):
        info = f.metadata.get("param")
        if info is not None:
            yield f.name, f.default, info


def names(cls: type) -> tuple[str, ...]:
    """The parameter names of the struct class `cls`, in declaration order."""
    return tuple(name for name, _, _ in fields(cls))


def check_value(name: str, value: Any, default: Any, info: ParamInfo) -> Any:
    """`value` as the field's kind (ints accepted for floats, lists for tuples); raises
    ParameterError naming `name` when it is of another kind or outside the range."""
    value = _coerce(name, value, default)
    if info.low is not None and info.high is not None:
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if not info.low <= v <= info.high:
                raise ParameterError(
                    f"{name}: {value!r} out of range (expected {info.low:g} .. {info.high:g})"
                )
    return value


def _coerce(name: str, value: Any, default: Any) -> Any:
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple):
            raise ParameterError(f"{name}: expected an array, got {value!r}")
        if not default:
            return tuple(value)
        return tuple(_coerce(name, v, default[0]) for v in value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParameterError(f"{name}: expected a bool, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"{name}: expected a float, got {value!r}")
        return float(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{name}: expected an int, got {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParameterError(f"{name}: expected a string, got {value!r}")
        return value
    raise TypeError(f"{name}: unsupported parameter kind {type(default).__name__}")


def from_mapping(cls: type[T], values: Mapping[str, Any] | None = None, *, source: str = "") -> T:
    """The struct `cls` with the defaults overridden by `values`, checked field by field
    and then by the struct's `validate()`. An unknown name, a value of the wrong kind or
    out of range raises ParameterError naming it (prefixed by `source`, e.g. a file and
    node name)."""
    values = dict(values or {})
    prefix = f"{source}: " if source else ""
    known = {name: (default, info) for name, default, info in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ParameterError(
            f"{prefix}no parameter {', '.join(unknown)} (its parameters: {', '.join(known)})"
        )
    checked = {}
    for name, value in values.items():
        default, info = known[name]
        try:
            checked[name] = check_value(name, value, default, info)
        except ParameterError as exc:
            raise ParameterError(f"{prefix}{exc}") from None
    struct = cls(**checked)
    validate(struct, prefix)
    return struct


def validate(struct: Any, prefix: str = "") -> None:
    """Run the struct's cross-field `validate()` (if any); a ValueError it raises comes
    back as ParameterError with `prefix`."""
    check = getattr(struct, "validate", None)
    if check is None:
        return
    try:
        check()
    except ParameterError as exc:
        raise ParameterError(f"{prefix}{exc}") from None
    except ValueError as exc:
        raise ParameterError(f"{prefix}{exc}") from None


def to_mapping(struct: Any) -> dict[str, Any]:
    """The struct's parameters as ROS parameter values (tuples as lists), for a
    parameters file."""
    out: dict[str, Any] = {}
    for name, _, _ in fields(type(struct)):
        value = getattr(struct, name)
        out[name] = list(value) if isinstance(value, tuple) else value
    return out


# --- the parameters every node of the graph has (sinus_common.node.GraphNode) -----------


@dataclasses.dataclass(frozen=True)
class GraphNodeConfig:
    """What every GraphNode declares besides its own struct."""

    stats_dir: str = param(
        "",
        "Directory for <node>.json with the published message counts (empty: none "
        "written). Set by the orchestration.",
        read_only=False,
    )
    stop_flush_s: float = param(
        1.5,
        "At SIGINT/SIGTERM, wait at most this long in all for the reliable subscribers to "
        "acknowledge what was published [s]. The default keeps a stop within 2 s; the "
        "orchestration, which stops the recorder last, gives more, so that a loaded machine "
        "loses nothing at stop.",
        low=0.0,
        high=60.0,
        read_only=False,
    )


@dataclasses.dataclass(frozen=True)
class SenderTimingConfig:
    """The two wall-time parameters of a node's sequence-number guards
    (`sinus_common.safety.SequenceGuard`): the plant, the bridge and the controller."""

    intruder_adopt_after_s: float = param(
        0.25,
        "A new publisher on a guarded stream is taken for the restarted expected one when "
        "it starts this long after the last message of the one before and the graph names "
        "it as the expected node [s of wall time]; any other second publisher is an "
        "intruder.",
        low=0.001,
        high=60.0,
    )
    intruder_clear_after_s: float = param(
        0.5,
        "An intruder known from its messages is gone this long after its last one [s of "
        "wall time].",
        low=0.001,
        high=60.0,
    )

    @property
    def adopt_after_ns(self) -> int:
        return round(self.intruder_adopt_after_s * 1e9)

    @property
    def clear_after_ns(self) -> int:
        return round(self.intruder_clear_after_s * 1e9)
