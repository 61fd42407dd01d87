"""Gamepad (``sensor_msgs/Joy``-shaped) input as a rate-controlled master console.

A stick deflection is a velocity command, integrated into a master position that the
teleoperation chain then treats exactly like a haptic handle's position. Two buttons
stand in for the console's foot pedals: the clutch, and the operator-presence (deadman)
switch that a real console senses at the head rest. The axes and buttons arrive as plain
sequences, so this module needs no rclpy; the node converts the message.

`JoyGate` checks each received message before the console uses it (as `InputGate` does
for joint messages): at least the axes and buttons the mapping reads, finite axes within
Joy's [-1, 1], buttons 0 or 1, a stamp later than the last accepted one. A bad message is
counted by reason and dropped; the node then treats it as no input (operator absent: the
master holds) until a good one comes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_common.reading import MessageError
from sinus_master_input.trajectories import JOINT_LOWER, JOINT_UPPER

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class JoyMapping:
    """Which axis drives which joint, how fast, and which buttons clutch and enable.

    ``axis_index[j]``: Joy axis driving joint ``j``, or None to leave that joint still.
    ``axis_sign[j]``: +1 or -1 (sticks read +1 for up/left on most pads). ``speed[j]``:
    master speed at full deflection [m/s, rad/s]. ``deadzone``: fraction of the axis range
    read as zero (sticks rarely centre at exactly 0); beyond it the axis is rescaled so the
    command grows continuously from 0. ``clutch_button``, ``deadman_button``: Joy button
    indices; the operator counts as present while the deadman button is held.
    ``lower``/``upper``: the master position is kept inside these [joint units], so holding
    a stick against a stop does not wind the master up far past where the slave can follow.
    Defaults fit an Xbox-style pad under the Linux joy driver (left stick: translation and
    rotation, right stick vertical: deflection, right stick horizontal: gripper; LB clutch,
    RB deadman).
    """

    axis_index: Sequence[int | None] = (1, 0, 4, 3)
    axis_sign: Sequence[float] = (1.0, -1.0, 1.0, -1.0)
    speed: Sequence[float] = (0.010, 1.0, 1.0, 1.0)
    deadzone: float = 0.1
    clutch_button: int = 4
    deadman_button: int = 5
    lower: Sequence[float] = JOINT_LOWER
    upper: Sequence[float] = JOINT_UPPER

    def __post_init__(self) -> None:
        if len(self.axis_index) != N_JOINTS:
            raise ValueError(f"axis_index must have {N_JOINTS} entries, got {len(self.axis_index)}")
        indices: list[int | None] = []
        for joint, index in zip(JOINT_NAMES, self.axis_index, strict=True):
            if index is not None and (isinstance(index, bool) or int(index) != index or index < 0):
                raise ValueError(
                    f"axis_index for {joint} must be an index >= 0 or None, got {index}"
                )
            indices.append(None if index is None else int(index))
        used = [i for i in indices if i is not None]
        if len(used) != len(set(used)):
            raise ValueError(f"axis_index maps one axis to several joints: {indices}")
        object.__setattr__(self, "axis_index", tuple(indices))
        for name in ("axis_sign", "speed", "lower", "upper"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (N_JOINTS,) or not np.all(np.isfinite(arr)):
                raise ValueError(
                    f"{name} must be {N_JOINTS} finite numbers, got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, tuple(float(v) for v in arr))
        if any(s not in (-1.0, 1.0) for s in self.axis_sign):
            raise ValueError(f"axis_sign must be +1 or -1 per joint, got {self.axis_sign}")
        if any(v < 0.0 for v in self.speed):
            raise ValueError(f"speed must be >= 0 per joint, got {self.speed}")
        if not (math.isfinite(self.deadzone) and 0.0 <= self.deadzone < 1.0):
            raise ValueError(f"deadzone must be in [0, 1), got {self.deadzone}")
        for name in ("clutch_button", "deadman_button"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"{name} must be an index >= 0, got {value}")
        if self.clutch_button == self.deadman_button:
            raise ValueError(
                f"clutch_button and deadman_button must differ, both are {self.clutch_button}"
            )
        for j, joint in enumerate(JOINT_NAMES):
            if not self.lower[j] < self.upper[j]:
                raise ValueError(f"lower must be < upper for {joint}")

    @property
    def min_axes(self) -> int:
        """Shortest ``axes`` list this mapping can read."""
        used = [i for i in self.axis_index if i is not None]
        return max(used) + 1 if used else 0

    @property
    def min_buttons(self) -> int:
        """Shortest ``buttons`` list this mapping can read."""
        return max(self.clutch_button, self.deadman_button) + 1


class JoyIntegrator:
    """Integrates stick rates into a master position, one Joy message (or timer tick) at a time."""

    def __init__(self, mapping: JoyMapping, q0: Sequence[float] | FloatArray) -> None:
        self.mapping = mapping
        q = np.array(q0, dtype=np.float64)
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q0 must be {N_JOINTS} finite numbers, got {q0!r}")
        self._lower = np.array(mapping.lower)
        self._upper = np.array(mapping.upper)
        self._q = np.clip(q, self._lower, self._upper)
        self._gain = np.array(mapping.axis_sign) * np.array(mapping.speed)
        self._joint_axis = [(j, i) for j, i in enumerate(mapping.axis_index) if i is not None]
        self._rate = np.zeros(N_JOINTS)

    @property
    def master_q(self) -> FloatArray:
        return self._q.copy()

    def axis_command(self, value: float) -> float:
        """Deadzone and rescale one axis reading to [-1, 1]."""
        dz = self.mapping.deadzone
        magnitude = min(abs(value), 1.0)
        if magnitude <= dz:
            return 0.0
        return math.copysign((magnitude - dz) / (1.0 - dz), value)

    def step(
        self, axes: Sequence[float], buttons: Sequence[int], dt: float
    ) -> tuple[FloatArray, bool, bool]:
        """Integrate over ``dt`` [s]: returns ``(master_q (4,), clutch, operator_present)``.

        An entirely empty message (no axes, no buttons: nothing received yet) means no
        input: the master stays where it is, clutch released, operator absent, so the slave
        holds. ``dt = 0`` (the first tick) integrates nothing. Raises ValueError, leaving the
        position unchanged, when a non-empty message is too short for the mapping, an axis
        is not finite, or ``dt`` is negative or not finite.
        """
        m = self.mapping
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        if len(axes) == 0 and len(buttons) == 0:
            return self._q.copy(), False, False
        if len(axes) < m.min_axes:
            joint, index = max(self._joint_axis, key=lambda ji: ji[1])
            raise ValueError(
                f"Joy message has {len(axes)} axes but axis_index {index} "
                f"({JOINT_NAMES[joint]}) needs at least {index + 1}"
            )
        if len(buttons) < m.min_buttons:
            raise ValueError(
                f"Joy message has {len(buttons)} buttons but clutch_button={m.clutch_button} "
                f"and deadman_button={m.deadman_button} need at least {m.min_buttons}"
            )
        rate = self._rate
        for j, index in self._joint_axis:
            value = float(axes[index])
            if not math.isfinite(value):
                raise ValueError(f"axis {index} ({JOINT_NAMES[j]}) is not finite: {value}")
            rate[j] = self.axis_command(value)
        rate *= self._gain
        self._q += rate * dt
        np.clip(self._q, self._lower, self._upper, out=self._q)
        clutch = bool(buttons[m.clutch_button])
        operator_present = bool(buttons[m.deadman_button])
        return self._q.copy(), clutch, operator_present


#: Why a Joy message is dropped (the keys of `JoyGate.rejected`; of gates.REASONS).
JOY_REASONS = ("malformed", "out_of_range", "out_of_order")


class JoyInputError(MessageError):
    """A received Joy message that cannot be used; the text says what is wrong."""


class JoyGate(InputGate):
    """The checks of the /joy subscription; `accept` returns the usable axes and buttons.

    An `InputGate` with no joint channels: it counts as one (`accepted`, `rejected` by
    reason, `dropped`, `last_error`), so `safety.status_of_gates` reports it the same
    way, and takes stamps as one (after the last accepted). No clock check: a joystick
    driver stamps with the wall clock, whatever clock the master runs on (lock-step: the
    plant's /clock).
    """

    def __init__(self, mapping: JoyMapping, topic: str = "/joy") -> None:
        super().__init__(topic, ())
        self.mapping = mapping

    def _reject(self, reason: str, text: str) -> JoyInputError:
        return JoyInputError(str(super()._reject(reason, text)))

    def accept(  # type: ignore[override]
        self, t_ns: int, axes: Sequence[float], buttons: Sequence[int]
    ) -> tuple[list[float], list[int]]:
        """(axes, buttons) of a good message stamped `t_ns` [ns]; raises JoyInputError
        (counted in `rejected`, the gate's state otherwise unchanged) for a bad one."""
        m = self.mapping
        try:
            stamp = int(t_ns)
            values = [float(v) for v in axes]
            pressed = [int(b) for b in buttons]
        except (TypeError, ValueError, OverflowError) as exc:
            raise self._reject("malformed", f"unreadable message ({exc})") from exc
        if len(values) < m.min_axes or len(pressed) < m.min_buttons:
            raise self._reject(
                "malformed",
                f"{len(values)} axes and {len(pressed)} buttons; the mapping reads "
                f"at least {m.min_axes} axes and {m.min_buttons} buttons",
            )
        for i, v in enumerate(values):
            if not math.isfinite(v):
                raise self._reject("malformed", f"axis {i} is not finite: {v}")
        for i, b in enumerate(pressed):
            if b not in (0, 1):
                raise self._reject("malformed", f"button {i} is {b}, not 0 or 1")
        for i, v in enumerate(values):
            if not -1.0 <= v <= 1.0:
                raise self._reject("out_of_range", f"axis {i} = {v:g} outside [-1, 1]")
        self.take_stamp(stamp, None)
        return values, pressed
