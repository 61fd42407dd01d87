"""A campaign's runs: the sampled and gridded plan, reproducible from the file and its seed.

Sample i (and healthy sample i) draws every value it needs from its own generator,
``numpy.random.default_rng([campaign seed, stream, i])``, a fixed number of uniforms in a
fixed order, each mapped to its axis by quantile; so a run depends on the file, the
campaign seed and its sample number only, and gridding an axis changes no other draw.
Each sample runs once for every combination of the gridded axes (`Campaign.grid`, in
that order), all with the sample's draws (paired: the same onset, magnitude quantile,
controller... for every kind), or, with `paired: false`, each combination c with its
own, from ``default_rng([campaign seed, stream, i, c])`` (a broad campaign's coverage).
The fault axes of the grid set the first fault of a sample; combinations a kind cannot
take (an incipient stuck fault) are left out. Healthy samples are crossed
with the run axes of the grid only.

Magnitudes are relative to what the joint sees in normal operation (`REFERENCE`): its
controller's torque range (`max_torque`), its travel (upper - lower joint limit), or 1
where the kind's magnitude is relative already. The plan keeps both values.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from sinus_bringup.campaign.spec import Axis, Campaign, CampaignError, Range
from sinus_common.joints import JOINT_NAMES
from sinus_robot_sim.faults import FAULT_CLASS, STUCK_AT_READING, STUCK_KINDS, FaultSpec

#: kind -> (reference quantity, what a relative magnitude of 1 is).
REFERENCE: dict[str, tuple[str, str]] = {
    "actuator_loss": ("one", "fraction of the command lost"),
    "actuator_bias": ("max_torque", "fraction of the joint's max_torque"),
    "actuator_stuck": ("max_torque", "fraction of the joint's max_torque"),
    "actuator_drift": ("max_torque", "fraction of the joint's max_torque per second"),
    "encoder_bias": ("travel", "fraction of the joint's travel"),
    "encoder_drift": ("travel", "fraction of the joint's travel per second"),
    "encoder_stuck": ("none", "no magnitude (the reading freezes)"),
    "encoder_scale": ("one", "relative scale error"),
    "encoder_noise": ("travel", "standard deviation as a fraction of the joint's travel"),
    "torque_bias": ("max_torque", "fraction of the joint's max_torque"),
    "torque_stuck": ("none", "no magnitude (the reading freezes)"),
    "torque_noise": ("max_torque", "standard deviation as a fraction of max_torque"),
}

_RUN_U = 5  # controller, observer, run seed, threshold scale, scenario
_FAULT_U = 9  # kind, joint, profile, onset, magnitude, sign, ramp, on, off
_U = _RUN_U + 1 + 2 * _FAULT_U  # + count
SAMPLED, HEALTHY = 0, 1  # the generator streams


@dataclass(frozen=True)
class JointReference:
    """Per joint (JOINT_NAMES order), what normal operation spans."""

    max_torque: tuple[float, ...]
    travel: tuple[float, ...]

    def of(self, kind: str, joint: str) -> float | None:
        what = REFERENCE[kind][0]
        j = JOINT_NAMES.index(joint)
        if what == "max_torque":
            return float(self.max_torque[j])
        if what == "travel":
            return float(self.travel[j])
        return 1.0 if what == "one" else None


def default_reference() -> JointReference:
    """The reference of the shipped plant (`sinus_robot_sim/config/plant.yaml`)."""
    from sinus_robot_sim.dynamics import load_plant_params
    from sinus_robot_sim.slave import default_plant_path

    p = load_plant_params(default_plant_path())
    travel = np.asarray(p.limits.upper, float) - np.asarray(p.limits.lower, float)
    return JointReference(
        max_torque=tuple(float(v) for v in p.max_torque),
        travel=tuple(float(v) for v in travel),
    )


@dataclass(frozen=True)
class FaultDraw:
    """One fault of a run: the sampled fields, its magnitude relative and absolute."""

    kind: str
    joint: str
    onset_s: float
    profile: str = "abrupt"
    magnitude_rel: float | None = None
    magnitude: float | None = None
    ramp_s: float | None = None
    on_s: float | None = None
    off_s: float | None = None

    def spec(self, index: int) -> FaultSpec:
        """The injector's fault (validated as a scenario file's)."""
        return FaultSpec(
            index=index,
            kind=self.kind,
            joint=self.joint,
            onset_s=self.onset_s,
            magnitude=self.magnitude,
            profile="incipient" if self.profile == "incipient" else "abrupt",
            ramp_s=self.ramp_s if self.profile == "incipient" else None,
            on_s=self.on_s if self.profile == "intermittent" else None,
            off_s=self.off_s if self.profile == "intermittent" else None,
        )


@dataclass(frozen=True)
class RunPlan:
    """One run of a campaign: everything the engines need, as plain values."""

    run_id: int
    campaign: str
    sample: int
    healthy: bool
    scenario: str  # a catalogued scenario's name / path, or "sampled"
    controller: str
    observer: str
    seed: int
    threshold_scale: float
    duration_s: float
    trajectory: str
    rate_hz: float
    faults: tuple[FaultDraw, ...] = ()
    parameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["faults"] = [asdict(f) for f in self.faults]
        d["parameters"] = {k: dict(v) for k, v in self.parameters.items()}
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunPlan:
        return cls(**{**d, "faults": tuple(FaultDraw(**f) for f in d["faults"])})

    def fault_specs(self) -> tuple[FaultSpec, ...]:
        return tuple(f.spec(i) for i, f in enumerate(self.faults))


def plan_hash(plans: Sequence[RunPlan]) -> str:
    """What identifies a campaign's runs (resume refuses another campaign's directory)."""
    text = json.dumps([p.to_dict() for p in plans], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _pick(values: Sequence[Any], u: float) -> Any:
    return values[min(int(u * len(values)), len(values) - 1)]


def _value(axis: Axis, u: float) -> float:
    if isinstance(axis, Range):
        return axis.at(u)
    if isinstance(axis, tuple):
        return float(_pick(axis, u))
    return float(axis)


def _signed(axis: Axis, u: float, u_sign: float) -> float:
    v = _value(axis, u)
    if isinstance(axis, Range) and (
        axis.sign == "negative" or (axis.sign == "both" and u_sign < 0.5)
    ):
        return -v
    return v


def _seed(values: tuple[int, ...] | Range, u: float) -> int:
    if isinstance(values, Range):
        span = int(values.high) - int(values.low) + 1
        return int(values.low) + min(int(u * span), span - 1)
    return int(_pick(values, u))


def build(campaign: Campaign, reference: JointReference | None = None) -> list[RunPlan]:
    """Every run of the campaign, in run-id order (samples, then healthy samples; within
    each, the grid's combinations). Raises CampaignError for a run that cannot be made
    (a scenario that does not load, a magnitude the injector refuses)."""
    ref = reference or (default_reference() if campaign.faults is not None else None)
    combos = [
        dict(zip(campaign.grid, values, strict=True))
        for values in itertools.product(*(campaign.grid_values(a) for a in campaign.grid))
    ]
    run_grid = [
        a for a in campaign.grid if a not in ("count", "kind", "joint", "profile", "onset_s")
    ]
    healthy_combos = [
        dict(zip(run_grid, values, strict=True))
        for values in itertools.product(*(campaign.grid_values(a) for a in run_grid))
    ]
    scenarios = _scenario_faults(campaign)
    plans: list[RunPlan] = []
    for stream, count, grid in (
        (SAMPLED, campaign.samples, combos),
        (HEALTHY, campaign.healthy, healthy_combos),
    ):
        for i in range(count):
            u = np.random.default_rng([campaign.seed, stream, i]).random(_U)
            for c, combo in enumerate(grid):
                if not campaign.paired:
                    u = np.random.default_rng([campaign.seed, stream, i, c]).random(_U)
                plan = _one(campaign, ref, scenarios, i, stream == HEALTHY, u, combo, len(plans))
                if plan is not None:
                    plans.append(plan)
    return plans


def _scenario_faults(campaign: Campaign) -> dict[str, tuple[FaultSpec, ...]]:
    if campaign.scenarios is None:
        return {}
    from sinus_bringup import scenario_files

    out = {}
    for i, name in enumerate(campaign.scenarios):
        try:
            out[name] = scenario_files.load(name).faults
        except scenario_files.ScenarioError as exc:
            raise CampaignError(campaign.source, f"scenarios[{i}]", str(exc)) from exc
    return out


def _one(
    c: Campaign,
    ref: JointReference | None,
    scenarios: Mapping[str, tuple[FaultSpec, ...]],
    sample: int,
    healthy: bool,
    u: np.ndarray,
    combo: Mapping[str, Any],
    run_id: int,
) -> RunPlan | None:
    def axis(name: str, default: Any) -> Any:
        return combo.get(name, default)

    controller = axis("controller", _pick(c.controller, u[0]))
    observer = axis("observer", _pick(c.observer, u[1]))
    seed = int(axis("run_seed", _seed(c.run_seed, u[2])))
    scale = float(axis("threshold_scale", _value(c.threshold_scale, u[3])))  # type: ignore[arg-type]
    faults: tuple[FaultDraw, ...] = ()
    scenario = "sampled"
    if c.scenarios is not None:
        scenario = axis("scenario", _pick(c.scenarios, u[4]))
        faults = tuple(_from_spec(f, ref) for f in scenarios[scenario])
        healthy = not faults
    elif not healthy:
        assert c.faults is not None and ref is not None
        n = int(axis("count", _pick(c.faults.count, u[_RUN_U])))
        drawn = []
        for slot in range(n):
            base = _RUN_U + 1 + slot * _FAULT_U
            fault = _fault(c, ref, u[base : base + _FAULT_U], combo if slot == 0 else {})
            if fault is None:
                return None
            drawn.append(fault)
        faults = tuple(drawn)
    plan = RunPlan(
        run_id=run_id,
        campaign=c.name,
        sample=sample,
        healthy=healthy,
        scenario=scenario,
        controller=str(controller),
        observer=str(observer),
        seed=seed,
        threshold_scale=scale,
        duration_s=c.duration_s,
        trajectory=c.trajectory,
        rate_hz=c.rate_hz,
        faults=faults,
        parameters=c.parameters,
    )
    for i, f in enumerate(plan.faults):
        try:
            f.spec(i)
        except ValueError as exc:
            raise CampaignError(c.source, f"faults.magnitude.{f.kind}", str(exc)) from exc
    return plan


def _fault(
    c: Campaign, ref: JointReference, u: np.ndarray, combo: Mapping[str, Any]
) -> FaultDraw | None:
    s = c.faults
    assert s is not None
    kind = combo.get("kind", _pick(s.kind, u[0]))
    joint = combo.get("joint", _pick(s.joint, u[1]))
    if "profile" in combo:
        profile = combo["profile"]
        if profile == "incipient" and kind in STUCK_KINDS:
            return None  # a stuck fault holds a value: no ramp
    else:
        allowed = [p for p in s.profile if not (p == "incipient" and kind in STUCK_KINDS)]
        if not allowed:
            raise CampaignError(
                c.source, "faults.profile", f"kind {kind} cannot be incipient, the only profile"
            )
        profile = _pick(allowed, u[2])
    onset = float(combo.get("onset_s", _value(s.onset_s, u[3])))
    rel = mag = None
    if kind not in STUCK_AT_READING:
        rel = _signed(s.magnitude[kind], u[4], u[5])
        scale = ref.of(kind, joint)
        assert scale is not None
        mag = rel * scale
    return FaultDraw(
        kind=kind,
        joint=joint,
        onset_s=_round_ns(onset),
        profile=profile,
        magnitude_rel=rel,
        magnitude=mag,
        ramp_s=_round_ns(_value(s.ramp_s, u[6])) if profile == "incipient" else None,
        on_s=_round_ns(_value(s.on_s, u[7])) if profile == "intermittent" else None,
        off_s=_round_ns(_value(s.off_s, u[8])) if profile == "intermittent" else None,
    )


def _round_ns(seconds: float) -> float:
    """Times to the microsecond: what a table and a scenario file show is what runs."""
    return round(seconds, 6)


def _from_spec(f: FaultSpec, ref: JointReference | None) -> FaultDraw:
    profile = "intermittent" if f.intermittent else f.profile
    scale = (ref or default_reference()).of(f.kind, f.joint)
    rel = None if f.magnitude is None or not scale else f.magnitude / scale
    return FaultDraw(
        kind=f.kind,
        joint=f.joint,
        onset_s=f.onset_s,
        profile=profile,
        magnitude_rel=rel,
        magnitude=f.magnitude,
        ramp_s=f.ramp_s,
        on_s=f.on_s,
        off_s=f.off_s,
    )


def fault_class_of(plan: RunPlan) -> str:
    """none, actuator, sensor or actuator_sensor: the classes of a run's faults."""
    classes = sorted({FAULT_CLASS[f.kind] for f in plan.faults})
    return "none" if not classes else "_".join(classes)


def describe(plans: Sequence[RunPlan]) -> str:
    """One line: how many runs, healthy, with one and two faults."""
    n2 = sum(1 for p in plans if len(p.faults) == 2)
    n1 = sum(1 for p in plans if len(p.faults) == 1)
    nh = sum(1 for p in plans if not p.faults)
    return f"{len(plans)} runs: {n1} with one fault, {n2} with two, {nh} healthy"


__all__ = [
    "REFERENCE",
    "FaultDraw",
    "JointReference",
    "RunPlan",
    "build",
    "default_reference",
    "describe",
    "fault_class_of",
    "plan_hash",
]
