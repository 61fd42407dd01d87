"""Reading a scenario file's fault lists: what `faults` and `link` parse alike (pure).

A scenario file is a YAML mapping; its `faults` (faults.parse_faults) and `link`
(link.parse_link) are lists of mappings of fields. The errors name the file and the
field (`<file>: link[1].probability: ...`), with the list's own error class.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml

from sinus_common.joints import ConfigError
from sinus_common.yaml_errors import describe

NS_PER_S = 1_000_000_000

E = TypeVar("E", bound=ConfigError)


def ns(seconds: float) -> int:
    """Seconds as integer nanoseconds (the stamps' unit)."""
    return round(seconds * NS_PER_S)


def number(value: object) -> bool:
    """A finite int or float (not a bool)."""
    return (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(float(value))
    )


def optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def read_scenario_mapping(
    path: str | os.PathLike[str], error: type[ConfigError]
) -> tuple[str, Mapping[str, Any]]:
    """(path as str, top-level mapping) of a scenario file ({} for an empty one); `error`
    names the file for an unreadable file, invalid YAML or a top level that is not a
    mapping."""
    src = os.fspath(path)
    try:
        text = Path(src).read_text()
    except OSError as exc:
        raise error(src, "<file>", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(src, "<yaml>", f"not valid YAML: {describe(exc)}") from exc
    if data is None:
        return src, {}
    if not isinstance(data, Mapping):
        raise error(src, "<top level>", "must be a mapping of fields")
    return src, data


def entries(
    items: object,
    src: str,
    *,
    name: str,
    what: str,
    known: Sequence[str],
    required: Sequence[str],
    error: type[E],
) -> Iterator[tuple[int, str, Mapping[str, Any]]]:
    """(index, "<name>[i]", entry) of the list `items` (None: no entries), each checked
    to be a mapping of `known` fields holding the `required` ones before it is yielded;
    `what` names the entries in the error for a value that is not a list."""
    if items is None:
        return
    if not isinstance(items, list):
        raise error(src, name, f"must be a list of {what}, got {items!r}")
    for i, item in enumerate(items):
        where = f"{name}[{i}]"
        if not isinstance(item, Mapping):
            raise error(src, where, f"must be a mapping of fields, got {item!r}")
        for key in item:
            if key not in known:
                raise error(src, f"{where}.{key}", f"unknown field (fields: {', '.join(known)})")
        for key in required:
            if key not in item:
                raise error(src, f"{where}.{key}", "missing")
        yield i, where, item
