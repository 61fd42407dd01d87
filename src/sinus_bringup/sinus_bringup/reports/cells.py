"""Values as table cells, as every report and benchmark table writes them."""

from __future__ import annotations

import math
from typing import Any


def cell(
    value: Any,
    digits: int = 3,
    *,
    general: bool = False,
    bools: bool = True,
    nonfinite: str | None = None,
) -> str:
    """None as "-", a bool as yes / no (`bools`), a float with `digits` decimals (or
    significant digits, `general`), a non-finite float as `nonfinite` (None: as Python
    writes it), anything else as str()."""
    if value is None:
        return "-"
    if bools and isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            if nonfinite is not None:
                return nonfinite
            if general:
                return str(value)
        return f"{value:.{digits}{'g' if general else 'f'}}"
    return str(value)


def table_row(*cells: object) -> str:
    """A markdown table row of cells already written (`cell`): "| a | b |"."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table_head(*columns: str) -> list[str]:
    """A markdown table's first two lines: the column names, then the rule below them."""
    return [table_row(*columns), "|" + "---|" * len(columns)]
