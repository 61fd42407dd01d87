"""The diagnosis node's objects from its parameters, as the node builds them (no rclpy).

The node, and whatever must compute what the node computes (the batch engine,
`reanalyze`), build the nominal plant, the diagnosis core and the input gates from a
`params.DiagnosisNodeConfig` here: an empty file parameter means the installed default.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sinus_common import contract
from sinus_common.gates import InputGate
from sinus_common.plugins import PluginError
from sinus_fdi_observer.diagnosis import DiagnosisCore
from sinus_fdi_observer.model import IdentifiedModel, default_model_path
from sinus_fdi_observer.params import DiagnosisNodeConfig
from sinus_fdi_observer.pipeline import build_core
from sinus_fdi_observer.plugins import is_builtin, observer_plugin
from sinus_fdi_observer.settings import default_settings_path
from sinus_robot_sim.dynamics import PlantParams, load_plant_params
from sinus_robot_sim.ranges import input_range
from sinus_robot_sim.slave import default_plant_file

#: What the node reads of each input.
MEASURED_CHANNELS = ("position", "velocity", "effort")
COMMAND_CHANNELS = ("effort",)


def nominal_plant(config: DiagnosisNodeConfig) -> PlantParams:
    """The nominal plant parameters of `params_file` (empty: sinus_robot_sim's)."""
    return load_plant_params(config.params_file or default_plant_file())


def build_diagnosis_core(
    config: DiagnosisNodeConfig,
    nominal: PlantParams | None = None,
    identified: IdentifiedModel | None = None,
    observer_params: Any = None,
) -> DiagnosisCore:
    """The diagnosis core of `config` (`pipeline.build_core` on its files). `nominal`
    (default: `nominal_plant(config)`) and `identified` (default: the model_file's, read)
    let a caller that builds many share what it has loaded once; `observer_params`: a
    plug-in observer's parameter struct (`observer_parameters`)."""
    if nominal is None:
        nominal = nominal_plant(config)
    return build_core(
        config.observer,
        config.settings_file or default_settings_path(),
        config.model_file or default_model_path(),
        nominal,
        config.model,
        identified=identified,
        observer_params=observer_params,
    )


def observer_parameters(config: DiagnosisNodeConfig, values: Mapping[str, Any] | None) -> Any:
    """The parameter struct of `config.observer` when it is a plug-in, from `values` (its
    parameters without the ``<name>.`` prefix; PluginError naming the plug-in and the
    parameter); None for a built-in (which takes none here: `values` must be empty)."""
    if is_builtin(config.observer):
        if values:
            raise PluginError(
                f"observer {config.observer} is built in: no parameters "
                f"{', '.join(f'{config.observer}.{k}' for k in sorted(values))}"
            )
        return None
    return observer_plugin(config.observer).parameters(values, source="diagnosis")


def input_gates(config: DiagnosisNodeConfig, nominal: PlantParams) -> dict[str, InputGate]:
    """The node's input gates by topic: /slave/measured_js (MEASURED_CHANNELS) and
    /slave/servo_jf (COMMAND_CHANNELS), within the slave's physical range
    (`ranges.input_range` of `nominal`) and input_clock_tolerance_s of the node's clock."""
    physical = input_range(nominal)
    return {
        topic: InputGate(
            topic, channels, physical, clock_tolerance_ns=config.input_clock_tolerance_ns
        )
        for topic, channels in (
            (contract.MEASURED_JS.name, MEASURED_CHANNELS),
            (contract.SERVO_JF.name, COMMAND_CHANNELS),
        )
    }
