"""Teleoperation processing between the master handle and the slave setpoint.

Per control step (``TeleopProcessor.step``), in this order:

1. tremor filter on the master position (always running, also while clutched or with the
   operator absent, so its output has no transient when following resumes);
2. state: OPERATOR_ABSENT beats CLUTCHED beats FOLLOWING;
3. following: ``target = anchor_slave + motion_scale * (filtered_master - anchor_master)``,
   the incremental (relative) mapping of the da Vinci Research Kit teleoperation; on every
   entry into FOLLOWING both anchors are re-captured, so the slave resumes from where it is
   without a jump. Clutched or absent: the target is the held setpoint;
4. joint limits (clamp the target), then the velocity limit (at most
   ``velocity_limit / rate_hz`` per joint per step). Clamping first means a setpoint
   never jumps onto a stop: it slews there like any other motion.

The setpoint velocity ``qd`` is the backward difference of the setpoint sequence,
``(q_k - q_{k-1}) * rate_hz``: it is exactly consistent with the published positions
(a controller integrating it reproduces them), it respects the velocity limit by
construction, and it is zero while the setpoint holds.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import signal

from sinus_common.joints import JOINT_NAMES, N_JOINTS, checked_joint_vector
from sinus_master_input.trajectories import JOINT_LOWER, JOINT_UPPER

FloatArray = npt.NDArray[np.float64]
#: A per-joint vector as accepted from callers (stored in the config as a tuple).
JointVector = Sequence[float] | FloatArray
#: Slave increment per master increment, per joint [1]: 1 passes the master's motion
#: through (also the console's, `console.DEFAULT_MOTION_SCALE`).
DEFAULT_MOTION_SCALE: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)


def _tuple4(value: JointVector, name: str) -> tuple[float, ...]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {N_JOINTS} numbers, got {value!r}") from exc
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have {N_JOINTS} values (one per joint), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class TeleopConfig:
    """Validated parameters of the teleoperation chain.

    Vectors are per joint in ``JOINT_NAMES`` order and stored as tuples (hashable, safe to
    share). ``motion_scale``: slave increment per master increment (dimensionless, > 0;
    the dVRK scales translation down, e.g. 0.2-0.5, for precision; 1 passes a slave-space
    script through). ``velocity_limit``: setpoint speed cap [m/s, rad/s]. ``lower``/``upper``:
    joint limits of the setpoint. ``tremor_cutoff_hz``/``tremor_order``: Butterworth
    low-pass on the master motion. ``anchor_on``: on re-entering FOLLOWING, anchor the slave
    side at the held ``"setpoint"`` (no jump at all) or at the ``"measured"`` slave position
    when given (the setpoint then slews to it at the velocity limit).
    """

    rate_hz: float = 500.0
    motion_scale: JointVector = DEFAULT_MOTION_SCALE
    # The chain's own cautious default; the console's is console.DEFAULT_VELOCITY_LIMIT.
    velocity_limit: JointVector = (0.02, 2.5, 2.5, 2.5)
    lower: JointVector = JOINT_LOWER
    upper: JointVector = JOINT_UPPER
    tremor_cutoff_hz: float = 4.0
    tremor_order: int = 4
    anchor_on: Literal["setpoint", "measured"] = "setpoint"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be positive and finite, got {self.rate_hz}")
        for name in ("motion_scale", "velocity_limit", "lower", "upper"):
            object.__setattr__(self, name, _tuple4(getattr(self, name), name))
        if min(self.motion_scale) <= 0.0:
            raise ValueError(f"motion_scale must be > 0 per joint, got {self.motion_scale}")
        if min(self.velocity_limit) <= 0.0:
            raise ValueError(f"velocity_limit must be > 0 per joint, got {self.velocity_limit}")
        for j, joint in enumerate(JOINT_NAMES):
            if not self.lower[j] < self.upper[j]:
                raise ValueError(
                    f"lower must be < upper for {joint}, got {self.lower[j]} >= {self.upper[j]}"
                )
        nyquist = 0.5 * self.rate_hz
        if not (math.isfinite(self.tremor_cutoff_hz) and 0.0 < self.tremor_cutoff_hz < nyquist):
            raise ValueError(
                f"tremor_cutoff_hz must be in (0, {nyquist:g}) Hz (Nyquist at rate_hz), "
                f"got {self.tremor_cutoff_hz}"
            )
        if isinstance(self.tremor_order, bool) or not 1 <= int(self.tremor_order) <= 8:
            raise ValueError(f"tremor_order must be an integer in [1, 8], got {self.tremor_order}")
        if int(self.tremor_order) != self.tremor_order:
            raise ValueError(f"tremor_order must be an integer, got {self.tremor_order}")
        if self.anchor_on not in ("setpoint", "measured"):
            raise ValueError(f"anchor_on must be 'setpoint' or 'measured', got {self.anchor_on!r}")


class TremorFilter:
    """Butterworth low-pass, second-order sections, stepped one sample at a time.

    Designed once with ``scipy.signal.butter`` (bilinear transform, cutoff pre-warped, so
    the -3 dB point is exactly ``cutoff_hz`` at ``rate_hz``). Each step runs the sections
    in transposed direct form II on a ``(n_channels,)`` vector with preallocated state:
    a few numpy operations on small arrays and no scipy call.
    """

    def __init__(
        self, cutoff_hz: float, rate_hz: float, *, order: int = 4, n_channels: int = N_JOINTS
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        if not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < 0.5 * rate_hz):
            raise ValueError(f"cutoff_hz must be in (0, {0.5 * rate_hz:g}), got {cutoff_hz}")
        if order < 1:
            raise ValueError(f"order must be >= 1, got {order}")
        if n_channels < 1:
            raise ValueError(f"n_channels must be >= 1, got {n_channels}")
        self.cutoff_hz = float(cutoff_hz)
        self.rate_hz = float(rate_hz)
        self.order = int(order)
        self.n_channels = int(n_channels)
        self.sos: FloatArray = np.asarray(
            signal.butter(self.order, self.cutoff_hz, btype="low", fs=self.rate_hz, output="sos"),
            dtype=np.float64,
        )
        # State after a long constant unit input, per section: scaled by the value in reset().
        self._zi_unit: FloatArray = np.asarray(signal.sosfilt_zi(self.sos), dtype=np.float64)
        self._coeffs = [
            tuple(float(c) for c in (b0, b1, b2, a1, a2)) for b0, b1, b2, _a0, a1, a2 in self.sos
        ]
        self._z = np.zeros((len(self.sos), 2, self.n_channels))
        self._x = np.zeros(self.n_channels)
        self._tmp = np.zeros(self.n_channels)

    def reset(self, value: Sequence[float] | FloatArray | float) -> None:
        """Put the filter in steady state at ``value``: the next output equals it, no transient."""
        v = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.n_channels,))
        if not np.all(np.isfinite(v)):
            raise ValueError(f"reset value must be finite, got {v.tolist()}")
        np.multiply(self._zi_unit[:, :, None], v[None, None, :], out=self._z)

    def step(self, x: FloatArray) -> FloatArray:
        """Filter one sample ``x`` (n_channels,) and return the output (a new array)."""
        xs = self._x
        np.copyto(xs, x)
        tmp = self._tmp
        for (b0, b1, b2, a1, a2), z in zip(self._coeffs, self._z, strict=True):
            # Transposed direct form II: y = b0 x + z0; z0' = b1 x - a1 y + z1; z1' = b2 x - a2 y.
            y = b0 * xs + z[0]
            np.multiply(b1, xs, out=tmp)
            tmp -= a1 * y
            tmp += z[1]
            z[0] = tmp
            np.multiply(b2, xs, out=z[1])
            z[1] -= a2 * y
            xs[:] = y
        return xs.copy()

    def frequency_response(self, freqs_hz: Sequence[float] | FloatArray) -> FloatArray:
        """Magnitude |H(e^{j 2 pi f / rate})| (linear) at ``freqs_hz``."""
        f = np.asarray(freqs_hz, dtype=np.float64)
        _, h = signal.sosfreqz(self.sos, worN=np.atleast_1d(f), fs=self.rate_hz)
        gain: FloatArray = np.abs(np.asarray(h, dtype=np.complex128)).reshape(f.shape)
        return gain


class TeleopState(enum.Enum):
    FOLLOWING = "following"
    CLUTCHED = "clutched"
    OPERATOR_ABSENT = "operator_absent"


@dataclass(frozen=True)
class TeleopOutput:
    """One step's setpoint: ``q`` (4,) and ``qd`` (4,) in SI units, the state, and why."""

    q: FloatArray
    qd: FloatArray
    state: TeleopState
    message: str
    velocity_limited: bool = False
    joint_limited: bool = False
    reanchored: bool = False


_STATE_MESSAGE = {
    TeleopState.FOLLOWING: "following",
    TeleopState.CLUTCHED: "clutched: slave holds, master free",
    TeleopState.OPERATOR_ABSENT: "operator absent: slave holds",
}


class TeleopProcessor:
    """Master position in, slave setpoint out, one call per control step (``1 / rate_hz``)."""

    def __init__(self, config: TeleopConfig, initial_slave_q: Sequence[float] | FloatArray) -> None:
        self.config = config
        self._lower = np.array(config.lower)
        self._upper = np.array(config.upper)
        self._scale = np.array(config.motion_scale)
        self._max_step = np.array(config.velocity_limit) / config.rate_hz
        self._rate = float(config.rate_hz)
        self.filter = TremorFilter(
            config.tremor_cutoff_hz, config.rate_hz, order=int(config.tremor_order)
        )
        q0 = checked_joint_vector(initial_slave_q, "initial_slave_q")
        # An encoder a hair outside the stops must not make every later setpoint illegal.
        self._setpoint = np.clip(q0, self._lower, self._upper)
        self._target = self._setpoint.copy()
        self._anchor_slave = self._setpoint.copy()
        self._anchor_master = np.zeros(N_JOINTS)
        self._filtered = np.zeros(N_JOINTS)
        self._delta = np.zeros(N_JOINTS)
        self._started = False
        self._state = TeleopState.OPERATOR_ABSENT

    @property
    def state(self) -> TeleopState:
        return self._state

    @property
    def setpoint(self) -> FloatArray:
        return self._setpoint.copy()

    def step(
        self,
        master_q: Sequence[float] | FloatArray,
        *,
        clutch: bool,
        operator_present: bool,
        slave_q: Sequence[float] | FloatArray | None = None,
    ) -> TeleopOutput:
        """Advance one control step; raises ValueError (state untouched) on a bad input."""
        master = checked_joint_vector(master_q, "master_q")
        measured = None if slave_q is None else checked_joint_vector(slave_q, "slave_q")

        if not self._started:
            # Start the filter at the first master sample so it does not ramp up from zero.
            self.filter.reset(master)
            self._started = True
        self._filtered = self.filter.step(master)

        if not operator_present:
            state = TeleopState.OPERATOR_ABSENT
        elif clutch:
            state = TeleopState.CLUTCHED
        else:
            state = TeleopState.FOLLOWING
        reanchored = state is TeleopState.FOLLOWING and self._state is not TeleopState.FOLLOWING
        self._state = state

        target = self._target
        if state is TeleopState.FOLLOWING:
            if reanchored:
                np.copyto(self._anchor_master, self._filtered)
                if self.config.anchor_on == "measured" and measured is not None:
                    np.clip(measured, self._lower, self._upper, out=self._anchor_slave)
                else:
                    np.copyto(self._anchor_slave, self._setpoint)
            np.subtract(self._filtered, self._anchor_master, out=target)
            target *= self._scale
            target += self._anchor_slave
        else:
            np.copyto(target, self._setpoint)

        notes: list[str] = []
        if reanchored:
            notes.append(f"re-anchored on the {self.config.anchor_on}")
        joint_limited = bool(np.any(target < self._lower) or np.any(target > self._upper))
        if joint_limited:
            notes.append(
                "at joint limit: " + self._names((target < self._lower) | (target > self._upper))
            )
        np.clip(target, self._lower, self._upper, out=target)
        delta = self._delta
        np.subtract(target, self._setpoint, out=delta)
        velocity_limited = bool(np.any(np.abs(delta) > self._max_step))
        if velocity_limited:
            notes.append("velocity limited: " + self._names(np.abs(delta) > self._max_step))
        np.clip(delta, -self._max_step, self._max_step, out=delta)
        # No clamp needed after the rate limit: the setpoint starts inside the limits and
        # moves towards a clamped target, so it stays inside (the limits are a box).
        q = self._setpoint + delta
        qd = (q - self._setpoint) * self._rate
        np.copyto(self._setpoint, q)

        message = _STATE_MESSAGE[state]
        if notes:
            # Built only on the (rare) steps where something noteworthy happens.
            message = f"{message} ({'; '.join(notes)})"
        return TeleopOutput(
            q=q,
            qd=qd,
            state=state,
            message=message,
            velocity_limited=velocity_limited,
            joint_limited=joint_limited,
            reanchored=reanchored,
        )

    @staticmethod
    def _names(mask: npt.NDArray[np.bool_]) -> str:
        return ", ".join(n for n, m in zip(JOINT_NAMES, mask, strict=True) if m)
