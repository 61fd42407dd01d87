"""Fault scenarios and the fault injector of the sensor/actuator bridge (pure core).

A scenario file (``config/scenarios/<name>.yaml``) holds a list ``faults``; each entry
describes one fault on one joint::

    faults:
      - kind: actuator_bias      # one of KINDS
        joint: deflection        # one of JOINT_NAMES
        onset_s: 1.0             # >= 0, message time [s]
        magnitude: 0.0016        # unit per kind (see KIND_UNITS); optional for the
                                 # stuck-at-reading kinds encoder_stuck, torque_stuck
        duration_s: 1.5          # optional, > 0; absent or null: permanent
        profile: incipient       # optional: abrupt (default) or incipient
        ramp_s: 1.0              # > 0, required with (and only with) profile incipient
        intermittent:            # optional: active on_s, inactive off_s, repeating
          on_s: 0.3
          off_s: 0.3

Actuator faults act on the motor torque command ``u`` (``/slave/servo_jf`` effort), sensor
faults on the readings of ``/slave/plant/measured_js``: position encoder (position, and
the drive velocity derived from it) and joint torque sensor (effort).

Semantics, with ``m`` the magnitude and ``r(t)`` the ramp factor (1 for abrupt, rising
linearly from 0 to 1 over ``ramp_s`` from onset for incipient):

=================  ==============================  ==========================================
kind               reading / applied torque        drive velocity
=================  ==============================  ==========================================
actuator_loss      ``(1 - r m) u``, m in [0, 1]     (no velocity)
actuator_bias      ``u + r m`` [N*m]                (no velocity)
actuator_stuck     ``m`` [N*m], whatever ``u``      (no velocity)
actuator_drift     ``u + D(t)``, ``dD/dt = r m``    (no velocity)
encoder_bias       ``q + r m``                      ``v + dr/dt m`` (``v`` unless ramping)
encoder_drift      ``q + D(t)``, ``dD/dt = r m``    ``v + r m``
encoder_stuck      ``q`` at activation, frozen      ``0``
encoder_scale      ``(1 + r m) q``, m > -1           ``(1 + r m) v + dr/dt m q``
encoder_noise      ``q + N(0, (r m)^2)``            ``v + N(0, (20 r m)^2)`` (as SensorNoise)
torque_bias        ``tau + r m`` [N*m]              unchanged
torque_stuck       ``tau`` at activation, frozen    unchanged
torque_noise       ``tau + N(0, (r m)^2)``          unchanged
=================  ==============================  ==========================================

Timing: a fault is active from ``onset_s`` (inclusive) to ``onset_s + duration_s``
(exclusive); an intermittent one only in the first ``on_s`` of every ``on_s + off_s``
period counted from onset. Times are compared in integer nanoseconds (message stamps), so
the 2 ms grid of lock-step never falls between two floating-point roundings. Drift and
ramps count from onset, also across the off-windows of an intermittent fault. The
stuck-at-reading kinds freeze the value of the first message processed while active,
again at each new active window of an intermittent fault. Several faults may act on the
same joint; they are applied in the order of the scenario's list, each to the output of
the previous ones. Noise draws come from one numpy Generator per fault, spawned from the
injector's seed, so the same seed and the same messages give the same output.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_common.joints import JOINT_NAMES, N_JOINTS, ConfigError
from sinus_robot_sim.scenario_yaml import (
    NS_PER_S,
    entries,
    number,
    optional_float,
    read_scenario_mapping,
)
from sinus_robot_sim.scenario_yaml import ns as _ns

FloatArray = npt.NDArray[np.float64]


#: Fault class of every kind: what the diagnosis has to identify.
FAULT_CLASS: dict[str, str] = {
    "actuator_loss": "actuator",
    "actuator_bias": "actuator",
    "actuator_stuck": "actuator",
    "actuator_drift": "actuator",
    "encoder_bias": "sensor",
    "encoder_drift": "sensor",
    "encoder_stuck": "sensor",
    "encoder_scale": "sensor",
    "encoder_noise": "sensor",
    "torque_bias": "sensor",
    "torque_stuck": "sensor",
    "torque_noise": "sensor",
}
KINDS: tuple[str, ...] = tuple(FAULT_CLASS)

#: The physical channel every kind corrupts.
SENSOR_CHANNEL: dict[str, str] = {
    kind: (
        "actuator"
        if kind.startswith("actuator_")
        else "encoder"
        if kind.startswith("encoder_")
        else "torque_sensor"
    )
    for kind in KINDS
}

#: Unit of the magnitude of every kind (text, for documentation and error messages).
KIND_UNITS: dict[str, str] = {
    "actuator_loss": "fraction of the command lost, in [0, 1]",
    "actuator_bias": "N*m added to the command",
    "actuator_stuck": "N*m applied whatever the command",
    "actuator_drift": "N*m/s, rate of growth of an added bias",
    "encoder_bias": "m or rad added to the reading",
    "encoder_drift": "m/s or rad/s, rate of growth of an added bias",
    "encoder_stuck": "ignored (the reading freezes)",
    "encoder_scale": "relative scale error, reading = (1 + m) q, m > -1",
    "encoder_noise": "m or rad, noise standard deviation",
    "torque_bias": "N*m added to the reading",
    "torque_stuck": "ignored (the reading freezes)",
    "torque_noise": "N*m, noise standard deviation",
}

#: Kinds whose reading freezes at the value it had when the fault became active.
STUCK_AT_READING: frozenset[str] = frozenset({"encoder_stuck", "torque_stuck"})
#: Kinds that hold a value rather than scale one: an incipient profile makes no sense.
STUCK_KINDS: frozenset[str] = STUCK_AT_READING | {"actuator_stuck"}
NOISE_KINDS: frozenset[str] = frozenset({"encoder_noise", "torque_noise"})
PROFILES: tuple[str, ...] = ("abrupt", "incipient")

#: Drive velocity noise per encoder noise, per second (the factor of plant_noise.SensorNoise).
VELOCITY_NOISE_FACTOR = 20.0

_FIELDS = (
    "kind",
    "joint",
    "onset_s",
    "magnitude",
    "duration_s",
    "profile",
    "ramp_s",
    "intermittent",
)


class FaultScenarioError(ConfigError):
    """A fault list that cannot be used: ``<file>: faults[i].<field>: <problem>``."""


@dataclass(frozen=True)
class FaultSpec:
    """One fault of a scenario: ``index`` is its position in the scenario's list."""

    index: int
    kind: str
    joint: str
    onset_s: float
    magnitude: float | None = None
    duration_s: float | None = None
    profile: str = "abrupt"
    ramp_s: float | None = None
    on_s: float | None = None
    off_s: float | None = None

    def __post_init__(self) -> None:
        # Programmatic construction gets the same checks as a file, named by the index.
        _check_fields(
            {name: getattr(self, name) for name in _SPEC_ATTRIBUTES},
            f"<FaultSpec {self.index}>",
            f"faults[{self.index}]",
        )

    @property
    def joint_index(self) -> int:
        return JOINT_NAMES.index(self.joint)

    @property
    def fault_class(self) -> str:
        return FAULT_CLASS[self.kind]

    @property
    def channel(self) -> str:
        return SENSOR_CHANNEL[self.kind]

    @property
    def intermittent(self) -> bool:
        return self.on_s is not None

    def to_mapping(self) -> dict[str, Any]:
        """The fault as a scenario-file entry (fields at their defaults left out)."""
        out: dict[str, Any] = {"kind": self.kind, "joint": self.joint, "onset_s": self.onset_s}
        if self.magnitude is not None:
            out["magnitude"] = self.magnitude
        if self.duration_s is not None:
            out["duration_s"] = self.duration_s
        if self.profile != "abrupt":
            out["profile"] = self.profile
            out["ramp_s"] = self.ramp_s
        if self.on_s is not None:
            out["intermittent"] = {"on_s": self.on_s, "off_s": self.off_s}
        return out


_SPEC_ATTRIBUTES = (*_FIELDS[:-1], "on_s", "off_s")  # intermittent flattened


def _check_fields(v: Mapping[str, Any], source: str, where: str) -> None:
    """Check the raw values of one fault (the FaultSpec attributes, intermittent flattened)."""

    def fail(field: str, problem: str) -> FaultScenarioError:
        return FaultScenarioError(source, f"{where}.{field}", problem)

    kind, joint, onset, m = v["kind"], v["joint"], v["onset_s"], v["magnitude"]
    duration, profile, ramp = v["duration_s"], v["profile"], v["ramp_s"]
    if kind not in FAULT_CLASS:
        raise fail("kind", f"unknown kind {kind!r} (kinds: {', '.join(KINDS)})")
    if joint not in JOINT_NAMES:
        raise fail("joint", f"unknown joint {joint!r} (joints: {', '.join(JOINT_NAMES)})")
    if not number(onset):
        raise fail("onset_s", f"must be a number of seconds, got {onset!r}")
    if onset < 0:
        raise fail("onset_s", "must be >= 0")
    if m is None:
        if kind not in STUCK_AT_READING:
            raise fail("magnitude", f"missing (kind {kind}: {KIND_UNITS[kind]})")
    elif not number(m):
        raise fail("magnitude", f"must be a number ({KIND_UNITS[kind]}), got {m!r}")
    elif kind == "actuator_loss" and not 0.0 <= m <= 1.0:
        raise fail("magnitude", f"must be in [0, 1] (fraction of the command lost), got {m}")
    elif kind in NOISE_KINDS and m < 0.0:
        raise fail("magnitude", f"must be >= 0 (a standard deviation), got {m}")
    elif kind == "encoder_scale" and m <= -1.0:
        raise fail("magnitude", f"must be > -1 (reading = (1 + m) q), got {m}")
    if duration is not None:
        if not number(duration):
            raise fail("duration_s", f"must be a number of seconds or null, got {duration!r}")
        if duration <= 0:
            raise fail("duration_s", "must be > 0 (leave it out for a permanent fault)")
    if profile not in PROFILES:
        raise fail("profile", f"unknown profile {profile!r} (profiles: {', '.join(PROFILES)})")
    if profile == "incipient":
        if kind in STUCK_KINDS:
            raise fail("profile", f"a {kind} fault cannot be incipient (it holds a value)")
        if ramp is None:
            raise fail("ramp_s", "missing (profile incipient ramps the magnitude over ramp_s)")
        if not number(ramp):
            raise fail("ramp_s", f"must be a number of seconds, got {ramp!r}")
        if ramp <= 0:
            raise fail("ramp_s", "must be > 0")
    elif ramp is not None:
        raise fail("ramp_s", "only with profile: incipient")
    if (v["on_s"] is None) != (v["off_s"] is None):
        raise fail("intermittent", "needs both on_s and off_s")
    for name in ("on_s", "off_s"):
        value = v[name]
        if value is None:
            continue
        if not number(value):
            raise fail(f"intermittent.{name}", f"must be a number of seconds, got {value!r}")
        if value <= 0:
            raise fail(f"intermittent.{name}", "must be > 0")


def parse_faults(items: object, source: str | os.PathLike[str]) -> tuple[FaultSpec, ...]:
    """Validate a scenario's ``faults`` list (None: no faults) into FaultSpecs.

    Raises FaultScenarioError naming ``source`` and the field, e.g.
    ``scenarios/x.yaml: faults[2].onset_s: must be >= 0``.
    """
    src = os.fspath(source)
    specs = []
    for i, where, item in entries(
        items,
        src,
        name="faults",
        what="faults",
        known=_FIELDS,
        required=("kind", "joint", "onset_s"),
        error=FaultScenarioError,
    ):
        for key in ("kind", "joint", "profile"):
            if key == "profile" and item.get(key) is None:
                continue  # absent or null: abrupt
            if key in item and not isinstance(item[key], str):
                raise FaultScenarioError(
                    src, f"{where}.{key}", f"must be a string, got {item[key]!r}"
                )
        on_s = off_s = None
        if "intermittent" in item and item["intermittent"] is not None:
            inter = item["intermittent"]
            if not isinstance(inter, Mapping):
                raise FaultScenarioError(
                    src,
                    f"{where}.intermittent",
                    f"must be a mapping {{on_s, off_s}}, got {inter!r}",
                )
            for key in inter:
                if key not in ("on_s", "off_s"):
                    raise FaultScenarioError(
                        src, f"{where}.intermittent.{key}", "unknown field (fields: on_s, off_s)"
                    )
            for key in ("on_s", "off_s"):
                if key not in inter:
                    raise FaultScenarioError(src, f"{where}.intermittent.{key}", "missing")
            on_s, off_s = inter["on_s"], inter["off_s"]
        values = {
            "kind": item["kind"],
            "joint": item["joint"],
            "onset_s": item["onset_s"],
            "magnitude": item.get("magnitude"),
            "duration_s": item.get("duration_s"),
            "profile": item.get("profile") or "abrupt",
            "ramp_s": item.get("ramp_s"),
            "on_s": on_s,
            "off_s": off_s,
        }
        _check_fields(values, src, where)
        specs.append(
            FaultSpec(
                index=i,
                kind=values["kind"],
                joint=values["joint"],
                onset_s=float(values["onset_s"]),
                magnitude=optional_float(values["magnitude"]),
                duration_s=optional_float(values["duration_s"]),
                profile=values["profile"],
                ramp_s=optional_float(values["ramp_s"]),
                on_s=optional_float(on_s),
                off_s=optional_float(off_s),
            )
        )
    return tuple(specs)


def load_scenario_faults(path: str | os.PathLike[str]) -> tuple[FaultSpec, ...]:
    """The validated ``faults`` of a scenario file (other top-level fields are not read).

    Raises FaultScenarioError (naming the file and the field) for an unreadable file,
    invalid YAML or an invalid fault.
    """
    src, data = read_scenario_mapping(path, FaultScenarioError)
    return parse_faults(data.get("faults"), src)


class _Timing:
    """A fault's schedule in integer nanoseconds."""

    def __init__(self, spec: FaultSpec) -> None:
        self.onset = _ns(spec.onset_s)
        self.end = None if spec.duration_s is None else self.onset + _ns(spec.duration_s)
        self.on = None if spec.on_s is None else _ns(spec.on_s)
        self.period = (
            None if spec.on_s is None or spec.off_s is None else _ns(spec.on_s + spec.off_s)
        )
        self.ramp = None if spec.ramp_s is None else _ns(spec.ramp_s)

    def active(self, t_ns: int) -> bool:
        if t_ns < self.onset or (self.end is not None and t_ns >= self.end):
            return False
        if self.on is not None and self.period is not None:
            return (t_ns - self.onset) % self.period < self.on
        return True

    def window(self, t_ns: int) -> int:
        """Which active window ``t_ns`` falls in (0 for a non-intermittent fault)."""
        if self.period is None:
            return 0
        return (t_ns - self.onset) // self.period

    def ramp_factor(self, t_ns: int) -> tuple[float, float]:
        """(r, dr/dt [1/s]) of the incipient ramp at ``t_ns`` ((1, 0) for abrupt)."""
        if self.ramp is None:
            return 1.0, 0.0
        elapsed = t_ns - self.onset
        if elapsed >= self.ramp:
            return 1.0, 0.0
        return elapsed / self.ramp, NS_PER_S / self.ramp

    def drift_integral(self, t_ns: int) -> float:
        """Integral of the ramp factor from onset to ``t_ns`` [s]."""
        elapsed = (t_ns - self.onset) / NS_PER_S
        if self.ramp is None:
            return elapsed
        ramp = self.ramp / NS_PER_S
        if elapsed < ramp:
            return elapsed * elapsed / (2.0 * ramp)
        return elapsed - ramp / 2.0


@dataclass(frozen=True)
class JointTruth:
    """The ground truth of one joint at one instant: which faults are active on it."""

    joint: str
    kinds: tuple[str, ...]
    ids: tuple[int, ...]

    @property
    def faulty(self) -> bool:
        return bool(self.ids)

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(sorted({FAULT_CLASS[k] for k in self.kinds}))

    @property
    def message(self) -> str:
        return f"{', '.join(self.kinds)} active" if self.kinds else "no fault"

    def values(self) -> dict[str, str]:
        """The KeyValues of the /fault/truth status: active, classes, ids."""
        return {
            "active": ",".join(self.kinds),
            "classes": ",".join(self.classes),
            "ids": ",".join(str(i) for i in self.ids),
        }


class FaultInjector:
    """Applies a scenario's faults to actuator commands and sensor readings.

    Every method takes ``t_s``, the stamp of the message in seconds, and (4,) arrays in
    JOINT_NAMES order; inputs are never modified.
    """

    def __init__(self, faults: Sequence[FaultSpec], seed: int = 0) -> None:
        self.faults: tuple[FaultSpec, ...] = tuple(faults)
        self._timing = [_Timing(f) for f in self.faults]
        children = np.random.SeedSequence([int(seed), 0x6661756C74]).spawn(len(self.faults))
        self._rng = [np.random.default_rng(c) for c in children]
        # Stuck-at-reading faults: (active window, (position or torque, velocity)) captured.
        self._held: dict[int, tuple[int, float]] = {}

    def active(self, t_s: float) -> tuple[FaultSpec, ...]:
        """The faults active at ``t_s``, in scenario order."""
        t = _ns(t_s)
        return tuple(
            f for f, timing in zip(self.faults, self._timing, strict=True) if timing.active(t)
        )

    def truth(self, t_s: float) -> tuple[JointTruth, ...]:
        """Per joint (JOINT_NAMES order), the kinds and indices of the faults active now."""
        active = self.active(t_s)
        return tuple(
            JointTruth(
                joint=name,
                kinds=tuple(f.kind for f in active if f.joint == name),
                ids=tuple(f.index for f in active if f.joint == name),
            )
            for name in JOINT_NAMES
        )

    def apply_actuator(self, t_s: float, u: npt.ArrayLike) -> FloatArray:
        """The motor torques the drives apply for the commanded ``u`` [N*m]."""
        out = _joint_array(u, "u")
        t = _ns(t_s)
        for spec, timing, j, m in self._acting("actuator", t):
            r, _ = timing.ramp_factor(t)
            if spec.kind == "actuator_loss":
                out[j] *= 1.0 - r * m
            elif spec.kind == "actuator_bias":
                out[j] += r * m
            elif spec.kind == "actuator_stuck":
                out[j] = m
            elif spec.kind == "actuator_drift":
                out[j] += m * timing.drift_integral(t)
        return out

    def apply_sensor(
        self, t_s: float, q: npt.ArrayLike, v: npt.ArrayLike, tau: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The readings (position, drive velocity, joint torque) the sensors give."""
        q_out = _joint_array(q, "q")
        v_out = _joint_array(v, "v")
        tau_out = _joint_array(tau, "tau")
        t = _ns(t_s)
        for spec, timing, j, m in self._acting("sensor", t):
            r, dr = timing.ramp_factor(t)
            kind = spec.kind
            if kind == "encoder_bias":
                q_out[j] += r * m
                v_out[j] += dr * m
            elif kind == "encoder_drift":
                q_out[j] += m * timing.drift_integral(t)
                v_out[j] += r * m
            elif kind == "encoder_stuck":
                q_out[j] = self._hold(spec.index, timing.window(t), float(q_out[j]))
                v_out[j] = 0.0
            elif kind == "encoder_scale":
                v_out[j] = (1.0 + r * m) * v_out[j] + dr * m * q_out[j]
                q_out[j] *= 1.0 + r * m
            elif kind == "encoder_noise":
                z = self._rng[spec.index].standard_normal(2)
                q_out[j] += r * m * z[0]
                v_out[j] += VELOCITY_NOISE_FACTOR * r * m * z[1]
            elif kind == "torque_bias":
                tau_out[j] += r * m
            elif kind == "torque_stuck":
                tau_out[j] = self._hold(spec.index, timing.window(t), float(tau_out[j]))
            elif kind == "torque_noise":
                tau_out[j] += r * m * self._rng[spec.index].standard_normal()
        return q_out, v_out, tau_out

    def _acting(
        self, fault_class: str, t_ns: int
    ) -> Iterator[tuple[FaultSpec, _Timing, int, float]]:
        """(spec, timing, joint index, magnitude) of each fault of `fault_class` active at
        t_ns, in scenario order."""
        for spec, timing in zip(self.faults, self._timing, strict=True):
            if spec.fault_class == fault_class and timing.active(t_ns):
                yield spec, timing, spec.joint_index, float(spec.magnitude or 0.0)

    def _hold(self, index: int, window: int, value: float) -> float:
        held = self._held.get(index)
        if held is None or held[0] != window:
            held = (window, value)
            self._held[index] = held
        return held[1]


def _joint_array(values: npt.ArrayLike, name: str) -> FloatArray:
    out = np.array(values, dtype=np.float64)
    if out.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape ({N_JOINTS},), got {out.shape}")
    return out
