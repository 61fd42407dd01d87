"""The controller node's parameters as one frozen, validated struct (no rclpy).

The node builds it with `GraphNode.declare_struct(ControllerConfig)`; the batch engine
and the benchmarks with `sinus_common.params.from_mapping(ControllerConfig, overrides)`,
with the same defaults, ranges and checks. `controller_core.build_controller(config,
nominal)` turns it into the law and its `ControllerCore`, the same in both.

Not here: `use_sim_time` (lock-step or real time), and the two sender-timing parameters
of the intruder guard (`intruder_adopt_after_s`, `intruder_clear_after_s`) that the
plant, the bridge and the controller declare alike (`GraphNode.declare_sender_timing`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sinus_common.joints import N_JOINTS
from sinus_common.params import param
from sinus_common.plugins import PluginError
from sinus_ftc_controller import oflc
from sinus_ftc_controller.controller_core import (
    CONTROLLERS,
    DEFAULT_DITHER_HOLD_STEPS,
    FUZZY_INPUTS,
    OBSERVER_BASED,
)
from sinus_ftc_controller.plugins import GROUP, law_plugin, uses_estimates

#: The master console's velocity limit per joint [m/s, rad/s x3], the default of its
#: `velocity_limit` (sinus_master_input.console.DEFAULT_VELOCITY_LIMIT; a test holds them
#: equal). Not imported: the console module brings scipy, seconds of a restart.
CONSOLE_VELOCITY_LIMIT: tuple[float, ...] = (0.05, 4.0, 5.0, 3.0)


@dataclass(frozen=True)
class ControllerConfig:
    """Every parameter of the controller node (the ROS names), defaults as the node's."""

    controller: str = param(
        "flc",
        f"Control law: one of {CONTROLLERS}, or an installed plug-in (entry point group "
        f"{GROUP}; its parameters are <name>.<parameter>).",
    )
    kp: tuple[float, ...] = param(
        (oflc.DEFAULT_KP,) * N_JOINTS, "Proportional gain per joint [1/s^2]."
    )
    kd: tuple[float, ...] = param((oflc.DEFAULT_KD,) * N_JOINTS, "Derivative gain per joint [1/s].")
    ki: tuple[float, ...] = param((oflc.DEFAULT_KI,) * N_JOINTS, "Integral gain per joint [1/s^3].")
    integral_limit: tuple[float, ...] = param(
        oflc.DEFAULT_INTEGRAL_LIMIT,
        "Anti-windup bound of the error integral per joint [m*s, rad*s, rad*s, rad*s].",
    )
    estimate_timeout_s: float = param(
        0.05,
        "oflc/adaptive, real time: answer with the FLC on the measurement when the "
        "latest estimates are older than this [s of message time].",
        low=0.001,
        high=60.0,
    )
    # Lock-step results must not depend on machine load, so the wait there is long: it
    # catches an observer that stopped, not one that is a little slow.
    lockstep_estimate_wait_s: float = param(
        1.0,
        "oflc/adaptive, lock-step: answer with the FLC on the measurement when the "
        "estimates for a state are this late [s of wall time].",
        low=0.001,
        high=60.0,
    )
    fuzzy_inputs: str = param(
        "symmetric", f"adaptive: Table 4's input convention, one of {tuple(FUZZY_INPUTS)}."
    )
    fuzzy_error_full_scale: tuple[float, ...] = param(
        oflc.DEFAULT_ERROR_FULL_SCALE,
        "adaptive: tracking error at the edge of Table 4's error universe (0.1) per "
        "joint [m, rad, rad, rad].",
    )
    fuzzy_change_full_scale: tuple[float, ...] = param(
        oflc.DEFAULT_CHANGE_FULL_SCALE,
        "adaptive: error rate at the edge of Table 4's change universe (2) per joint "
        "[m/s, rad/s, rad/s, rad/s].",
    )
    alpha_reference: float = param(
        0.0,
        "adaptive: the gains are scaled by alpha / alpha_reference; 0 takes "
        "alpha_online(0, 0) (resting gains = kp, kd, ki); 1 is eq. 36 literally.",
        low=0.0,
        high=2.0,
    )
    alpha_smoothing_s: float = param(
        0.02,
        "adaptive: time constant of the first-order filter on alpha_online [s] (0: none).",
        low=0.0,
        high=10.0,
    )
    params_file: str = param(
        "", "Nominal plant parameter YAML (empty: sinus_robot_sim's config/plant.yaml)."
    )
    diagnostics_every: int = param(
        500, "Publish /diagnostics every N commands (and on change).", low=1, high=1000000
    )
    realtime_diagnostics_gap_s: float = param(
        0.05,
        "Real time: at least this long between two /diagnostics of the controller (a "
        "change of level waits this long at most) [s of the node clock]; 0: at once.",
        low=0.0,
        high=10.0,
    )
    setpoint_timeout_s: float = param(
        0.030,
        "Hold when no setpoint was delivered for this long [s of message time in "
        "lock-step, of the node clock in real time].",
        low=0.001,
        high=60.0,
    )
    state_timeout_periods: int = param(
        3,
        "Real time: hold (a timer commands the last position) when no state came for "
        "this many control periods.",
        low=1,
        high=100000,
    )
    rate_hz: float = param(
        500.0,
        "Control rate of the graph (the plant's and the master's rate_hz) [Hz]: the "
        "period of the state timeout, the real-time hold timer and the setpoint gaps.",
        low=10.0,
        high=5000.0,
    )
    intruder_poll_s: float = param(
        0.2,
        "Look for intruders publishing setpoints every this long [s of wall time].",
        low=0.01,
        high=60.0,
    )
    lockstep_setpoint_wait_s: float = param(
        1.0,
        "Lock-step: a state's setpoint message this late is taken as 'nothing "
        "delivered' [s of wall time].",
        low=0.001,
        high=60.0,
    )
    lockstep_state_wait_s: float = param(
        3.0,
        "Lock-step: report the state STALE when none came this long after a command "
        "[s of wall time].",
        low=0.001,
        high=60.0,
    )
    recover_s: float = param(
        0.3,
        "After a hold, go from the hold point to the live setpoint over this long [s] "
        "(longer when the setpoint went far: see recover_velocity).",
        low=0.0,
        high=60.0,
    )
    recover_velocity: tuple[float, ...] = param(
        CONSOLE_VELOCITY_LIMIT,
        "After a hold, the reference moves back at most this fast per joint "
        "[m/s, rad/s x3] (the master console's velocity limit).",
    )
    link_age_warn_s: float = param(
        0.02,
        "Real time: a setpoint older than this on arrival is late (master link WARN) [s].",
        low=0.0,
        high=60.0,
    )
    link_clean_s: float = param(
        0.5,
        "The master link is OK again after this long without a fault [s].",
        low=0.0,
        high=60.0,
    )
    duration_s: float = param(
        0.0,
        "Lock-step: the plant's duration_s (0: unknown); no state is expected after "
        "the one stamped at or after it, so the graph falling quiet then is no fault [s].",
        low=0.0,
        high=1e6,
    )
    # Identification runs: a pseudo-random binary torque dither, independent of the
    # feedback, so the recorded torques excite the plant's fast (inertial) dynamics.
    dither_nm: tuple[float, ...] = param(
        (0.0,) * N_JOINTS,
        "PRBS torque dither amplitude per joint added to the command [N*m] (0: none).",
    )
    seed: int = param(0, "Seed of the dither sequence.", low=0, high=2**31 - 1)
    dither_hold_steps: int = param(
        DEFAULT_DITHER_HOLD_STEPS,
        "Commands each dither level is held for (longer holds move the joint further "
        "than the encoder noise within the controller's bandwidth).",
        low=1,
        high=1000,
    )
    # Stamps far from the node's clock are refused: besides a bad sender, that is a
    # restarted controller's backlog (transient-local history it must not answer).
    input_clock_tolerance_s: float = param(
        0.5,
        "Drop an input stamped further than this from the node's clock [s].",
        low=0.001,
        high=1e6,
    )

    @property
    def uses_estimates(self) -> bool:
        """The law takes the observer's estimates (oflc, adaptive; a plug-in that says
        so)."""
        if self.controller in CONTROLLERS:
            return self.controller in OBSERVER_BASED
        return uses_estimates(self.controller)

    def validate(self) -> None:
        if self.controller not in CONTROLLERS:
            try:
                law_plugin(self.controller)
            except PluginError as exc:
                # "parameter controller: 'x' is not one of ..." as for the built-ins
                problem = str(exc).removeprefix("control law ")
                raise ValueError(f"parameter controller: {problem}") from None
        if self.fuzzy_inputs not in FUZZY_INPUTS:
            raise ValueError(
                f"parameter fuzzy_inputs: '{self.fuzzy_inputs}' is not one of "
                f"{', '.join(FUZZY_INPUTS)}"
            )
        if len(self.dither_nm) != N_JOINTS or any(d < 0.0 for d in self.dither_nm):
            raise ValueError("parameter dither_nm: expected four non-negative torques")
        if not all(v > 0.0 for v in self.recover_velocity):
            raise ValueError("parameter recover_velocity: expected positive values")
        if len(self.recover_velocity) != N_JOINTS:
            raise ValueError("parameter recover_velocity: expected four values")


def law_parameters(config: ControllerConfig, values: Mapping[str, Any] | None) -> Any:
    """The parameter struct of `config.controller` when it is a plug-in law, from
    `values` (its parameters without the ``<name>.`` prefix; PluginError naming the
    plug-in and the parameter); None for a built-in (`values` must then be empty)."""
    if config.controller in CONTROLLERS:
        if values:
            raise PluginError(
                f"control law {config.controller} is built in: no parameters "
                f"{', '.join(f'{config.controller}.{k}' for k in sorted(values))}"
            )
        return None
    return law_plugin(config.controller).parameters(values, source="controller")
