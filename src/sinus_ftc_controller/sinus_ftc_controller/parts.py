"""The controller's pure pieces, built from its parameter struct (no rclpy).

`build_parts` gives everything the controller node decides with: the law and its
`ControllerCore`, the hold supervisor (with the hold reference, the master-link monitor
and the watchdogs), the lock-step pairer, the real-time latest estimates, the intruder
monitor, the input gates and the /diagnostics statuses and schedule. The node only
feeds them messages and clocks and publishes what they decide.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sinus_common import contract
from sinus_common.safety import IntruderMonitor
from sinus_ftc_controller.controller_core import (
    ControllerCore,
    HoldReference,
    LinkMonitor,
    build_controller,
)
from sinus_ftc_controller.inputs import ControllerGates
from sinus_ftc_controller.pairing import LatestEstimates, LockstepPairer
from sinus_ftc_controller.params import ControllerConfig
from sinus_ftc_controller.status import ControllerStatus, DiagnosticsSchedule
from sinus_ftc_controller.supervisor import HoldSupervisor
from sinus_robot_sim.dynamics import PlantParams
from sinus_robot_sim.slave import step_period_ns

#: The streams only their expected node may publish.
SETPOINT_TOPICS = (contract.MASTER_SETPOINT_JS.name, contract.SLAVE_SETPOINT_JS.name)


@dataclass
class ControllerParts:
    core: ControllerCore
    supervisor: HoldSupervisor
    pairer: LockstepPairer
    latest: LatestEstimates
    intruders: IntruderMonitor
    gates: ControllerGates
    status: ControllerStatus
    schedule: DiagnosticsSchedule
    period_ns: int


def build_parts(
    cfg: ControllerConfig,
    nominal: PlantParams,
    *,
    lockstep: bool,
    adopt_after_ns: int,
    clear_after_ns: int,
    epoch: Callable[[], float],
    law_params: Any = None,
) -> ControllerParts:
    """The pieces for `cfg` on the nominal plant; `lockstep`: the graph runs on the
    plant's /clock; `adopt_after_ns`, `clear_after_ns`: the intruder guard's sender
    timing; `epoch`: the wall clock (s since the epoch) dating intruder episodes;
    `law_params`: a plug-in law's parameter struct (`params.law_parameters`).
    Raises ValueError (ConfigError) on a configuration the law refuses."""
    core = build_controller(cfg, nominal, law_params)
    period_ns = step_period_ns(cfg.rate_hz)
    link = LinkMonitor(period_ns, round(cfg.link_age_warn_s * 1e9), round(cfg.link_clean_s * 1e9))
    supervisor = HoldSupervisor(
        HoldReference(cfg.recover_s, cfg.recover_velocity),
        link,
        setpoint_timeout_ns=round(cfg.setpoint_timeout_s * 1e9),
        state_timeout_ns=cfg.state_timeout_periods * period_ns,
        lockstep=lockstep,
        uses_estimates=cfg.uses_estimates,
    )
    pairer = LockstepPairer(
        uses_estimates=cfg.uses_estimates,
        setpoint_wait_s=cfg.lockstep_setpoint_wait_s,
        estimate_wait_s=cfg.lockstep_estimate_wait_s,
        state_wait_s=cfg.lockstep_state_wait_s,
        duration_ns=round(cfg.duration_s * 1e9),
    )
    intruders = IntruderMonitor(
        {topic: contract.EXPECTED_PUBLISHERS[topic] for topic in SETPOINT_TOPICS},
        adopt_after_ns=adopt_after_ns,
        clear_after_ns=clear_after_ns,
        epoch=epoch,
    )
    gates = ControllerGates.build(
        nominal,
        tolerance_ns=round(1e9 * cfg.input_clock_tolerance_s),
        uses_estimates=cfg.uses_estimates,
    )
    status = ControllerStatus(
        cfg.controller,
        core,
        supervisor,
        pairer if lockstep else None,
        intruders,
        gates.used,
        cfg.estimate_timeout_s,
    )
    return ControllerParts(
        core,
        supervisor,
        pairer,
        LatestEstimates(cfg.estimate_timeout_s),
        intruders,
        gates,
        status,
        DiagnosticsSchedule(cfg.diagnostics_every),
        period_ns,
    )
