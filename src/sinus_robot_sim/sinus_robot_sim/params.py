"""The plant and bridge nodes' parameters, one frozen struct each (pure: no rclpy).

`PlantConfig` holds what the plant node declares (its physical plant is a separate thing:
`dynamics.PlantParams`, read from the plant parameter file `params_file` names), and
`BridgeConfig` what the bridge declares. The nodes build them with
`GraphNode.declare_struct`; the batch engine and the orchestration with
`sinus_common.params.from_mapping`, with the same checks. The sender-timing parameters of
the intruder guards (`intruder_adopt_after_s`, `intruder_clear_after_s`) are declared by
`GraphNode.declare_sender_timing` beside these.
"""

from __future__ import annotations

from dataclasses import dataclass

from sinus_common.joints import N_JOINTS
from sinus_common.params import param
from sinus_robot_sim.slave import (
    DEFAULT_ENCODER_NOISE_STD,
    DEFAULT_INITIAL_POSITION,
    DEFAULT_PERTURBATION,
    DEFAULT_SUBSTEPS,
    DEFAULT_TORQUE_NOISE_STD,
    default_plant_file,
)

SEED_MAX = 2**31 - 1


@dataclass(frozen=True)
class PlantConfig:
    """The plant node's parameters (see plant_node and stepper for what they do)."""

    rate_hz: float = param(500.0, "Control and publishing rate [Hz].", low=10.0, high=5000.0)
    substeps: int = param(DEFAULT_SUBSTEPS, "RK4 substeps per control period.", low=1, high=1000)
    seed: int = param(
        0, "Seed of the parameter perturbation and sensor noise.", low=0, high=SEED_MAX
    )
    perturbation: float = param(
        DEFAULT_PERTURBATION,
        "Relative deviation of the true plant parameters from the nominal ones.",
        low=0.0,
        high=0.5,
    )
    params_file: str = param("", "Plant parameter YAML (empty: the installed config/plant.yaml).")
    initial_position: tuple[float, ...] = param(
        DEFAULT_INITIAL_POSITION, "Initial joint position [m, rad, rad, rad]."
    )
    encoder_noise_std: tuple[float, ...] = param(
        DEFAULT_ENCODER_NOISE_STD,
        "Encoder noise standard deviation per joint [m, rad, rad, rad].",
    )
    torque_noise_std: tuple[float, ...] = param(
        DEFAULT_TORQUE_NOISE_STD,
        "Joint torque sensor noise standard deviation per joint [N*m].",
    )
    duration_s: float = param(
        0.0,
        "Stop stepping after this simulated time [s] (0: run until stopped).",
        low=0.0,
        high=1e6,
    )
    backbone_every: int = param(
        10, "Publish the backbone markers every N steps.", low=1, high=100000
    )
    command_timeout_s: float = param(
        0.030,
        "Real-time mode: brake when no good command arrived for this long [s].",
        low=0.001,
        high=10.0,
    )
    # Lock-step results must not depend on machine load, so this wait is long: it
    # catches a controller or bridge that stopped, not one that is a little slow.
    lockstep_command_wait_s: float = param(
        2.0,
        "Lock-step: brake the step whose command has not arrived this long after its "
        "state was published, then go on braking one step per "
        "lockstep_brake_period_s until commands come back [s of wall time].",
        low=0.001,
        high=60.0,
    )
    # Slower than real time (a fifth at 500 Hz): a restarted controller must work
    # through the stream's transient-local history and catch up with the plant, which a
    # Python node on a loaded machine does not at 500 steps per second.
    lockstep_brake_period_s: float = param(
        0.01,
        "Lock-step, commands silent: the wall time between two braked steps [s].",
        low=0.0001,
        high=10.0,
    )
    intruder_poll_s: float = param(
        0.2,
        "Look for other publishers on /slave/plant/servo_jf and /slave/servo_jf this "
        "often [s of wall time].",
        low=0.01,
        high=60.0,
    )
    diagnostics_period_s: float = param(
        1.0,
        "Publish /diagnostics at least this often [s of the plant's time] (and at once "
        "on a change of level).",
        low=0.001,
        high=3600.0,
    )

    def validate(self) -> None:
        if (
            len(self.initial_position) != N_JOINTS
            or len(self.encoder_noise_std) != N_JOINTS
            or len(self.torque_noise_std) != N_JOINTS
        ):
            raise ValueError(
                "initial_position, encoder_noise_std and torque_noise_std "
                f"need {N_JOINTS} values each"
            )

    def plant_file(self) -> str:
        """The plant parameter file: `params_file`, else the installed one."""
        return self.params_file or default_plant_file()


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge node's parameters (see bridge_node for what they do)."""

    scenario_file: str = param(
        "",
        "Scenario YAML whose `faults` and `link` lists are injected "
        "(empty: no faults, pass-through).",
    )
    seed: int = param(
        0,
        "Seed of the injected noise (noise fault kinds) and of the link's draws (jitter, drops).",
        low=0,
        high=SEED_MAX,
    )
    truth_period_s: float = param(
        0.1,
        "Publish /fault/truth at least every this much message time [s] "
        "(and at once when the active faults change).",
        low=0.001,
        high=3600.0,
    )
    params_file: str = param(
        "",
        "Plant parameter YAML whose joint limits and torque limits bound what the "
        "input gates accept (empty: the installed config/plant.yaml).",
    )
    input_clock_tolerance_s: float = param(
        0.5,
        "Drop a received message stamped further than this from the node's clock [s].",
        low=0.001,
        high=1e9,
    )
    diagnostics_period_s: float = param(
        1.0,
        "Publish the `bridge: input` status at least every this much message "
        "time [s] (and at once when its level changes).",
        low=0.001,
        high=3600.0,
    )
    link_timer_s: float = param(
        0.001,
        "Real time with link faults: check the delayed setpoints for delivery this "
        "often while some are in flight [s].",
        low=0.0001,
        high=0.1,
    )

    def plant_file(self) -> str:
        """The plant parameter file: `params_file`, else the installed one."""
        return self.params_file or default_plant_file()
