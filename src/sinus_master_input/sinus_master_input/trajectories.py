"""Scripted surgeon trajectories in slave joint space.

Every trajectory answers ``sample(t) -> (q, qd, qdd)``, three fresh ``(4,)`` arrays in the
joint order ``translation [m], rotation [rad], deflection [rad], gripper [rad]``. They are
pure functions of ``t`` (no wall clock, no global random state), twice continuously
differentiable, and they stay inside the slave's joint limits with :data:`LIMIT_MARGIN`
to spare, so the same script can drive the controller directly or a teleoperation chain.

Point-to-point motion uses the minimum-jerk (quintic) profile
``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, whose first and second derivatives vanish at
both ends: chaining or overlapping such moves keeps ``qdd`` continuous.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from sinus_common.joints import (
    DEFAULT_LOWER,
    DEFAULT_UPPER,
    JOINT_NAMES,
    N_JOINTS,
    checked_joint_vector,
)

FloatArray = npt.NDArray[np.float64]
Sample = tuple[FloatArray, FloatArray, FloatArray]

#: Slave joint limits: translation [m], rotation, deflection, gripper [rad], as the plant
#: defines them (one definition for the whole workspace).
JOINT_LOWER = DEFAULT_LOWER
JOINT_UPPER = DEFAULT_UPPER

#: Distance every scripted pose keeps from the joint limits (same units as the joints).
#: Absolute rather than a fraction of the range, because the home pose sits close to the
#: lower translation/deflection stops on purpose (2 mm, 0.05 rad) and must still be legal.
LIMIT_MARGIN: tuple[float, float, float, float] = (0.001, 0.1, 0.04, 0.04)

#: Peak of the normalised minimum-jerk velocity and acceleration (at tau = 1/2 and
#: tau = 1/2 -+ sqrt(3)/6): a move of size d over T seconds peaks at
#: 1.875 d/T and 5.7735 d/T^2. Used by tests and by callers sizing velocity limits.
MINIMUM_JERK_PEAK_VELOCITY = 1.875
MINIMUM_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)

#: The console's rest pose: 2 mm inserted, no rotation, slight bend, jaws open.
HOME_POSE: tuple[float, float, float, float] = (0.002, 0.0, 0.05, 0.9)


class Trajectory(Protocol):
    """What the master node needs from a scripted trajectory."""

    @property
    def duration(self) -> float:
        """Time span [s] the script is meant to run; it holds (or keeps going) after."""
        ...

    def sample(self, t: float) -> Sample:
        """``(q, qd, qdd)`` at time ``t`` [s], each shape (4,)."""
        ...


def _check_time(t: float) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"trajectory time must be finite, got {t}")
    return t


def check_within_margin(q: FloatArray, name: str) -> None:
    """Raise ValueError unless every joint of ``q`` is inside the limits less the margin."""
    lo = np.asarray(JOINT_LOWER) + np.asarray(LIMIT_MARGIN)
    hi = np.asarray(JOINT_UPPER) - np.asarray(LIMIT_MARGIN)
    for j, joint in enumerate(JOINT_NAMES):
        if not lo[j] <= q[j] <= hi[j]:
            raise ValueError(
                f"{name}: {joint} = {q[j]:.6g} is outside [{lo[j]:.6g}, {hi[j]:.6g}] "
                f"(joint limits less a margin of {LIMIT_MARGIN[j]:g})"
            )


def minimum_jerk(tau: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Normalised minimum-jerk profile and its derivatives w.r.t. ``tau``, clipped to [0, 1]."""
    x = np.clip(tau, 0.0, 1.0)
    x2 = x * x
    s = x2 * x * (10.0 + x * (-15.0 + 6.0 * x))
    ds = 30.0 * x2 * (1.0 + x * (-2.0 + x))
    dds = x * (60.0 + x * (-180.0 + 120.0 * x))
    return s, ds, dds


@dataclass(frozen=True)
class Move:
    """Joint ``joint`` moving to ``target`` by minimum jerk from ``t_start`` for ``duration``."""

    joint: int
    t_start: float
    duration: float
    target: float


class MinimumJerkSchedule:
    """A start pose plus minimum-jerk moves, superposed; moves of different joints may overlap.

    Each joint's moves must not overlap in time: then each joint is monotone between
    consecutive targets, so the whole trajectory stays in the hull of the waypoints and the
    limit check on the waypoints covers the whole time span.
    """

    def __init__(self, start: Sequence[float] | FloatArray, moves: Sequence[Move]) -> None:
        self._q0 = checked_joint_vector(start, "start")
        check_within_margin(self._q0, "start")
        ordered = sorted(moves, key=lambda m: (m.joint, m.t_start))
        last_target = self._q0.copy()
        last_end = np.full(N_JOINTS, -math.inf)
        t0, dur, delta = [], [], np.zeros((len(ordered), N_JOINTS))
        for i, move in enumerate(ordered):
            if not 0 <= move.joint < N_JOINTS:
                raise ValueError(f"move {move}: joint index must be in [0, {N_JOINTS})")
            if not (math.isfinite(move.t_start) and math.isfinite(move.target)):
                raise ValueError(f"move {move}: t_start and target must be finite")
            if not (math.isfinite(move.duration) and move.duration > 0.0):
                raise ValueError(f"move {move}: duration must be positive")
            j = move.joint
            if move.t_start < last_end[j] - 1e-12:
                raise ValueError(
                    f"moves of {JOINT_NAMES[j]} overlap at t = {move.t_start:g} s "
                    f"(previous move ends at {last_end[j]:g} s)"
                )
            waypoint = last_target.copy()
            waypoint[j] = move.target
            check_within_margin(waypoint, f"target of move {move}")
            t0.append(move.t_start)
            dur.append(move.duration)
            delta[i, j] = move.target - last_target[j]
            last_target[j] = move.target
            last_end[j] = move.t_start + move.duration
        self._t0 = np.array(t0, dtype=np.float64)
        self._inv_dur = 1.0 / np.array(dur, dtype=np.float64)
        self._delta = delta
        self._q_end = last_target
        self._duration = float(max(last_end.max(), 0.0))
        self.moves: tuple[Move, ...] = tuple(ordered)

    @property
    def duration(self) -> float:
        """End of the last move [s]."""
        return self._duration

    @property
    def start(self) -> FloatArray:
        return self._q0.copy()

    @property
    def end(self) -> FloatArray:
        """Pose after the last move."""
        return self._q_end.copy()

    def sample(self, t: float) -> Sample:
        t = _check_time(t)
        if self._t0.size == 0:
            return self._q0.copy(), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
        s, ds, dds = minimum_jerk((t - self._t0) * self._inv_dur)
        q = self._q0 + s @ self._delta
        qd = (ds * self._inv_dur) @ self._delta
        qdd = (dds * self._inv_dur * self._inv_dur) @ self._delta
        return q, qd, qdd


class Hold:
    """A constant pose: ``q`` with zero velocity and acceleration at all times."""

    def __init__(
        self, q: Sequence[float] | FloatArray = HOME_POSE, *, duration: float = 0.0
    ) -> None:
        self._q = checked_joint_vector(q, "q")
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be finite and >= 0, got {duration}")
        self._duration = float(duration)

    @property
    def duration(self) -> float:
        return self._duration

    def sample(self, t: float) -> Sample:
        _check_time(t)
        return self._q.copy(), np.zeros(N_JOINTS), np.zeros(N_JOINTS)


@dataclass(frozen=True)
class Phase:
    """A named step of the sinus-access manoeuvre: ``joint`` reaches ``target`` at ``t_end``."""

    name: str
    joint: int
    t_start: float
    t_end: float
    target: float


#: The manoeuvre at ``duration_scale = 1``: (phase, joint, start [s], end [s]).
#: Insertion, rotation and bending overlap by half a second each, as a surgeon starts
#: the next motion before the previous one has quite settled; the grasp waits for the
#: bend to finish (closing the jaws mid-bend would tear tissue), then a 1 s hold. The
#: durations keep the peak speeds (1.875 d/T) at 0.0175 m/s and 1.0-1.66 rad/s, under the
#: default teleoperation velocity limits, so a scripted run is never rate limited.
_SINUS_TIMELINE: tuple[tuple[str, int, float, float], ...] = (
    ("insert", 0, 0.5, 4.5),
    ("rotate", 1, 4.0, 6.5),
    ("bend", 2, 6.0, 10.0),
    ("grasp", 3, 10.0, 11.5),
    ("unbend", 2, 12.5, 16.0),
    ("unrotate", 1, 15.5, 18.0),
    ("retract", 0, 16.5, 19.5),
)
_SINUS_TOTAL = 20.0


class SinusAccess:
    """The sinus-access manoeuvre: insert, rotate, bend into the maxillary sinus, grasp, withdraw.

    From ``home`` (2 mm inserted, no rotation, 0.05 rad bend, jaws open 0.9 rad) the module
    is inserted to ``insertion_depth``, rotated by ``rotation``, bent to ``bend``, the jaws
    close to ``grip_closed``, the pose is held, and the module is withdrawn in reverse
    (unbend, unrotate, retract) with the jaws kept closed on the sample. The whole script
    lasts 20 s times ``duration_scale`` (19.5 s of motion and a 0.5 s settle at the end).
    """

    def __init__(
        self,
        *,
        duration_scale: float = 1.0,
        home: Sequence[float] = HOME_POSE,
        insertion_depth: float = 0.030,
        rotation: float = math.pi / 2.0,
        bend: float = math.pi,
        grip_closed: float = 0.1,
    ) -> None:
        if not (math.isfinite(duration_scale) and duration_scale > 0.0):
            raise ValueError(f"duration_scale must be positive, got {duration_scale}")
        q_home = checked_joint_vector(home, "home")
        targets = {
            "insert": insertion_depth,
            "rotate": rotation,
            "bend": bend,
            "grasp": grip_closed,
            "unbend": float(q_home[2]),
            "unrotate": float(q_home[1]),
            "retract": float(q_home[0]),
        }
        phases = tuple(
            Phase(name, joint, start * duration_scale, end * duration_scale, targets[name])
            for name, joint, start, end in _SINUS_TIMELINE
        )
        self._schedule = MinimumJerkSchedule(
            q_home,
            [Move(p.joint, p.t_start, p.t_end - p.t_start, p.target) for p in phases],
        )
        self.phases: tuple[Phase, ...] = phases
        self._duration = _SINUS_TOTAL * duration_scale

    @property
    def duration(self) -> float:
        return self._duration

    @property
    def home(self) -> FloatArray:
        return self._schedule.start

    def sample(self, t: float) -> Sample:
        return self._schedule.sample(t)


def _multisine_harmonics(n_total: int, k_min: int, k_max: int) -> list[int]:
    """``n_total`` distinct harmonic numbers, roughly log-spaced over ``[k_min, k_max]``.

    Log spacing puts as many lines per decade at 0.1-0.3 Hz as at 1-3 Hz, which is what
    identifying a low-pass mechanical joint needs; rounding is made strictly increasing
    so no two lines (of any joint) share a frequency.
    """
    if n_total > k_max - k_min + 1:
        raise ValueError(
            f"{n_total} distinct sines do not fit between harmonics {k_min} and {k_max}: "
            "lower n_sines, widen the band or lengthen period"
        )
    raw = np.geomspace(k_min, k_max, n_total)
    ks: list[int] = []
    for i, value in enumerate(raw):
        k = max(round(float(value)), ks[-1] + 1 if ks else k_min)
        # Keep room for the remaining lines below k_max.
        ks.append(min(k, k_max - (n_total - 1 - i)))
    return ks


class MultiSine:
    """Multi-sine excitation for identification, around an operating point, faded in.

    Per joint, ``n_sines`` sines of equal amplitude ``amplitude[j] / n_sines`` at distinct
    frequencies between ``f_min_hz`` and ``f_max_hz``, all harmonics of ``1/period`` so the
    signal is exactly periodic (leakage-free spectra over whole periods). Frequencies are
    interleaved over the joints: each joint has its own lines, so a MIMO identification can
    tell the joints' contributions apart. Since the sum of amplitudes is ``amplitude[j]``,
    ``|q - center| <= amplitude`` whatever the phases, and the limit check is exact.

    Phases are Schroeder's (low crest factor, deterministic) when ``seed`` is None, else
    uniform random from ``seed`` (a Generator, used as is, or an int seeding a fresh one).
    The excitation is multiplied by a minimum-jerk fade ``w(t)`` from 0 to 1 over
    ``fade_in`` seconds, so q starts at ``center`` at rest and stays C2.

    ``duration_scale`` dilates time: period and fade-in grow by it and every frequency
    (hence the band) shrinks by it, so 2 plays the same signal twice as slowly.
    """

    def __init__(
        self,
        *,
        center: Sequence[float] = (0.020, 0.0, 0.75 * math.pi, math.pi / 6.0),
        amplitude: Sequence[float] = (0.008, 0.5, 0.6, 0.25),
        n_sines: int = 8,
        f_min_hz: float = 0.1,
        f_max_hz: float = 3.0,
        period: float = 20.0,
        fade_in: float = 1.0,
        n_periods: int = 1,
        seed: np.random.Generator | int | None = None,
        duration_scale: float = 1.0,
    ) -> None:
        if not (math.isfinite(duration_scale) and duration_scale > 0.0):
            raise ValueError(f"duration_scale must be positive, got {duration_scale}")
        self._center = checked_joint_vector(center, "center")
        amp = checked_joint_vector(amplitude, "amplitude")
        if np.any(amp < 0.0):
            raise ValueError(f"amplitude must be >= 0, got {amp.tolist()}")
        check_within_margin(self._center - amp, "center - amplitude")
        check_within_margin(self._center + amp, "center + amplitude")
        if n_sines < 1:
            raise ValueError(f"n_sines must be >= 1, got {n_sines}")
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"period must be positive, got {period}")
        if not (0.0 < f_min_hz < f_max_hz and math.isfinite(f_max_hz)):
            raise ValueError(f"need 0 < f_min_hz < f_max_hz, got {f_min_hz}, {f_max_hz}")
        if not (math.isfinite(fade_in) and fade_in > 0.0):
            raise ValueError(f"fade_in must be positive, got {fade_in}")
        if n_periods < 1:
            raise ValueError(f"n_periods must be >= 1, got {n_periods}")
        f0 = 1.0 / period
        k_min, k_max = math.ceil(f_min_hz / f0 - 1e-9), math.floor(f_max_hz / f0 + 1e-9)
        ks = _multisine_harmonics(N_JOINTS * n_sines, max(k_min, 1), k_max)
        # Joint j takes every 4th line starting at j: all joints span the whole band.
        harmonics = np.array(ks, dtype=np.float64).reshape(n_sines, -1).T
        self.frequencies_hz: FloatArray = harmonics * f0 / duration_scale
        if seed is None:
            k = np.arange(1, n_sines + 1)
            schroeder = -math.pi * k * (k - 1) / n_sines
            phases = np.tile(schroeder, (N_JOINTS, 1))
        else:
            gen = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            phases = gen.uniform(-math.pi, math.pi, size=(N_JOINTS, n_sines))
        self.phases: FloatArray = phases
        self._omega = 2.0 * math.pi * self.frequencies_hz
        self._a = np.repeat((amp / n_sines)[:, None], n_sines, axis=1)
        self._fade_in = float(fade_in * duration_scale)
        self._duration = float(fade_in + n_periods * period) * duration_scale

    @property
    def duration(self) -> float:
        """Fade-in plus ``n_periods`` whole periods [s]; the signal keeps going after."""
        return self._duration

    @property
    def center(self) -> FloatArray:
        return self._center.copy()

    @property
    def peak_velocity_bound(self) -> FloatArray:
        """Guaranteed bound on |qd| per joint after the fade-in, sum of a_k * omega_k (4,).

        Compare with the teleoperation velocity limit before routing this signal through
        it: a rate-limited excitation is no longer a multi-sine (it adds harmonics).
        """
        bound: FloatArray = np.sum(self._a * self._omega, axis=1)
        return bound

    def sample(self, t: float) -> Sample:
        t = _check_time(t)
        if t <= 0.0:
            return self._center.copy(), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
        arg = self._omega * t + self.phases
        sin, cos = np.sin(arg), np.cos(arg)
        x = np.sum(self._a * sin, axis=1)
        xd = np.sum(self._a * self._omega * cos, axis=1)
        xdd = -np.sum(self._a * self._omega * self._omega * sin, axis=1)
        w_arr, dw_arr, ddw_arr = minimum_jerk(np.array([t / self._fade_in]))
        inv = 1.0 / self._fade_in
        w, dw, ddw = float(w_arr[0]), float(dw_arr[0]) * inv, float(ddw_arr[0]) * inv * inv
        # Product rule on w(t) * x(t): the fade's own derivatives enter qd and qdd.
        q = self._center + w * x
        qd = dw * x + w * xd
        qdd = ddw * x + 2.0 * dw * xd + w * xdd
        return q, qd, qdd


class Steps:
    """A sequence of joint-space step targets, each reached by a short minimum-jerk ramp.

    The trajectory rests at ``start`` for ``initial_hold`` seconds, then moves to each row
    of ``targets`` in turn: ramp ``i`` starts at ``initial_hold + i * hold_time`` and lasts
    ``ramp_duration``, and the target is held until the next ramp. Without ``targets``, each
    joint in turn steps by ``+step_size`` and back, one joint at a time (a per-joint step
    response for identification), starting from ``start``. ``duration_scale`` multiplies
    every time (initial hold, hold, ramp).
    """

    def __init__(
        self,
        *,
        start: Sequence[float] = (0.020, 0.0, 0.75 * math.pi, math.pi / 6.0),
        targets: Sequence[Sequence[float]] | None = None,
        step_size: Sequence[float] = (0.005, 0.3, 0.3, 0.2),
        hold_time: float = 2.0,
        ramp_duration: float = 0.25,
        initial_hold: float = 1.0,
        duration_scale: float = 1.0,
    ) -> None:
        q0 = checked_joint_vector(start, "start")
        if not (math.isfinite(duration_scale) and duration_scale > 0.0):
            raise ValueError(f"duration_scale must be positive, got {duration_scale}")
        if not (math.isfinite(ramp_duration) and ramp_duration > 0.0):
            raise ValueError(f"ramp_duration must be positive, got {ramp_duration}")
        if not (math.isfinite(hold_time) and hold_time >= ramp_duration):
            raise ValueError(
                f"hold_time must be >= ramp_duration ({ramp_duration}), got {hold_time}"
            )
        if not (math.isfinite(initial_hold) and initial_hold >= 0.0):
            raise ValueError(f"initial_hold must be >= 0, got {initial_hold}")
        if targets is None:
            step = checked_joint_vector(step_size, "step_size")
            rows = []
            for j in range(N_JOINTS):
                stepped = q0.copy()
                stepped[j] += step[j]
                rows += [stepped, q0.copy()]
            table = np.array(rows)
        else:
            table = np.array(targets, dtype=np.float64)
            if table.ndim != 2 or table.shape[1] != N_JOINTS or table.shape[0] == 0:
                raise ValueError(f"targets must have shape (n >= 1, {N_JOINTS}), got {table.shape}")
        hold_time *= duration_scale
        ramp_duration *= duration_scale
        initial_hold *= duration_scale
        moves = []
        previous = q0
        for i, row in enumerate(table):
            t_start = initial_hold + i * hold_time
            for joint in np.flatnonzero(row != previous):
                moves.append(Move(int(joint), t_start, ramp_duration, float(row[joint])))
            previous = row
        self._schedule = MinimumJerkSchedule(q0, moves)
        self.targets: FloatArray = table
        self.step_times: FloatArray = initial_hold + hold_time * np.arange(
            len(table), dtype=np.float64
        )
        self.ramp_duration = float(ramp_duration)
        self._duration = float(initial_hold + len(table) * hold_time)

    @property
    def duration(self) -> float:
        return self._duration

    def sample(self, t: float) -> Sample:
        return self._schedule.sample(t)


_FACTORIES: dict[str, Callable[..., Trajectory]] = {
    "sinus_access": SinusAccess,
    "multisine": MultiSine,
    "steps": Steps,
    "hold": Hold,
}


def make_trajectory(name: str, **options: Any) -> Trajectory:
    """Build the trajectory called ``name`` with keyword ``options`` (e.g. from YAML).

    Unknown names and unknown options raise ValueError listing the valid ones, so a typo
    in a parameter file fails at start-up with the fix in the message.
    """
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ValueError(
            f"unknown trajectory {name!r}; choices: {', '.join(sorted(_FACTORIES))}"
        ) from None
    accepted = set(inspect.signature(factory).parameters)
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for trajectory {name!r}; "
            f"options: {', '.join(sorted(accepted))}"
        )
    return factory(**options)
