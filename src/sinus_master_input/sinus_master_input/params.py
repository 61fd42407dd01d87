"""The master node's parameters as one frozen, validated struct (no rclpy).

`MasterConfig` holds every ROS parameter of the master node (name, default, description
with unit, range); the node gets it with `declare_struct`, the batch engine with
`sinus_common.params.from_mapping`. The console's defaults are `console`'s constants.
"""

from __future__ import annotations

from dataclasses import dataclass

from sinus_common.params import param
from sinus_master_input.console import DEFAULT_MOTION_SCALE, DEFAULT_VELOCITY_LIMIT

#: Where the master's motion comes from.
INPUTS = ("script", "joy")


@dataclass(frozen=True)
class MasterConfig:
    input: str = param("script", f"Master input: one of {INPUTS}.")
    trajectory: str = param(
        "sinus_access", "Scripted trajectory: sinus_access, multisine, steps or hold."
    )
    duration_scale: float = param(
        1.0, "Time scale of the scripted trajectory (2: twice as slow).", low=0.1, high=100.0
    )
    seed: int = param(0, "Seed of the multisine phases.", low=0, high=2**31 - 1)
    rate_hz: float = param(500.0, "Setpoint rate in real-time mode [Hz].", low=1.0, high=5000.0)
    motion_scale: tuple[float, ...] = param(
        DEFAULT_MOTION_SCALE, "Slave increment per master increment, per joint."
    )
    velocity_limit: tuple[float, ...] = param(
        DEFAULT_VELOCITY_LIMIT, "Setpoint velocity limit per joint [m/s, rad/s, rad/s, rad/s]."
    )
    diagnostics_every: int = param(
        500, "Publish /diagnostics every N ticks (and on change).", low=1, high=1000000
    )

    def validate(self) -> None:
        if self.input not in INPUTS:
            raise ValueError(f"parameter input: '{self.input}' is not one of {INPUTS}")
