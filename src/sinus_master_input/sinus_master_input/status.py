"""What the master node says on /diagnostics, and when (pure: no rclpy, no messages).

One status per joint, `master: <joint>` (the console state: OK while following, WARN when
clutched or the operator is absent), and `master: input`, what the /joy gate dropped.
They go out on the first tick, when the console state or the input status's level
changes, and every `diagnostics_every` ticks. A status is the tuple
`conversions.diagnostic_status` takes: (name, hardware_id, level, message, values).
"""

from __future__ import annotations

from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES
from sinus_common.safety import OK, WARN, status_of_gates
from sinus_master_input.teleop import TeleopState

INPUT_STATUS = "master: input"

Status = tuple[str, str, int, str, dict[str, object]]


def console_statuses(
    state: TeleopState, message: str, source: str, gate: InputGate, hardware_id: str
) -> list[Status]:
    """Every joint's console state and the input status of `gate`; `source`: the
    master's input (script or joy)."""
    level = OK if state == TeleopState.FOLLOWING else WARN
    values: dict[str, object] = {"state": state.name.lower(), "input": source}
    out: list[Status] = [
        (f"master: {name}", name, level, message, dict(values)) for name in JOINT_NAMES
    ]
    input_level, text, input_values = status_of_gates([gate])
    input_values["input"] = source
    out.append((INPUT_STATUS, hardware_id, input_level, text, input_values))
    return out


class ConsoleDiagnostics:
    """Whether a tick publishes the master's /diagnostics: when the console state or the
    input status's level changed since they last went out, and every `every` ticks."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.ticks = 0
        self.last_state: TeleopState | None = None
        self.input_level: int | None = None  # of the input status last published

    def due(self, state: TeleopState, gate: InputGate) -> bool:
        """One tick in `state` with `gate` as it stands; True: publish them now."""
        self.ticks += 1
        input_level = status_of_gates([gate])[0]
        if (
            state != self.last_state
            or input_level != self.input_level
            or self.ticks % self.every == 0
        ):
            self.last_state = state
            self.input_level = input_level
            return True
        return False
