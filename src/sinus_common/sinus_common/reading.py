"""Reading received messages into the cores' arrays, without importing a message package.

The functions read fields by name (`msg.name`, `msg.position`, `stamp.sec`...), so the
input gates and the safety cores that use them import neither rclpy nor message types;
building messages is `sinus_common.conversions`.
"""

from __future__ import annotations

from math import isfinite
from typing import Any

import numpy as np

from sinus_common.joints import JOINT_NAMES

NS_PER_S = 1_000_000_000


def stamp_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


class MessageError(ValueError):
    """A received message that cannot be used; the text says what is wrong and where."""


def joint_vector(msg: Any, channel: str, topic: str) -> np.ndarray:
    """One channel of a JointState as a (4,) array in JOINT_NAMES order.

    Raises MessageError when the names, the length or the values are unusable.
    """
    names = msg.name
    values = getattr(msg, channel)
    if len(values) != len(JOINT_NAMES):
        raise MessageError(
            f"{topic}: {channel} has {len(values)} values, expected {len(JOINT_NAMES)}"
        )
    if names != _NAMES:
        names = list(names)
        if sorted(names) != sorted(JOINT_NAMES):
            raise MessageError(f"{topic}: joint names {names} are not {_NAMES}")
        values = [values[names.index(n)] for n in JOINT_NAMES]
    # Four Python floats: a plain loop is several times cheaper than numpy's reductions.
    for x in values:
        if not isfinite(x):
            raise MessageError(f"{topic}: {channel} holds a non-finite value: {list(values)}")
    return np.array(values, dtype=float)


_NAMES = list(JOINT_NAMES)
