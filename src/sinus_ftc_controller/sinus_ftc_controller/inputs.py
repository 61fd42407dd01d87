"""The controller's input gates: one per subscription (no rclpy).

Every subscription has an `InputGate` (names, finiteness, order; states and setpoints
also the slave's physical range, estimates the estimate range): a bad message is
dropped and counted (`dropped[topic]`, `controller: input`), never used for a torque.
Only accepted stamps advance a gate, so the good message of a stamp is still taken after
a bad one. Messages are read by attribute (duck-typed), as the gates read them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sinus_common import contract
from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import stamp_ns
from sinus_robot_sim.dynamics import PlantParams
from sinus_robot_sim.ranges import estimate_range, input_range


def is_empty_setpoint(msg: Any) -> bool:
    """The lock-step "nothing delivered" marker: joint names, no positions, no velocities."""
    try:
        return len(msg.name) > 0 and len(msg.position) == 0 and len(msg.velocity) == 0
    except (AttributeError, TypeError):
        return False


def stamp_or_none(msg: Any) -> int | None:
    """The message's stamp [ns], None when it has none readable."""
    try:
        return stamp_ns(msg.header.stamp)
    except (AttributeError, TypeError, ValueError, OverflowError):
        return None


class SetpointGate(InputGate):
    """The setpoint stream's gate: also accepts the "nothing delivered" marker (the four
    joint names, no positions and velocities), with no channels; it takes part in the
    order check like any other message of the stream."""

    def accept(self, msg: Any, now_ns: int | None = None) -> tuple[int, dict[str, np.ndarray]]:
        if not is_empty_setpoint(msg):
            return super().accept(msg, now_ns)
        try:
            t_ns = stamp_ns(msg.header.stamp)
            names = [str(n) for n in msg.name]
        except (AttributeError, TypeError, ValueError, OverflowError) as exc:
            raise self._reject("malformed", f"unreadable message ({exc})") from exc
        if sorted(names) != sorted(JOINT_NAMES):
            raise self._reject("malformed", f"joint names {names} are not {list(JOINT_NAMES)}")
        self.take_stamp(t_ns, now_ns)
        return t_ns, {}


@dataclass
class ControllerGates:
    """The gates of the controller's four inputs; `used` those of the law in use."""

    state: InputGate
    setpoint: SetpointGate
    actuator: InputGate
    encoder: InputGate
    used: list[InputGate]

    def overtaken(self, setpoint_msg: Any) -> bool:
        """The setpoint message is stamped at or before the last one taken (a link that
        reorders: its older setpoint is not used)."""
        t, last = stamp_or_none(setpoint_msg), self.setpoint.last_ns
        return t is not None and last is not None and t <= last

    @classmethod
    def build(
        cls, nominal: PlantParams, *, tolerance_ns: int, uses_estimates: bool
    ) -> ControllerGates:
        physical = input_range(nominal)
        estimates = estimate_range(nominal)
        state = InputGate(
            contract.MEASURED_JS.name,
            ("position", "velocity"),
            physical,
            clock_tolerance_ns=tolerance_ns,
        )
        setpoint = SetpointGate(
            contract.SLAVE_SETPOINT_JS.name,
            ("position", "velocity"),
            physical,
            clock_tolerance_ns=tolerance_ns,
        )
        actuator = InputGate(
            contract.FDI_STATE_ESTIMATE.name,
            ("effort",),
            estimates,
            clock_tolerance_ns=tolerance_ns,
        )
        encoder = InputGate(
            contract.FDI_SENSOR_FAULT_ESTIMATE.name,
            ("position",),
            estimates,
            clock_tolerance_ns=tolerance_ns,
        )
        used: list[InputGate] = [state, setpoint]
        if uses_estimates:
            used += [actuator, encoder]
        return cls(state, setpoint, actuator, encoder, used)
