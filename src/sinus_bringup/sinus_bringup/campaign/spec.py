"""A campaign file: what a fault campaign samples or grids over (pure, validated).

A campaign file is YAML (the shipped ones are in the repository's `campaigns/`)::

    name: smoke                    # the table's `campaign` column
    seed: 1                        # the campaign's own seed: same file + seed = same runs
    samples: 4                     # sampled fault sets; each runs on every grid combination
    healthy: 1                     # fault-free samples besides (false alarms, ROC)
    duration_s: 20.0               # simulated seconds of every run
    trajectory: sinus_access       # the master's manoeuvre
    rate_hz: 500.0                 # control rate [Hz]
    grid: [controller, kind]       # axes crossed for every sample; the others are sampled
    paired: true                   # the grid's combinations of a sample share its draws
    controller: [flc, adaptive]    # choices (sampled uniformly, or gridded)
    observer: [ts_rflo]
    seed_range: {low: 0, high: 999}   # run seeds: a range sampled, or `run_seed: [0, 1]`
    threshold_scale: [1.0]         # the diagnosis thresholds times this (ROC curves)
    parameters: {control: {}, diagnosis: {}, plant: {}, master: {}}   # fixed overrides
    faults:                        # the sampler of fault sets (or `scenarios:`, below)
      count: [1, 2]                # simultaneous faults
      kind: all                    # or a list of faults.KINDS
      joint: all                   # or a list of joint names
      profile: [abrupt, incipient, intermittent]
      onset_s: {low: 1.0, high: 18.0}
      ramp_s: {low: 0.2, high: 2.0}
      on_s: {low: 0.1, high: 0.5}   # intermittent: active for on_s, then off_s, repeating
      off_s: {low: 0.1, high: 0.5}
      magnitude:                   # per kind, relative to the joint (`plan.REFERENCE`)
        actuator_bias: {low: 0.02, high: 0.5, scale: log, sign: both}
        actuator_loss: 0.8         # a number: always that value

or, instead of `faults`, `scenarios: [normal, actuator, ...]`: the fault lists of
catalogued scenario files (or paths), an axis like the others.

A range is `{low, high}` with optional `scale: linear | log` (log-uniform: for ranges
that span decades; needs low > 0). Every error is one line naming the file and the
field: ``campaigns/x.yaml: faults.magnitude.actuator_bias.low: must be > 0 with scale
log``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sinus_common.joints import JOINT_NAMES
from sinus_common.yaml_errors import describe
from sinus_fdi_observer.observers import OBSERVERS
from sinus_ftc_controller.controller_core import CONTROLLERS
from sinus_robot_sim.faults import KINDS, STUCK_AT_READING, FaultSpec

TRAJECTORIES = ("sinus_access", "multisine", "steps", "hold")
#: Profiles a campaign samples: the injector's two, and intermittent (on/off windows).
PROFILES = ("abrupt", "incipient", "intermittent")
#: Axes a run takes one value of; `grid` may name those given as lists.
RUN_AXES = ("controller", "observer", "run_seed", "threshold_scale", "scenario")
FAULT_AXES = ("count", "kind", "joint", "profile", "onset_s")
NODES = ("plant", "diagnosis", "control", "master")


class CampaignError(ValueError):
    """A campaign file that cannot be used: ``<file>: <field>: <problem>``."""

    def __init__(self, source: str, where: str, problem: str) -> None:
        super().__init__(f"{source}: {where}: {problem}")
        self.source, self.where, self.problem = source, where, problem


@dataclass(frozen=True)
class Range:
    """A continuous range sampled uniformly (`log`: log-uniformly) in [low, high]."""

    low: float
    high: float
    log: bool = False
    sign: str = "positive"  # positive | negative | both (a random sign per draw)

    def at(self, u: float) -> float:
        """The value at quantile u in [0, 1) (the sign is not applied)."""
        if self.log:
            return math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        return self.low + u * (self.high - self.low)


#: A sampled value: a fixed number, a list of choices, or a range.
Axis = float | tuple[Any, ...] | Range


@dataclass(frozen=True)
class FaultSampler:
    count: tuple[int, ...] = (1,)
    kind: tuple[str, ...] = KINDS
    joint: tuple[str, ...] = JOINT_NAMES
    profile: tuple[str, ...] = ("abrupt",)
    onset_s: Axis = Range(1.0, 1.0)
    ramp_s: Axis = Range(1.0, 1.0)
    on_s: Axis = Range(0.3, 0.3)
    off_s: Axis = Range(0.3, 0.3)
    magnitude: Mapping[str, Axis] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    name: str
    source: str
    seed: int
    samples: int
    healthy: int
    duration_s: float
    trajectory: str
    rate_hz: float
    grid: tuple[str, ...]
    controller: tuple[str, ...]
    observer: tuple[str, ...]
    run_seed: tuple[int, ...] | Range
    threshold_scale: tuple[float, ...] | Range
    parameters: Mapping[str, Mapping[str, Any]]
    faults: FaultSampler | None
    scenarios: tuple[str, ...] | None
    description: str = ""
    paired: bool = True

    def grid_values(self, axis: str) -> tuple[Any, ...]:
        """The values a gridded axis takes (a list in the file: `_Reader.grid` checks)."""
        value = self.axis_value(axis)
        if not isinstance(value, tuple):
            raise TypeError(f"{axis} is not a list of values")
        return value

    def axis_value(self, axis: str) -> Any:
        """What the file gives for an axis: a list, a range or a number."""
        if axis in RUN_AXES:
            return self.scenarios if axis == "scenario" else getattr(self, axis)
        return getattr(self.faults, axis)


_TOP = {
    "name",
    "description",
    "seed",
    "samples",
    "healthy",
    "duration_s",
    "trajectory",
    "rate_hz",
    "grid",
    "paired",
    "controller",
    "observer",
    "run_seed",
    "seed_range",
    "threshold_scale",
    "parameters",
    "faults",
    "scenarios",
}
_FAULT_FIELDS = {
    "count",
    "kind",
    "joint",
    "profile",
    "onset_s",
    "ramp_s",
    "on_s",
    "off_s",
    "magnitude",
}


def load(path: str | os.PathLike[str]) -> Campaign:
    """The validated campaign of a file; raises CampaignError naming the field."""
    src = os.fspath(path)
    try:
        text = Path(src).read_text()
    except OSError as exc:
        raise CampaignError(src, "<file>", f"cannot read: {exc.strerror or exc}") from exc
    return parse(text, src)


def parse(text: str, src: str) -> Campaign:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CampaignError(src, "<yaml>", f"not valid YAML: {describe(exc)}") from exc
    if not isinstance(data, dict):
        raise CampaignError(src, "<top level>", "expected a mapping of fields")
    return _Reader(src).campaign(data)


class _Reader:
    def __init__(self, src: str) -> None:
        self.src = src

    def fail(self, where: str, problem: str) -> CampaignError:
        return CampaignError(self.src, where, problem)

    def unknown(self, data: Mapping[str, Any], known: set[str], where: str) -> None:
        for key in data:
            if key not in known:
                raise self.fail(
                    f"{where}{key}", f"unknown field (fields: {', '.join(sorted(known))})"
                )

    def integer(self, value: Any, where: str, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {value!r}")
        if value < low:
            raise self.fail(where, f"must be >= {low}, got {value}")
        return value

    def number(self, value: Any, where: str) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(float(value))
        ):
            raise self.fail(where, f"must be a number, got {value!r}")
        return float(value)

    def positive(self, value: Any, where: str) -> float:
        v = self.number(value, where)
        if v <= 0.0:
            raise self.fail(where, f"must be > 0, got {v}")
        return v

    def choices(
        self, value: Any, where: str, allowed: Sequence[str], *, all_ok: bool = False
    ) -> tuple[str, ...]:
        if all_ok and value == "all":
            return tuple(allowed)
        items = value if isinstance(value, list) else [value]
        if not items:
            raise self.fail(where, "must not be empty")
        for i, item in enumerate(items):
            if item not in allowed:
                at = f"{where}[{i}]" if isinstance(value, list) else where
                raise self.fail(at, f"{item!r} is not one of {', '.join(allowed)}")
        return tuple(items)

    def range_(self, value: Any, where: str, *, positive: bool = True) -> Range:
        if not isinstance(value, Mapping):
            raise self.fail(where, f"must be a number or {{low, high}}, got {value!r}")
        self.unknown(value, {"low", "high", "scale", "sign"}, f"{where}.")
        for key in ("low", "high"):
            if key not in value:
                raise self.fail(f"{where}.{key}", "missing")
        low = self.number(value["low"], f"{where}.low")
        high = self.number(value["high"], f"{where}.high")
        if high < low:
            raise self.fail(f"{where}.high", f"must be >= low ({low}), got {high}")
        scale = value.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise self.fail(f"{where}.scale", f"{scale!r} is not one of linear, log")
        if scale == "log" and low <= 0.0:
            raise self.fail(f"{where}.low", f"must be > 0 with scale log, got {low}")
        if positive and low <= 0.0:
            raise self.fail(f"{where}.low", f"must be > 0, got {low}")
        sign = value.get("sign", "positive")
        if sign not in ("positive", "negative", "both"):
            raise self.fail(f"{where}.sign", f"{sign!r} is not one of positive, negative, both")
        return Range(low, high, scale == "log", sign)

    def axis(self, value: Any, where: str, *, positive: bool = True) -> Axis:
        """A number (fixed), a list of numbers (choices) or a range."""
        if isinstance(value, list):
            if not value:
                raise self.fail(where, "must not be empty")
            return tuple(self.number(v, f"{where}[{i}]") for i, v in enumerate(value))
        if isinstance(value, Mapping):
            return self.range_(value, where, positive=positive)
        return self.number(value, where)

    def campaign(self, d: Mapping[str, Any]) -> Campaign:
        self.unknown(d, _TOP, "")
        for key in ("name", "seed", "duration_s"):
            if key not in d:
                raise self.fail(key, "missing")
        name = d["name"]
        if not isinstance(name, str) or not name.strip():
            raise self.fail("name", f"must be a non-empty string, got {name!r}")
        seed = self.integer(d["seed"], "seed", 0)
        duration = self.positive(d["duration_s"], "duration_s")
        trajectory = d.get("trajectory", "sinus_access")
        if trajectory not in TRAJECTORIES:
            raise self.fail("trajectory", f"{trajectory!r} is not one of {', '.join(TRAJECTORIES)}")
        rate = self.number(d.get("rate_hz", 500.0), "rate_hz")
        if not 10.0 <= rate <= 5000.0:
            raise self.fail("rate_hz", f"must be within 10..5000 Hz, got {rate}")
        if ("faults" in d) == ("scenarios" in d):
            raise self.fail("faults", "give exactly one of faults (a sampler) and scenarios")
        scenarios: tuple[str, ...] | None = None
        faults: FaultSampler | None = None
        if "scenarios" in d:
            raw = d["scenarios"]
            if not isinstance(raw, list) or not raw or not all(isinstance(s, str) for s in raw):
                raise self.fail("scenarios", "must be a non-empty list of scenario names or paths")
            scenarios = tuple(raw)
        else:
            faults = self.faults(d["faults"], duration)
        samples = self.integer(d.get("samples", 1), "samples", 0)
        healthy = self.integer(d.get("healthy", 0), "healthy", 0)
        if healthy and scenarios is not None:
            raise self.fail("healthy", "only with faults: (list the normal scenario instead)")
        if "run_seed" in d and "seed_range" in d:
            raise self.fail("seed_range", "give run_seed (a list) or seed_range, not both")
        run_seed: tuple[int, ...] | Range
        if "seed_range" in d:
            r = self.range_(d["seed_range"], "seed_range", positive=False)
            if r.log or r.low < 0 or r.low != int(r.low) or r.high != int(r.high):
                raise self.fail("seed_range", "must be {low, high} of integers >= 0, linear")
            run_seed = r
        else:
            raw_seeds = d.get("run_seed", [0])
            raw_seeds = raw_seeds if isinstance(raw_seeds, list) else [raw_seeds]
            if not raw_seeds:
                raise self.fail("run_seed", "must not be empty")
            run_seed = tuple(self.integer(v, f"run_seed[{i}]", 0) for i, v in enumerate(raw_seeds))
        scale = self.axis(d.get("threshold_scale", [1.0]), "threshold_scale")
        threshold_scale = (scale,) if isinstance(scale, float) else scale
        if isinstance(threshold_scale, tuple):
            for i, v in enumerate(threshold_scale):
                if v <= 0.0:
                    raise self.fail(f"threshold_scale[{i}]", f"must be > 0, got {v}")
        campaign = Campaign(
            name=name.strip(),
            source=self.src,
            seed=seed,
            samples=samples,
            healthy=healthy,
            duration_s=duration,
            trajectory=str(trajectory),
            rate_hz=rate,
            grid=(),
            controller=self.choices(d.get("controller", ["flc"]), "controller", CONTROLLERS),
            observer=self.choices(d.get("observer", ["ts_rflo"]), "observer", OBSERVERS),
            run_seed=run_seed,
            threshold_scale=threshold_scale,  # type: ignore[arg-type]
            parameters=self.parameters(d.get("parameters", {})),
            faults=faults,
            scenarios=scenarios,
            description=str(d.get("description", "")),
        )
        grid = self.grid(d.get("grid", []), campaign)
        paired = d.get("paired", True)
        if not isinstance(paired, bool):
            raise self.fail("paired", f"must be true or false, got {paired!r}")
        if samples + healthy == 0:
            raise self.fail("samples", "samples and healthy are both 0: no runs")
        return Campaign(**{**campaign.__dict__, "grid": grid, "paired": paired})

    def grid(self, raw: Any, c: Campaign) -> tuple[str, ...]:
        if not isinstance(raw, list):
            raise self.fail("grid", f"must be a list of axes, got {raw!r}")
        axes = (*RUN_AXES, *FAULT_AXES)
        for i, axis in enumerate(raw):
            where = f"grid[{i}]"
            if axis not in axes:
                raise self.fail(where, f"{axis!r} is not one of {', '.join(axes)}")
            if raw.index(axis) != i:
                raise self.fail(where, f"{axis!r} is named twice")
            if axis == "scenario" and c.scenarios is None:
                raise self.fail(where, "scenario is an axis only with scenarios:")
            if axis in FAULT_AXES and c.faults is None:
                raise self.fail(where, f"{axis} is an axis only with faults:")
            if not isinstance(c.axis_value(axis), tuple):
                raise self.fail(where, f"{axis} must be a list of values to be gridded")
        return tuple(raw)

    def parameters(self, raw: Any) -> dict[str, dict[str, Any]]:
        if not isinstance(raw, Mapping):
            raise self.fail("parameters", "must be a mapping {node: {parameter: value}}")
        out: dict[str, dict[str, Any]] = {}
        for node, values in raw.items():
            if node not in NODES:
                raise self.fail(f"parameters.{node}", f"unknown node (nodes: {', '.join(NODES)})")
            if values is None:
                continue
            if not isinstance(values, Mapping):
                raise self.fail(f"parameters.{node}", "must be a mapping {parameter: value}")
            out[node] = dict(values)
        return out

    def magnitude_bounds(self, kind: str, axis: Axis, where: str) -> None:
        """Every value the axis can take, as the injector checks it. The kinds whose
        magnitude is bounded (a loss in [0, 1], a scale error > -1, a standard deviation
        >= 0) are relative to 1 or bounded by their sign only, so the relative extremes
        decide."""
        values = list(_values(axis))
        if isinstance(axis, Range) and axis.sign != "positive":
            values += [-v for v in values]
            if axis.sign == "negative":
                values = values[len(values) // 2 :]
        for v in values:
            try:
                FaultSpec(index=0, kind=kind, joint=JOINT_NAMES[0], onset_s=0.0, magnitude=v)
            except ValueError as exc:
                problem = str(exc).split("magnitude: ", 1)[-1]
                raise self.fail(where, f"{v} is refused: {problem}") from exc

    def faults(self, raw: Any, duration: float) -> FaultSampler:
        if not isinstance(raw, Mapping):
            raise self.fail("faults", "must be a mapping (the fault sampler)")
        self.unknown(raw, _FAULT_FIELDS, "faults.")
        count_raw = raw.get("count", [1])
        count_raw = count_raw if isinstance(count_raw, list) else [count_raw]
        if not count_raw:
            raise self.fail("faults.count", "must not be empty")
        count = tuple(self.integer(v, f"faults.count[{i}]", 1) for i, v in enumerate(count_raw))
        for i, v in enumerate(count):
            if v > 2:
                raise self.fail(f"faults.count[{i}]", f"one or two simultaneous faults, got {v}")
        kind = self.choices(raw.get("kind", "all"), "faults.kind", KINDS, all_ok=True)
        joint = self.choices(raw.get("joint", "all"), "faults.joint", JOINT_NAMES, all_ok=True)
        profile = self.choices(raw.get("profile", ["abrupt"]), "faults.profile", PROFILES)
        if "onset_s" not in raw:
            raise self.fail("faults.onset_s", "missing (a number, a list or {low, high} [s])")
        onset = self.axis(raw["onset_s"], "faults.onset_s", positive=False)
        lows = [onset.low] if isinstance(onset, Range) else list(_values(onset))
        highs = [onset.high] if isinstance(onset, Range) else list(_values(onset))
        if min(lows) < 0.0 or max(highs) >= duration:
            raise self.fail("faults.onset_s", f"must lie in [0, duration_s = {duration}) s")
        timing = {}
        for key, default in (("ramp_s", 1.0), ("on_s", 0.3), ("off_s", 0.3)):
            value = self.axis(raw.get(key, default), f"faults.{key}")
            if any(v <= 0.0 for v in _values(value)):
                raise self.fail(f"faults.{key}", "must be > 0 [s]")
            timing[key] = value
        mags = raw.get("magnitude", {})
        if not isinstance(mags, Mapping):
            raise self.fail("faults.magnitude", "must be a mapping {kind: magnitude}")
        magnitude: dict[str, Axis] = {}
        for k, v in mags.items():
            where = f"faults.magnitude.{k}"
            if k not in KINDS:
                raise self.fail(where, f"unknown kind (kinds: {', '.join(KINDS)})")
            if k in STUCK_AT_READING:
                raise self.fail(where, f"{k} takes no magnitude (the reading freezes)")
            magnitude[k] = self.axis(v, where, positive=False)
            self.magnitude_bounds(k, magnitude[k], where)
        from sinus_bringup.campaign.plan import REFERENCE  # the units, one home

        for k in kind:
            if k not in STUCK_AT_READING and k not in magnitude:
                raise self.fail(
                    f"faults.magnitude.{k}", f"missing (kind {k} is sampled; {REFERENCE[k][1]})"
                )
        return FaultSampler(
            count=count,
            kind=kind,
            joint=joint,
            profile=profile,
            onset_s=onset,
            ramp_s=timing["ramp_s"],
            on_s=timing["on_s"],
            off_s=timing["off_s"],
            magnitude=magnitude,
        )


def _values(axis: Axis) -> tuple[float, ...]:
    if isinstance(axis, Range):
        return (axis.low, axis.high)
    if isinstance(axis, tuple):
        return tuple(float(v) for v in axis)
    return (float(axis),)
