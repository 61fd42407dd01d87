"""Several of the graph's nodes in one process: `ros2 run sinus_bringup compose NODE
[NODE ...] [--ros-args ...]`.

Each node keeps its own name, parameters (the parameter file's section of that name)
and topics; one executor thread runs all their callbacks (`sinus_common.node.run_nodes`).
The orchestration's `--layout composed` starts the graph this way (`run.graph.LAYOUTS`).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable

from sinus_bringup.run.graph import NODE_CLASSES


def node_class(name: str) -> Callable[[], object]:
    """The class of the graph's node `name` (NODE_CLASSES), imported."""
    module, cls = NODE_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), cls)  # type: ignore[no-any-return]


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    names, ros_args = argv[:cut], argv[cut:]
    unknown = [n for n in names if n not in NODE_CLASSES]
    if not names or unknown:
        what = f"unknown node {', '.join(unknown)}" if unknown else "no node named"
        print(
            f"error: compose: {what}; the graph's nodes: {', '.join(NODE_CLASSES)}",
            file=sys.stderr,
        )
        raise SystemExit(2)
    if len(set(names)) != len(names):
        print("error: compose: a node is named twice", file=sys.stderr)
        raise SystemExit(2)
    from sinus_common.node import run_nodes

    factories = [node_class(n) for n in names]
    raise SystemExit(run_nodes(factories, ["compose", *ros_args]))  # type: ignore[arg-type]


if __name__ == "__main__":
    main()
