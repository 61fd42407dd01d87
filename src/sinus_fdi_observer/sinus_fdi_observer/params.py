"""The diagnosis node's parameters as one frozen, validated struct (no rclpy).

`DiagnosisNodeConfig` holds every ROS parameter of the diagnosis node (name, default,
description with unit, range); the node gets it with `declare_struct`, the batch engine
and `reanalyze` with `sinus_common.params.from_mapping`. It is not the core's
`diagnosis.DiagnosisConfig` (observer noise levels, thresholds, timing), which
`settings.diagnosis_config` reads from the settings file this struct names;
`builder.build_diagnosis_core` makes the core from it as the node does.
"""

from __future__ import annotations

from dataclasses import dataclass

from sinus_common.params import param
from sinus_common.plugins import PluginError
from sinus_fdi_observer.observers import OBSERVERS
from sinus_fdi_observer.pipeline import MODELS
from sinus_fdi_observer.plugins import GROUP, observer_plugin


@dataclass(frozen=True)
class DiagnosisNodeConfig:
    observer: str = param(
        "ts_rflo",
        f"Fault observer: one of {OBSERVERS}, or an installed plug-in (entry point group "
        f"{GROUP}; its parameters are <name>.<parameter>).",
    )
    model: str = param("fuzzy_arx_laguerre", f"Identified model the observer runs on: {MODELS}.")
    model_file: str = param("", "Identified model YAML (empty: the installed config/model.yaml).")
    settings_file: str = param(
        "", "Observer and threshold settings YAML (empty: the installed config/diagnosis.yaml)."
    )
    params_file: str = param(
        "",
        "Nominal plant parameter YAML for the momentum observer and the input gates' "
        "physical range (empty: sinus_robot_sim's).",
    )
    diagnostics_period_s: float = param(
        0.1,
        "Publish /diagnostics at least this often [s of message time].",
        low=0.001,
        high=60.0,
    )
    input_clock_tolerance_s: float = param(
        0.5,
        "Drop a message stamped further than this from the node's clock [s]; in "
        "lock-step only a stamp ahead of /clock is checked (see clock_reference).",
        low=0.001,
        high=1.0e6,
    )
    stale_after_s: float = param(
        0.5,
        "Real time: report every joint STALE when no measurement came for this long [s].",
        low=0.01,
        high=60.0,
    )
    lockstep_stale_after_s: float = param(
        3.0,
        "Lock-step: report every joint STALE when no measurement came for this long of "
        "wall time before the run's end (/clock stands still: the plant is gone) [s].",
        low=0.01,
        high=600.0,
    )
    duration_s: float = param(
        0.0,
        "Lock-step: the plant's duration_s (0: unknown); no measurement is expected "
        "after the one stamped at or after it, so none coming then is no fault [s].",
        low=0.0,
        high=1e6,
    )

    def validate(self) -> None:
        if self.observer not in OBSERVERS:
            try:
                observer_plugin(self.observer)
            except PluginError as exc:
                # "parameter observer: 'x' is not one of ..." as for the built-ins
                problem = str(exc).removeprefix("observer ")
                raise ValueError(f"parameter observer: {problem}") from None
        if self.model not in MODELS:
            raise ValueError(f"parameter model: '{self.model}' is not one of {MODELS}")

    @property
    def diagnostics_period_ns(self) -> int:
        """diagnostics_period_s in integer ns."""
        return round(1e9 * self.diagnostics_period_s)

    @property
    def input_clock_tolerance_ns(self) -> int:
        """input_clock_tolerance_s in integer ns (the input gates' clock check)."""
        return round(self.input_clock_tolerance_s * 1e9)

    @property
    def duration_ns(self) -> int:
        """duration_s in integer ns (0: unknown)."""
        return round(1e9 * self.duration_s)
