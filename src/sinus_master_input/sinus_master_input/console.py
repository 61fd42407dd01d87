"""The scripted master console: trajectory and teleoperation chain as the master node builds
them (pure core).

The master node and the batch engine (`sinus_bringup.engine`) share these, so a scenario's
trajectory gives the same setpoints in the graph and in process: the trajectory is
sampled at the tick's stamp, ``t_ns * 1e-9`` seconds, and processed by
`teleop.TeleopProcessor` (following, no clutch, operator present) within the default
joint limits.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from sinus_common.joints import JointLimits
from sinus_master_input.teleop import DEFAULT_MOTION_SCALE as DEFAULT_MOTION_SCALE
from sinus_master_input.teleop import TeleopConfig, TeleopProcessor
from sinus_master_input.trajectories import Trajectory, make_trajectory

FloatArray = npt.NDArray[np.float64]

#: The console's defaults, per joint (the master node's parameters motion_scale and
#: velocity_limit, `params.MasterConfig`): DEFAULT_MOTION_SCALE [1] is the teleoperation
#: chain's (`teleop`), DEFAULT_VELOCITY_LIMIT [m/s, rad/s, rad/s, rad/s] the console's.
DEFAULT_VELOCITY_LIMIT: tuple[float, ...] = (0.05, 4.0, 5.0, 3.0)


def scripted_trajectory(name: str, *, seed: int = 0, duration_scale: float = 1.0) -> Trajectory:
    """The scripted trajectory `name`; `seed` sets the multisine's phases, `duration_scale`
    stretches every trajectory but `hold`. Raises ValueError (TypeError) on bad options."""
    options: dict[str, float | int] = {"seed": int(seed)} if name == "multisine" else {}
    if name != "hold":
        options["duration_scale"] = float(duration_scale)
    return make_trajectory(name, **options)


def console_teleop(
    trajectory: Trajectory,
    rate_hz: float,
    motion_scale: npt.ArrayLike = DEFAULT_MOTION_SCALE,
    velocity_limit: npt.ArrayLike = DEFAULT_VELOCITY_LIMIT,
) -> TeleopProcessor:
    """The teleoperation chain starting at the trajectory's first sample, within the
    default joint limits (`joints.JointLimits`)."""
    limits = JointLimits()
    q0 = trajectory.sample(0.0)[0]
    config = TeleopConfig(
        rate_hz=float(rate_hz),
        motion_scale=np.asarray(motion_scale),
        velocity_limit=np.asarray(velocity_limit),
        lower=limits.lower,
        upper=limits.upper,
    )
    return TeleopProcessor(config, q0)


def script_position(trajectory: Trajectory, t_ns: int) -> FloatArray:
    """The scripted master position at trajectory time `t_ns` [integer ns]."""
    q: FloatArray = trajectory.sample(t_ns * 1e-9)[0]
    return q
