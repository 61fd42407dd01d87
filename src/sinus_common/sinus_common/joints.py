"""Joint order, default joint limits and the configuration error of the slave manipulator.

The slave has four motor-driven joints (paper section 2.1, Figs. 5-6), in this order on
every topic and in every array of the project:

0. ``translation``: insertion of the continuum module along the insertion axis [m].
1. ``rotation``: rotation of the module about the insertion axis [rad].
2. ``deflection``: total bending angle of the continuum module [rad].
3. ``gripper``: jaw opening angle of the gripper [rad].
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

JOINT_NAMES: tuple[str, ...] = ("translation", "rotation", "deflection", "gripper")
N_JOINTS = 4

# Table 1 gives the 270 deg maximum bending of the module; the paper gives neither the
# insertion stroke nor the jaw opening, so those two ranges are assumptions.
DEFAULT_LOWER: tuple[float, float, float, float] = (0.0, -math.pi, 0.0, 0.0)
DEFAULT_UPPER: tuple[float, float, float, float] = (0.040, math.pi, 1.5 * math.pi, math.pi / 3.0)


class ConfigError(ValueError):
    """A configuration file is unreadable or holds a missing, unknown or invalid field.

    The message always names the file and the field, so that an operator can fix it.
    """

    def __init__(self, source: str | os.PathLike[str], key: str, problem: str) -> None:
        self.source = os.fspath(source)
        self.key = key
        self.problem = problem
        super().__init__(f"{self.source}: {key}: {problem}")


def checked_joint_vector(values: npt.ArrayLike, name: str) -> FloatArray:
    """A finite (4,) float copy of ``values``, or a ValueError naming ``name``."""
    vector = np.array(values, dtype=np.float64)
    if vector.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape ({N_JOINTS},), got {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be finite, got {vector.tolist()}")
    return vector


def _frozen_vector(values: npt.ArrayLike, name: str) -> FloatArray:
    vector = checked_joint_vector(values, name)
    vector.flags.writeable = False
    return vector


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Position limits of the four joints, SI units, in JOINT_NAMES order.

    Defaults: translation [0, 0.040] m (insertion stroke, assumption), rotation [-pi, pi]
    rad, deflection [0, 3*pi/2] rad (Table 1: 270 deg maximum bending), gripper
    [0, pi/3] rad (jaw opening, assumption). The arrays are read-only.
    """

    lower: FloatArray = field(default_factory=lambda: np.array(DEFAULT_LOWER))
    upper: FloatArray = field(default_factory=lambda: np.array(DEFAULT_UPPER))

    def __post_init__(self) -> None:
        lower = _frozen_vector(self.lower, "lower")
        upper = _frozen_vector(self.upper, "upper")
        if not np.all(lower < upper):
            raise ValueError(
                f"lower limits {lower.tolist()} must be below upper limits {upper.tolist()}"
            )
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    def clip(self, q: FloatArray) -> FloatArray:
        """``q`` clamped into [lower, upper], as a new array."""
        return np.clip(q, self.lower, self.upper)

    def contains(self, q: FloatArray, *, tolerance: float = 0.0) -> bool:
        """True when every joint of ``q`` lies within the limits (widened by ``tolerance``)."""
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))
