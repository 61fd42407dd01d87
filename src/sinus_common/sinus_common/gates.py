"""Checking every received joint message before anything uses it (fail safe on bad input).

One `InputGate` per subscription. A message is accepted only if it has exactly the four
joints (by name, in any order), the channels the subscriber reads with four finite
values each, values within the physical range of the slave (joint limits widened by a
margin for positions, a speed bound for velocities, the torque limit for efforts), and a
stamp later than the last accepted one and not far from the receiving node's clock.
Anything else raises `MessageError` naming the topic and what is wrong, and is counted
by reason; the caller drops it, so a bad message never reaches a torque.

Pure Python and numpy; the nodes call it from their callbacks, and the property tests
drive it with arbitrary messages.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import MessageError, joint_vector, stamp_ns

FloatArray = npt.NDArray[np.float64]

#: Reasons a message is rejected (the keys of `InputGate.rejected`).
REASONS = ("malformed", "out_of_range", "out_of_order", "stale_or_future")


@dataclass(frozen=True)
class PhysicalRange:
    """What a joint message of the slave can hold, per channel, (4,) arrays [SI]."""

    position_low: FloatArray
    position_high: FloatArray
    velocity_max: FloatArray
    effort_max: FloatArray

    @staticmethod
    def of_slave(
        lower: npt.ArrayLike,
        upper: npt.ArrayLike,
        torque_limit: npt.ArrayLike,
        *,
        margin: float = 0.25,
        velocity_max: npt.ArrayLike = (1.0, 50.0, 50.0, 50.0),
    ) -> PhysicalRange:
        """Joint limits widened by `margin` of each joint's range (room for encoder
        noise and the sensor faults the diagnosis must see), |velocity| up to
        `velocity_max` [m/s, rad/s], |effort| up to twice `torque_limit` (a torque
        sensor's reading of a saturated drive plus its noise and faults)."""
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        span = hi - lo
        return PhysicalRange(
            position_low=lo - margin * span,
            position_high=hi + margin * span,
            velocity_max=np.asarray(velocity_max, dtype=float),
            effort_max=2.0 * np.asarray(torque_limit, dtype=float),
        )

    def violation(self, channel: str, values: FloatArray) -> str | None:
        if channel == "position":
            low, high = self.position_low, self.position_high
        else:
            high = self.velocity_max if channel == "velocity" else self.effort_max
            low = -high
        bad = (values < low) | (values > high)
        if not bad.any():
            return None  # the common case: no text built
        j = int(np.argmax(bad))
        return f"{channel}[{JOINT_NAMES[j]}] = {values[j]:g} outside [{low[j]:g}, {high[j]:g}]"


class InputGate:
    """The checks of one subscription; `accept` returns the stamp and the channels."""

    def __init__(
        self,
        topic: str,
        channels: Sequence[str],
        physical: PhysicalRange | None = None,
        *,
        clock_tolerance_ns: int = 500_000_000,
    ) -> None:
        self.topic = topic
        self.channels = tuple(channels)
        self.physical = physical
        self.clock_tolerance_ns = int(clock_tolerance_ns)
        self.last_ns: int | None = None
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.last_error = ""

    @property
    def dropped(self) -> int:
        return int(sum(self.rejected.values()))

    def _reject(self, reason: str, text: str) -> MessageError:
        self.rejected[reason] += 1
        self.last_error = f"{self.topic}: {text}"
        return MessageError(self.last_error)

    def accept(self, msg: Any, now_ns: int | None = None) -> tuple[int, dict[str, FloatArray]]:
        """(stamp ns, {channel: (4,) array in JOINT_NAMES order}) of a good message.

        `now_ns`: the receiving node's clock (None: not checked). Raises MessageError
        (counted in `rejected`) for a bad one; the gate's state is then unchanged.
        """
        try:
            t_ns = stamp_ns(msg.header.stamp)
            values = {c: joint_vector(msg, c, self.topic) for c in self.channels}
        except MessageError as exc:
            self.rejected["malformed"] += 1
            self.last_error = str(exc)
            raise
        except (AttributeError, TypeError, ValueError, OverflowError) as exc:
            raise self._reject("malformed", f"unreadable message ({exc})") from exc
        if self.physical is not None:
            for channel, v in values.items():
                problem = self.physical.violation(channel, v)
                if problem is not None:
                    raise self._reject("out_of_range", problem)
        self.take_stamp(t_ns, now_ns)
        return t_ns, values

    def take_stamp(self, t_ns: int, now_ns: int | None) -> None:
        """The stamp checks (after the last accepted one, near the node's clock); on
        success the message counts as accepted and its stamp is the new last one."""
        if self.last_ns is not None and t_ns <= self.last_ns:
            raise self._reject(
                "out_of_order",
                f"stamp {t_ns * 1e-9:.6f} s is not after the last one, {self.last_ns * 1e-9:.6f} s",
            )
        if now_ns is not None and abs(t_ns - now_ns) > self.clock_tolerance_ns:
            raise self._reject(
                "stale_or_future",
                f"stamp {t_ns * 1e-9:.6f} s is {(t_ns - now_ns) * 1e-9:+.3f} s from the "
                f"node's clock (tolerance {self.clock_tolerance_ns * 1e-9:g} s)",
            )
        self.last_ns = t_ns
        self.accepted += 1


def counts(gates: Sequence[InputGate]) -> dict[str, int]:
    """Rejected messages by reason over several gates (for /diagnostics and stats)."""
    total: Counter[str] = Counter()
    for gate in gates:
        total.update(gate.rejected)
    return {reason: int(total.get(reason, 0)) for reason in REASONS}
