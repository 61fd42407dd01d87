"""The graph's nodes in process: their parameters and their objects (pure core).

The node parameters are the nodes' own structs (`PlantConfig`, `DiagnosisNodeConfig`,
`ControllerConfig`, `MasterConfig`), built by `node_parameters` from their defaults, the
run's arguments and its overrides, with the checks the nodes make. `build_ring` builds
every object of a lock-step ring by the function its node builds it with
(`slave.seeded_slave_from`, `faults.FaultInjector`, `console.scripted_trajectory` /
`console_teleop`, `builder.build_diagnosis_core`, `controller_core.build_controller`),
from the same seeds and files.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from sinus_bringup import scenario_files
from sinus_bringup.engine.step import MasterStream, Ring
from sinus_common import params
from sinus_common.plugins import split_prefixed
from sinus_fdi_observer.builder import build_diagnosis_core, observer_parameters
from sinus_fdi_observer.diagnosis import DiagnosisCore
from sinus_fdi_observer.model import IdentifiedModel, default_model_path, load_model
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.plugins import needs_model
from sinus_ftc_controller.controller_core import build_controller
from sinus_ftc_controller.params import ControllerConfig, law_parameters
from sinus_master_input import console
from sinus_master_input.console import script_position
from sinus_master_input.params import MasterConfig
from sinus_robot_sim import slave
from sinus_robot_sim.dynamics import PlantParams, load_plant_params
from sinus_robot_sim.faults import FaultInjector
from sinus_robot_sim.params import PlantConfig

T = TypeVar("T")

# --- the node parameters: the nodes' own structs -----------------------------------------

#: What a run's arguments set in each node's struct (as the orchestration sets them).
RUN_SET: dict[str, tuple[str, ...]] = {
    "plant": ("seed", "rate_hz"),
    "diagnosis": ("observer",),
    "control": ("controller", "seed", "rate_hz"),
    "master": ("seed", "rate_hz", "trajectory"),
}


@dataclass(frozen=True)
class NodeParameters:
    """A run's node parameters: each node's struct, overrides merged in."""

    plant: PlantConfig
    diagnosis: DiagnosisNodeConfig
    control: ControllerConfig
    master: MasterConfig
    # a plug-in observer's / control law's parameter struct (None: a built-in)
    observer_params: Any = None
    law_params: Any = None

    def as_mappings(self) -> dict[str, dict[str, Any]]:
        """By node, the parameters as a parameters file holds them (a plug-in's under
        its ``<name>.`` prefix)."""
        diagnosis = params.to_mapping(self.diagnosis)
        control = params.to_mapping(self.control)
        for out, name, struct in (
            (diagnosis, self.diagnosis.observer, self.observer_params),
            (control, self.control.controller, self.law_params),
        ):
            if struct is not None:
                out.update({f"{name}.{k}": v for k, v in params.to_mapping(struct).items()})
        return {
            "plant": params.to_mapping(self.plant),
            "diagnosis": diagnosis,
            "control": control,
            "master": params.to_mapping(self.master),
        }


def _struct(
    cls: type[T], node: str, run_values: Mapping[str, Any], given: Mapping[str, Any] | None
) -> T:
    clash = sorted(set(given or {}) & set(RUN_SET[node]))
    if clash:
        raise ValueError(f"{node}: {', '.join(clash)} is set by the run's own arguments")
    return params.from_mapping(cls, {**run_values, **(given or {})}, source=node)


def node_parameters(
    plant: Mapping[str, Any] | None = None,
    diagnosis: Mapping[str, Any] | None = None,
    control: Mapping[str, Any] | None = None,
    master: Mapping[str, Any] | None = None,
    *,
    sc: scenario_files.Scenario | None = None,
    controller: str = "flc",
    observer: str = "ts_rflo",
    seed: int = 0,
    rate_hz: float = 500.0,
) -> NodeParameters:
    """The nodes' structs (`PlantConfig`, `DiagnosisNodeConfig`, `ControllerConfig`,
    `MasterConfig`) for a run of `sc` under `controller` / `observer` with `seed` at
    `rate_hz`, with the overrides by the nodes' parameter names; the controller's dither
    is the scenario's unless `control` gives one. Raises ValueError (ParameterError) for
    an unknown name, a value of the wrong kind or out of range, or a field the run's own
    arguments set."""
    run_plant = {"seed": int(seed), "rate_hz": float(rate_hz)}
    run_control: dict[str, Any] = {"controller": controller, **run_plant}
    if sc is not None and "dither_nm" not in (control or {}):
        run_control["dither_nm"] = tuple(float(d) for d in sc.dither_nm)
    run_master: dict[str, Any] = dict(run_plant)
    if sc is not None:
        run_master["trajectory"] = sc.trajectory
    # A plug-in's parameters are the node's under its name: "<name>.<parameter>".
    diagnosis_own, observer_given = split_prefixed(diagnosis or {}, f"{observer}.")
    control_own, law_given = split_prefixed(control or {}, f"{controller}.")
    diagnosis_struct = _struct(
        DiagnosisNodeConfig, "diagnosis", {"observer": observer}, diagnosis_own
    )
    control_struct = _struct(ControllerConfig, "control", run_control, control_own)
    return NodeParameters(
        plant=_struct(PlantConfig, "plant", run_plant, plant),
        diagnosis=diagnosis_struct,
        control=control_struct,
        master=_struct(MasterConfig, "master", run_master, master),
        observer_params=observer_parameters(diagnosis_struct, observer_given),
        law_params=law_parameters(control_struct, law_given),
    )


# --- what every run of a process shares: files read once -------------------------------

_CACHE: dict[tuple[str, str], Any] = {}


def plant_params(path: str) -> PlantParams:
    key = ("plant", path or str(slave.default_plant_path()))
    if key not in _CACHE:
        _CACHE[key] = load_plant_params(key[1])
    return _CACHE[key]  # type: ignore[no-any-return]


def _identified(path: str) -> IdentifiedModel:
    key = ("model", path or str(default_model_path()))
    if key not in _CACHE:
        _CACHE[key] = load_model(key[1])
    return _CACHE[key]  # type: ignore[no-any-return]


def diagnosis_core(config: DiagnosisNodeConfig, observer_params: Any = None) -> DiagnosisCore:
    """A fresh diagnosis core as the node builds it (`builder.build_diagnosis_core`).
    Building one designs the observers' Kalman gains (0.1-0.4 s); a process builds each
    kind once and hands out deep copies, which start in the same state (the identified
    model and the nominal parameters, read only, are shared)."""
    nominal = plant_params(config.params_file)
    identified = _identified(config.model_file) if needs_model(config.observer) else None
    key = ("core", repr((config, observer_params)))
    if key not in _CACHE:
        _CACHE[key] = build_diagnosis_core(config, nominal, identified, observer_params)
    memo: dict[int, Any] = {id(nominal): nominal}
    if identified is not None:
        memo[id(identified)] = identified
        for part in vars(identified).values():
            memo[id(part)] = part
    return copy.deepcopy(_CACHE[key], memo)  # type: ignore[no-any-return]


# --- the master's setpoints, stepped ahead ------------------------------------------------


#: Streams a process keeps (the FDI/FTC matrices cycle through ten seeds).
MASTER_STREAMS_KEPT = 16
_STREAMS: OrderedDict[tuple[str, int, int], MasterStream] = OrderedDict()


def master_stream(config: MasterConfig, dt_ns: int, n_states: int) -> MasterStream:
    """The master's setpoints for states 0..n_states-1 of a lock-step run at `dt_ns`,
    its chain built from `config` as the node builds it; a process keeps the last
    MASTER_STREAMS_KEPT (stepping the chain costs ~100 µs a state, as much as the
    diagnosis and the controller together)."""
    key = (repr(config), int(dt_ns), int(n_states))
    stream = _STREAMS.get(key)
    if stream is not None:
        _STREAMS.move_to_end(key)
        return stream
    trajectory = console.scripted_trajectory(
        config.trajectory, seed=config.seed, duration_scale=config.duration_scale
    )
    teleop = console.console_teleop(
        trajectory, config.rate_hz, config.motion_scale, config.velocity_limit
    )
    outputs = tuple(
        teleop.step(script_position(trajectory, k * dt_ns), clutch=False, operator_present=True)
        for k in range(n_states)
    )
    position = np.array([o.q for o in outputs], dtype=np.float64).reshape(-1, 4)
    velocity = np.array([o.qd for o in outputs], dtype=np.float64).reshape(-1, 4)
    position.flags.writeable = velocity.flags.writeable = False
    stream = _STREAMS[key] = MasterStream(outputs, position, velocity)
    while len(_STREAMS) > MASTER_STREAMS_KEPT:
        _STREAMS.popitem(last=False)
    return stream


# --- the ring ----------------------------------------------------------------------------


def build_ring(
    sc: scenario_files.Scenario,
    p: NodeParameters,
    duration_s: float,
    *,
    ring: type[Ring] = Ring,
    master_ahead: bool = False,
) -> Ring:
    """The nodes' objects for a lock-step run of `sc` with the nodes' parameters `p`
    (`ring`: Ring or a subclass), stepping the plant until t >= `duration_s` at the
    plant's rate. The bridge's fault draws are seeded as the plant (the orchestration
    gives every node the run's seed). `master_ahead`: the master's setpoints from
    `master_stream` (stepped ahead, shared), else stepped by the ring state by state."""
    plant, sensors = slave.seeded_slave_from(p.plant, plant_params(p.plant.params_file))
    injector = FaultInjector(sc.faults, p.plant.seed)
    trajectory = console.scripted_trajectory(
        sc.trajectory, seed=p.master.seed, duration_scale=p.master.duration_scale
    )
    teleop = console.console_teleop(
        trajectory, p.master.rate_hz, p.master.motion_scale, p.master.velocity_limit
    )
    core = diagnosis_core(p.diagnosis, p.observer_params)
    ctl = build_controller(p.control, plant_params(p.control.params_file), p.law_params)
    dt_ns = slave.step_period_ns(p.plant.rate_hz)
    end_ns = round(duration_s * 1e9)
    n_steps = -(-end_ns // dt_ns)  # the plant steps until t >= duration, then publishes
    built = ring(plant, sensors, injector, trajectory, teleop, core, ctl, dt_ns, n_steps)
    if master_ahead:
        built.setpoints = master_stream(p.master, dt_ns, built.n_states)
    return built
