"""Every node's parameters for one run: what the orchestration sets, the --params
overrides, and the configuration files the nodes read (checked and copied before start).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import yaml

from sinus_bringup import scenario_files
from sinus_bringup.record.params import RecorderConfig
from sinus_bringup.run.graph import NODE_NAMES
from sinus_bringup.run.options import RunOptions
from sinus_common import params as structs
from sinus_common.plugins import Plugin, PluginError, split_prefixed
from sinus_common.yaml_errors import describe
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_ftc_controller.params import ControllerConfig
from sinus_master_input.params import MasterConfig
from sinus_robot_sim.params import BridgeConfig, PlantConfig

#: Each node's parameter structs: its own, what every GraphNode has, and the intruder
#: guards' timing where the node guards a stream (`use_sim_time` is rclpy's own).
NODE_STRUCTS: dict[str, tuple[type, ...]] = {
    "recorder": (RecorderConfig, structs.GraphNodeConfig),
    "plant": (PlantConfig, structs.GraphNodeConfig, structs.SenderTimingConfig),
    "bridge": (BridgeConfig, structs.GraphNodeConfig, structs.SenderTimingConfig),
    "diagnosis": (DiagnosisNodeConfig, structs.GraphNodeConfig),
    "controller": (ControllerConfig, structs.GraphNodeConfig, structs.SenderTimingConfig),
    "master": (MasterConfig, structs.GraphNodeConfig),
}


def node_parameters(
    opts: RunOptions, scenario: scenario_files.Scenario, duration_s: float, run_dir: Path
) -> dict[str, dict[str, Any]]:
    """The parameters of every node, written to DIR/params.yaml and passed to the nodes."""
    lockstep = opts.mode == "lockstep"
    # stop_flush_s: the nodes are stopped sources first and the recorder last, so each may
    # wait longer than a lone node's 1.5 s for the recorder's acknowledgements.
    common = {
        "use_sim_time": lockstep,
        "stats_dir": str(run_dir / "stats"),
        "stop_flush_s": 5.0,
    }
    return {
        "recorder": {
            **common,
            "bag_path": str(run_dir / "bag"),
            **({"live_port": opts.live_port} if opts.live_port else {}),
        },
        "plant": {
            **common,
            "rate_hz": opts.rate_hz,
            "seed": opts.seed,
            "duration_s": duration_s if lockstep else 0.0,
        },
        "bridge": {**common, "scenario_file": str(scenario.path), "seed": opts.seed},
        "diagnosis": {
            **common,
            "observer": opts.observer,
            "duration_s": duration_s if lockstep else 0.0,
        },
        "controller": {
            **common,
            "controller": opts.controller,
            "dither_nm": list(scenario.dither_nm),
            "seed": opts.seed,
            "rate_hz": opts.rate_hz,
            "duration_s": duration_s if lockstep else 0.0,
        },
        "master": {
            **common,
            "trajectory": scenario.trajectory,
            "seed": opts.seed,
            "rate_hz": opts.rate_hz,
        },
    }


def default_files() -> dict[tuple[str, str], Path]:
    """(node, parameter) -> the file that node reads when the parameter is empty."""
    from sinus_fdi_observer.model import default_model_path
    from sinus_fdi_observer.settings import default_settings_path
    from sinus_robot_sim.slave import default_plant_file

    plant = Path(default_plant_file())
    return {
        ("plant", "params_file"): plant,
        ("diagnosis", "model_file"): default_model_path(),
        ("diagnosis", "settings_file"): default_settings_path(),
        ("diagnosis", "params_file"): plant,
        ("controller", "params_file"): plant,
        ("bridge", "scenario_file"): Path(),  # set by node_parameters
    }


def check_config_files(params: dict[str, dict[str, Any]]) -> None:
    """Load every configuration file the nodes will read, before anything starts, so a
    malformed one is reported naming the file the user gave (ScenarioError)."""
    from sinus_fdi_observer.model import load_model
    from sinus_fdi_observer.plugins import needs_model
    from sinus_fdi_observer.settings import diagnosis_config
    from sinus_robot_sim.dynamics import load_plant_params

    observer = str(params["diagnosis"].get("observer", "ts_rflo"))
    model_needed = needs_model(observer)
    for (node, param), default in default_files().items():
        if param == "scenario_file":
            continue  # loaded (and checked) with the scenario
        path = Path(str(params[node].get(param) or default))
        try:
            if param == "model_file":
                if model_needed:
                    load_model(path)
            elif param == "settings_file":
                diagnosis_config(path, observer)
            else:
                load_plant_params(path)
        except (ValueError, OSError) as exc:
            raise scenario_files.ScenarioError(f"{node}.{param}: {exc}") from exc


def snapshot_config_files(params: dict[str, dict[str, Any]], run_dir: Path) -> None:
    """Copy every configuration file the nodes read into RUN_DIR/config/ and point the
    parameters at the copies, so the run directory alone says how the run was made (and
    `reanalyze` reproduces it after the installed files were recalibrated)."""
    target = run_dir / "config"
    target.mkdir(parents=True, exist_ok=True)
    for (node, param), default in default_files().items():
        source = Path(str(params[node].get(param) or default))
        if not source.is_file():
            continue  # the node says what is wrong with it when it starts
        copy = target / f"{node}.{param}.yaml"
        shutil.copyfile(source, copy)
        params[node][param] = str(copy)


def _is_parameter_value(value: Any) -> bool:
    scalar = (bool, int, float, str)
    if isinstance(value, scalar):
        return True
    if isinstance(value, list) and value:
        kinds = {type(v) for v in value}
        return (len(kinds) == 1 and isinstance(value[0], scalar)) or kinds <= {int, float}
    return False


def load_parameter_overrides(
    path: Path, managed: dict[str, dict[str, Any]]
) -> dict[str, dict[str, Any]]:
    """`--params FILE`: {node: {parameter: value}} (a `ros__parameters` level is allowed),
    checked before anything starts as the nodes check them: the node names, that no
    parameter the orchestration sets itself (`managed`) is given, and each value against
    the node's parameter structs (`NODE_STRUCTS`: the name, its kind, its range; the
    cross-field rules once merged, `check_structs`).
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise scenario_files.ScenarioError(f"{path}: cannot read: {exc.strerror}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise scenario_files.ScenarioError(f"{path}: not valid YAML: {describe(exc)}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise scenario_files.ScenarioError(f"{path}: must map node names to their parameters")
    names = NODE_NAMES
    out: dict[str, dict[str, Any]] = {}
    for node, values in data.items():
        if node not in names:
            raise scenario_files.ScenarioError(
                f"{path}: {node}: not a node of the graph (nodes: {', '.join(names)})"
            )
        out[str(node)] = _node_overrides(path, str(node), values, managed.get(node, {}))
    return out


def _node_overrides(path: Path, node: str, values: Any, managed: dict[str, Any]) -> dict[str, Any]:
    """One node's section of a --params file, checked (see load_parameter_overrides)."""
    if isinstance(values, dict) and set(values) == {"ros__parameters"}:
        values = values["ros__parameters"]
    if not isinstance(values, dict):
        raise scenario_files.ScenarioError(f"{path}: {node}: must map parameter names to values")
    for key, value in values.items():
        if key in managed:
            raise scenario_files.ScenarioError(
                f"{path}: {node}.{key}: set by the orchestration (use its command-line "
                "option or the scenario file)"
            )
        if not _is_parameter_value(value):
            raise scenario_files.ScenarioError(
                f"{path}: {node}.{key}: {value!r} is not a parameter value (a number, "
                "string, bool, or a non-empty list of one kind)"
            )
        _check_against_structs(path, node, str(key), value, managed)
    return dict(values)


def _plugin(node: str, values: dict[str, Any]) -> Plugin | None:
    """The plug-in the node's parameters choose (its observer or control law), if any;
    PluginError (one line) when the chosen one is missing or cannot be loaded."""
    from sinus_fdi_observer.plugins import is_builtin as builtin_observer
    from sinus_fdi_observer.plugins import observer_plugin
    from sinus_ftc_controller.plugins import is_builtin as builtin_law
    from sinus_ftc_controller.plugins import law_plugin

    if node == "diagnosis":
        observer = str(values.get("observer", "ts_rflo"))
        return None if builtin_observer(observer) else observer_plugin(observer)
    if node == "controller":
        law = str(values.get("controller", "flc"))
        return None if builtin_law(law) else law_plugin(law)
    return None


def _check_against_structs(
    path: Path, node: str, key: str, value: Any, managed: dict[str, Any] | None = None
) -> None:
    """A --params value checked as the node will check it: a parameter of one of its
    structs (or of the plug-in its observer / controller parameter chooses, by its
    prefixed name), of the field's kind, within the field's range."""
    known: dict[str, tuple[Any, structs.ParamInfo]] = {"use_sim_time": (False, _SIM_TIME)}
    for cls in NODE_STRUCTS[node]:
        known.update({name: (default, info) for name, default, info in structs.fields(cls)})
    try:
        plugin = _plugin(node, managed or {})
    except PluginError as exc:
        raise scenario_files.ScenarioError(f"{path}: {node}: {exc}") from None
    if plugin is not None:
        known.update({name: (default, info) for name, default, info in plugin.fields()})
    if key not in known:
        raise scenario_files.ScenarioError(
            f"{path}: {node}.{key}: node {node} has no parameter {key} "
            f"(its parameters: {', '.join(sorted(known))})"
        )
    default, info = known[key]
    try:
        structs.check_value(key, value, default, info)
    except structs.ParameterError as exc:
        raise scenario_files.ScenarioError(f"{path}: {node}.{exc}") from None


_SIM_TIME = structs.ParamInfo("rclpy's own: the ROS clock follows /clock.")


def check_structs(params: dict[str, dict[str, Any]], source: str) -> None:
    """Every node's parameters built into its structs, their cross-field rules run
    (`validate`), before anything starts; a violation is one line naming `source`."""
    for node, classes in NODE_STRUCTS.items():
        values = params.get(node, {})
        for cls in classes:
            mine = {k: v for k, v in values.items() if k in structs.names(cls)}
            try:
                structs.from_mapping(cls, mine, source=f"{source}: {node}")
            except structs.ParameterError as exc:
                raise scenario_files.ScenarioError(str(exc)) from None
        try:
            plugin = _plugin(node, values)
            if plugin is not None:
                _, given = split_prefixed(values, plugin.prefix)
                plugin.parameters(given, source=f"{source}: {node}")
        except PluginError as exc:
            raise scenario_files.ScenarioError(str(exc)) from None


def run_parameters(
    opts: RunOptions, scenario: scenario_files.Scenario, duration_s: float, run_dir: Path
) -> dict[str, dict[str, Any]]:
    """`node_parameters` with the --params overrides applied, every configuration file
    loaded once (ScenarioError naming it if one is malformed), before anything starts."""
    params = node_parameters(opts, scenario, duration_s, run_dir)
    if opts.params_file is not None:
        overrides = load_parameter_overrides(opts.params_file, params)
        for node, values in overrides.items():
            params[node].update(values)
    check_structs(params, str(opts.params_file or "the run's parameters"))
    check_config_files(params)
    return params


def write_parameter_file(params: dict[str, dict[str, Any]], path: Path) -> Path:
    """RUN_DIR/params.yaml: every node's section, as the nodes' --params-file reads it."""
    path.write_text(
        yaml.safe_dump(
            {name: {"ros__parameters": values} for name, values in params.items()},
            sort_keys=True,
        )
    )
    return path
