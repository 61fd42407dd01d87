"""The controller node as its tests drive it: publishers captured in lists, the clocks
(steady, wall, node) and the graph query replaced by fakes, so nothing sleeps.

Each test module adds its own input helpers (its own stamps and default setpoints).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sinus_common.testing import build_node, capture

SLAVE_SETPOINT = "/slave/setpoint_js"
MASTER_SETPOINT = "/master/setpoint_js"
#: The fake wall clock's epoch: wall_time() = EPOCH + the steady clock.
EPOCH = 1_700_000_000.0


class ControllerHarness:
    """A ControllerNode (lock-step unless `use_sim_time=False` is given) whose commands,
    gains and diagnostics append to lists; `wall` is the steady clock [s], `now` the
    node clock [ns], `publishers` what the graph shows on each topic."""

    def __init__(self, context: Any, **params: Any) -> None:
        from sinus_ftc_controller.controller_node import ControllerNode

        params.setdefault("use_sim_time", True)
        # every change of level published at once (the real-time gap has a test of its own)
        params.setdefault("realtime_diagnostics_gap_s", 0.0)
        self.node = build_node(ControllerNode, context, **params)
        self.commands: list[Any] = []
        self.gains: list[Any] = []
        self.diagnostics: list[Any] = []
        capture(
            self.node,
            pub_command=self.commands,
            pub_gains=self.gains,
            pub_diag=self.diagnostics,
        )
        self.wall = 100.0
        self.now = 0
        self.publishers: dict[str, list[str]] = {
            MASTER_SETPOINT: ["/master"],
            SLAVE_SETPOINT: ["/bridge"],
        }
        self.node.wall_clock = lambda: self.wall
        self.node.wall_time = lambda: EPOCH + self.wall
        self.node.now_ns = lambda: self.now
        self.node.publisher_query = lambda topic: list(self.publishers.get(topic, []))

    def close(self) -> None:
        self.node.destroy_node()

    def status(self, name: str) -> tuple[int, str, dict[str, str]]:
        """(level, message, values) of the status `name` in the last /diagnostics."""
        status = next(s for s in self.diagnostics[-1].status if s.name == name)
        return status.level[0], status.message, {kv.key: kv.value for kv in status.values}


def effort(msg: Any) -> np.ndarray:
    return np.asarray(msg.effort)


def stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
