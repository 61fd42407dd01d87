"""One-line descriptions of YAML syntax errors, for the configuration loaders' messages.

PyYAML's own text spans several lines (with the offending line and a caret); a user
error should be one line naming the file, the place and the problem.
"""

from __future__ import annotations

import yaml


def describe(exc: yaml.YAMLError) -> str:
    """ "line L, column C: <problem> (<context>)" for a YAML syntax error."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    context = getattr(exc, "context", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{problem}" + (f" ({context})" if context else "")
