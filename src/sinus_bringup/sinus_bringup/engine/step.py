"""One lock-step step of the graph, in process: the ring of its nodes' cores (pure core).

`Ring.step(k)` runs, for the state stamped ``t_k = k * dt`` (integer ns), what the
lock-step graph's nodes run, in the graph's order:

1. plant: its true state at t_k, read by its sensors (encoder, drive velocity, joint
   torque sensor reading the last applied motor torque; zero before the first command):
   /slave/plant/measured_js;
2. bridge: the scenario's sensor faults at t_k (`FaultInjector.apply_sensor`):
   /slave/measured_js;
3. master: the scripted setpoint for t_k through the console's teleoperation chain:
   /master/setpoint_js (stepped here, or ahead of the run: `setpoints`, below);
4. diagnosis: the measurement paired with the command that led to it by the diagnosis
   node's own `pipeline.StepPairer` (lock-step: the command of t_(k-1), the torque
   sensor's reading at k = 0) through `DiagnosisCore.step`: /fdi/*;
5. controller: `ControllerCore.command` on the measurement and setpoint, with step k's
   estimates for oflc / adaptive: /slave/servo_jf (which the diagnosis then hears);
6. bridge: the scenario's actuator faults (`FaultInjector.apply_actuator`):
   /slave/plant/servo_jf;
7. plant: one period under the applied torques (not after the last state, `n_steps`, as
   the plant node stops stepping at the run's duration).

The ring's objects are built as the nodes build them by `engine.nodes.build_ring`. In
lock-step the master hears nothing from the loop (following, no clutch, operator
present: its setpoints depend on the script and the stamps only), so a ring may be given
its setpoints stepped ahead by the same chain (`setpoints`, `engine.nodes.master_stream`,
which runs of the same master parameters share); without them it steps the chain itself.
`TimedRing` times the diagnosis and controller parts (`perf`'s core measurement).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from sinus_common.joints import N_JOINTS
from sinus_common.reading import NS_PER_S
from sinus_fdi_observer.diagnosis import DiagnosisCore, DiagnosisStep
from sinus_fdi_observer.pipeline import Measurement, StepPairer
from sinus_ftc_controller.controller_core import ControllerCore
from sinus_master_input.console import script_position
from sinus_master_input.teleop import TeleopOutput, TeleopProcessor
from sinus_master_input.trajectories import Trajectory
from sinus_robot_sim.dynamics import SlavePlant
from sinus_robot_sim.faults import FaultInjector
from sinus_robot_sim.kinematics import tip_poses
from sinus_robot_sim.plant_noise import SensorNoise

FloatArray = npt.NDArray[np.float64]
T = TypeVar("T")
#: The diagnosis' (actuator-fault, encoder-fault) estimates, None for the FLC.
Estimates = tuple[FloatArray, FloatArray] | None


@dataclass(frozen=True)
class StepRecord:
    """What one step computed: the values of the messages stamped `t_ns` (arrays (4,),
    the cores' own outputs: read them, do not modify them)."""

    t_ns: int
    plant_position: FloatArray  # the true state
    plant_velocity: FloatArray
    plant_measured: Measurement  # /slave/plant/measured_js
    measured: Measurement  # /slave/measured_js (after the sensor faults)
    setpoint: TeleopOutput  # /master/setpoint_js: .q, .qd
    diagnosis: DiagnosisStep  # /fdi/*
    command: FloatArray  # /slave/servo_jf
    gain_scale: FloatArray  # /ftc/gains position
    alpha: FloatArray | None  # /ftc/gains velocity (adaptive; None otherwise)
    saturated: npt.NDArray[np.bool_]
    applied_command: FloatArray  # /slave/plant/servo_jf (after the actuator faults)


@dataclass
class MasterStream:
    """The master node's setpoints of a lock-step run: what its teleoperation chain
    (`console.console_teleop` on `console.scripted_trajectory`) gives for the states
    stamped ``k * dt_ns``, k < n, following with no clutch, as the node steps it. Read
    only: runs with the same master parameters and stamps share one."""

    outputs: tuple[TeleopOutput, ...]  # /master/setpoint_js of each state
    position: FloatArray  # (n, 4) the outputs' q
    velocity: FloatArray  # (n, 4) the outputs' qd
    _tip_poses: FloatArray | None = field(default=None, repr=False)

    def tip_poses(self) -> FloatArray:
        """/master/setpoint_cp of each state, (n, 4, 4) (`kinematics.tip_poses`, once)."""
        if self._tip_poses is None:
            self._tip_poses = tip_poses(self.position)
            self._tip_poses.flags.writeable = False
        return self._tip_poses


@dataclass
class Ring:
    """The lock-step graph's nodes as their cores, one `step` per state.

    `n_steps`: the plant's periods (states 0..n_steps are stepped); `dt_ns`: the period.
    """

    slave: SlavePlant
    sensors: SensorNoise
    injector: FaultInjector
    trajectory: Trajectory
    teleop: TeleopProcessor
    core: DiagnosisCore
    controller: ControllerCore
    dt_ns: int
    n_steps: int
    pairer: StepPairer = field(default_factory=lambda: StepPairer(wait=True))
    applied: FloatArray = field(default_factory=lambda: np.zeros(N_JOINTS))  # last motor torques
    #: The master's outputs stepped ahead (None: `teleop` steps at each state).
    setpoints: MasterStream | None = None

    @property
    def n_states(self) -> int:
        return self.n_steps + 1

    def step(self, k: int) -> StepRecord:
        """Step k (stamped ``k * dt_ns``) of the ring, parts 1-7 of the module's list."""
        t_ns = k * self.dt_ns
        t_s = t_ns / NS_PER_S
        # 1. plant: state and sensors at t_k
        q_true, qd_true = self.slave.q, self.slave.qd
        q_m, qd_m, tau_m = self.sensors.measure(q_true, qd_true, self.applied)
        # 2. bridge: sensor faults
        q_f, v_f, tau_f = self.injector.apply_sensor(t_s, q_m, qd_m, tau_m)
        measured = Measurement(t_ns, q_f, v_f, tau_f)
        # 3. master: the setpoint for t_k
        if self.setpoints is not None:
            setpoint = self.setpoints.outputs[k]
        else:
            setpoint = self.teleop.step(
                script_position(self.trajectory, t_ns), clutch=False, operator_present=True
            )
        # 4. diagnosis: the measurement with the command that led to it
        diagnosis = self.diagnose(measured, self.pair(measured))
        # 5. controller, whose command the diagnosis hears
        ctl = self.controller
        estimates = (diagnosis.actuator_fault, diagnosis.encoder_fault)
        tau = self.control(measured, setpoint, estimates if ctl.uses_estimates else None)
        self.pairer.add_command(t_ns, tau)
        # 6. bridge: actuator faults
        self.applied = self.injector.apply_actuator(t_s, tau)
        # 7. plant: one period (none after the last state)
        if k < self.n_steps:
            self.slave.step(self.applied, self.dt_ns * 1e-9)
        return StepRecord(
            t_ns=t_ns,
            plant_position=q_true,
            plant_velocity=qd_true,
            plant_measured=Measurement(t_ns, q_m, qd_m, tau_m),
            measured=measured,
            setpoint=setpoint,
            diagnosis=diagnosis,
            command=tau,
            gain_scale=ctl.gain_scale,
            alpha=ctl.alpha,
            saturated=ctl.saturated,
            applied_command=self.applied,
        )

    def pair(self, m: Measurement) -> FloatArray:
        """The command that led to `m`, by the diagnosis node's pairer (in lock-step the
        command of the step before is always in: every measurement is released)."""
        self.pairer.add_measurement(m)
        released = list(self.pairer.ready())
        if len(released) != 1 or released[0][0] is not m:
            raise RuntimeError(f"the pairer did not release the measurement of {m.t_ns} ns")
        return released[0][1]

    def diagnose(self, m: Measurement, command: FloatArray) -> DiagnosisStep:
        return self.core.step(m.t_ns, m.position, m.velocity, m.effort, command)

    def control(self, m: Measurement, setpoint: TeleopOutput, estimates: Estimates) -> FloatArray:
        return self.controller.command(
            m.t_ns, m.position, m.velocity, setpoint.q, setpoint.qd, estimates
        )


@dataclass
class TimedRing(Ring):
    """A `Ring` timing its diagnosis and controller parts per step: wall time
    (`time.perf_counter_ns`) of each, and the thread's CPU time of both
    (`time.thread_time_ns`), in ns."""

    observer_ns: list[int] = field(default_factory=list)
    controller_ns: list[int] = field(default_factory=list)
    cpu_ns: list[int] = field(default_factory=list)

    def diagnose(self, m: Measurement, command: FloatArray) -> DiagnosisStep:
        out, wall_ns, cpu_ns = _timed(lambda: super(TimedRing, self).diagnose(m, command))
        self.observer_ns.append(wall_ns)
        self.cpu_ns.append(cpu_ns)
        return out

    def control(self, m: Measurement, setpoint: TeleopOutput, estimates: Estimates) -> FloatArray:
        out, wall_ns, cpu_ns = _timed(
            lambda: super(TimedRing, self).control(m, setpoint, estimates)
        )
        self.controller_ns.append(wall_ns)
        self.cpu_ns[-1] += cpu_ns
        return out


def _timed(call: Callable[[], T]) -> tuple[T, int, int]:
    """call()'s value, wall time and the thread's CPU time [ns]."""
    c0 = time.thread_time_ns()
    t0 = time.perf_counter_ns()
    out = call()
    t1 = time.perf_counter_ns()
    return out, t1 - t0, time.thread_time_ns() - c0
