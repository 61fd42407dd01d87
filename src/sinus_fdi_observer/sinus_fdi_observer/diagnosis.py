"""Residuals, sliding-mode adaptive thresholds, detection and identification (eqs. 29-32).

One `DiagnosisCore.step` per measurement. The residual bank (the paper's block (h)) holds
two observers of the chosen kind and one consistency check, per joint:

- ``O_u``, driven by the torque *command* u and corrected by the encoder. Its output error
  (eq. 29) is the **position channel** and its fault estimate the actuator-fault estimate.
  It disagrees with the measurements when the actuator or the encoder is faulty.
- ``O_tau``, the same observer driven by the **joint torque sensor** reading instead of the
  command. It disagrees when the torque sensor or the encoder is faulty, never for an
  actuator fault (the torque sensor sees what the actuator really delivers).
- the **torque channel** ``r_tau = tau_sensor - u``: the torque sensor against the command.
  Non-zero for actuator and torque-sensor faults, blind to encoder faults.

Each of the three is compared with its own adaptive threshold (eq. 30), which gives three
flags per joint; a fault is *detected* (eq. 31) when any flag rises and *identified*
(eq. 32) when the flags seen since detection form one of the patterns

    torque + O_u          -> actuator
    O_u + O_tau           -> sensor (position encoder)
    torque + O_tau        -> sensor (joint torque sensor)
    torque + O_u + O_tau  -> actuator and sensor

This is the paper's "actuator: r_a >= TH_a and r_s < TH_s / sensor: ... / both" with the
two paper residuals realised as physically separable channels (docs/architecture.md).
An identified fault stays latched (ERROR) for the rest of the run, with the class it was
given within ``settle_s`` of its detection: the slave must not resume trusting a part that
failed once, and flags that rise later on that joint are the fault's own aftermath (a
joint driven into its stop, the observers' transients), not a new verdict. A detection
whose flags never form a pattern and clear for ``release_s`` returns to OK.
"""

from __future__ import annotations

import copy
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_common.joints import JOINT_NAMES, N_JOINTS
from sinus_fdi_observer.kernels import (
    adapt_thresholds,
    after_decision,
    bank_front,
    channels,
    torque_inputs,
)
from sinus_fdi_observer.observers import (
    OBSERVERS,
    ModelObserver,
    MomentumObserver,
    ObserverGains,
    ObserverOutput,
    OutputCorrector,
    StateSpaceModel,
)
from sinus_fdi_observer.plugins import ObserverContext, PluginObserver, observer_plugin
from sinus_robot_sim.dynamics import PlantParams

FloatArray = npt.NDArray[np.float64]

OK, WARN, ERROR, STALE = 0, 1, 2, 3
FLAG_TORQUE, FLAG_COMMAND, FLAG_SENSOR = 1, 2, 4
PATTERNS = {
    FLAG_TORQUE | FLAG_COMMAND: ("actuator", ""),
    FLAG_COMMAND | FLAG_SENSOR: ("sensor", "encoder"),
    FLAG_TORQUE | FLAG_SENSOR: ("sensor", "torque_sensor"),
    FLAG_TORQUE | FLAG_COMMAND | FLAG_SENSOR: ("actuator_sensor", "encoder"),
}


@dataclass(frozen=True)
class ThresholdShape:
    """Eq. 30's sliding-mode adaptation, shared by every channel.

    The threshold is ``TH = minimum * (1 + gain * env)``: ``env`` (dimensionless, in
    multiples of the minimum) follows the channel's magnitude through the sliding surface
    ``s = lam e + (lam/2)^2 sum(e) dt + de/dt`` (e = |r|/minimum - env) at the bounded rate
    ``slew`` per second, ``env`` in [0, cap]. Model error that grows with fast motion raises
    the threshold slowly; a fault outruns it. Adaptation stops on a joint once detected.
    """

    slew: float = 2.0
    lam: float = 20.0
    gain: float = 0.5
    cap: float = 1.0


class _Adaptive:
    """Eq. 30's threshold on `minimum`, `env`, `integral`, `err_prev` (arrays of one
    shape: (k, 4) for a bank, (4,) for one channel) with `dt` and `shape`."""

    minimum: FloatArray
    env: FloatArray
    integral: FloatArray
    err_prev: FloatArray
    dt: float
    shape: ThresholdShape

    @property
    def value(self) -> FloatArray:
        """The threshold of every channel held, the shape of `minimum`."""
        result: FloatArray = self.minimum * (1.0 + self.shape.gain * self.env)
        return result

    def adapt(self, magnitude: FloatArray, frozen: npt.NDArray[np.bool_]) -> None:
        """One step of every channel held: `magnitude` shaped as `minimum`, `frozen` per
        joint (4,). Compiled (`kernels.adapt_thresholds`, the arrays updated in place)."""
        sh = self.shape
        rows = (self.minimum, self.env, self.integral, self.err_prev)
        minimum, env, integral, err_prev = (np.atleast_2d(a) for a in rows)
        adapt_thresholds(
            minimum,
            env,
            integral,
            err_prev,
            np.ascontiguousarray(np.atleast_2d(magnitude), dtype=np.float64),
            np.ascontiguousarray(frozen, dtype=np.bool_),
            float(self.dt),
            float(sh.slew),
            float(sh.lam),
            (sh.lam / 2.0) ** 2,
            float(sh.cap),
        )


class ThresholdBank(_Adaptive):
    """Eq. 30 for several channels at once: row i of each array is channel i, (k, 4).

    The arithmetic is `SlidingThreshold`'s, element by element, so a bank of k channels
    gives exactly what k separate thresholds give, for a k-th of the calls.
    """

    def __init__(self, minimums: list[FloatArray], dt: float, shape: ThresholdShape) -> None:
        self.minimum: FloatArray = np.array([np.asarray(m, dtype=float) for m in minimums])
        self.dt = dt
        self.shape = shape
        self.env: FloatArray = np.zeros_like(self.minimum)
        self.integral: FloatArray = np.zeros_like(self.minimum)
        self.err_prev: FloatArray = np.zeros_like(self.minimum)


def _row_property(name: str) -> property:
    """A SlidingThreshold attribute that is its row of the bank's array `name`."""

    def get(self: SlidingThreshold) -> FloatArray:
        row: FloatArray = getattr(self.bank, name)[self.row]
        return row

    def set_(self: SlidingThreshold, value: npt.ArrayLike) -> None:
        getattr(self.bank, name)[self.row] = value

    return property(get, set_)


class SlidingThreshold(_Adaptive):
    """One channel's eq. 30 threshold: row `row` of a `ThresholdBank` (its own if none).

    `minimum`, `env`, `integral` and `err_prev` read and write that row, so a channel's
    minimum can be set (calibration does) whether it adapts alone or in a bank.
    """

    minimum = _row_property("minimum")
    env = _row_property("env")
    integral = _row_property("integral")
    err_prev = _row_property("err_prev")

    def __init__(
        self,
        minimum: FloatArray,
        dt: float,
        shape: ThresholdShape,
        *,
        bank: ThresholdBank | None = None,
        row: int = 0,
    ) -> None:
        self.bank = bank if bank is not None else ThresholdBank([minimum], dt, shape)
        self.row = row
        self.minimum = np.asarray(minimum, dtype=float)
        self.dt = dt
        self.shape = shape


@dataclass(frozen=True)
class DiagnosisConfig:
    observer: str
    dt: float
    torque_threshold: FloatArray  # minimum of the torque channel [N*m]
    position_threshold: FloatArray  # minimum of O_u's output error [m, rad]
    sensor_threshold: FloatArray  # minimum of O_tau's output error [m, rad]
    fault_threshold: FloatArray  # minimum of |fault estimate| of O_u and O_tau [N*m]
    gains: ObserverGains
    shape: ThresholdShape = field(default_factory=ThresholdShape)
    settle_s: float = 0.006  # wait this long after detection for more flags
    release_s: float = 0.200  # unidentified detections clear after this long quiet
    torque_filter_steps: int = 3  # moving average of the torque channel
    rewind_steps: int = 100  # history kept to restart O_tau from before a detection
    baseline_s: float = 1.0  # time constant of the healthy fault-estimate baseline
    coupling_s: float = 0.3  # observer-only flags this soon after a torque-side event elsewhere
    # ... unless both observers' output errors leap from quiet to this many thresholds in
    # one step: coupled motion builds up over steps, an encoder's jump does not.
    jump_factor: float = 5.0
    # O_tau's thresholds widen with recent jumps of the torque it is driven by, by this many
    # times the model's own response to them (input_gain): the identified model's torque
    # sensitivity is uncertain, and a torque step must not read as a sensor fault.
    input_uncertainty: float = 5.0
    input_memory_s: float = 0.15  # how long a torque jump keeps O_tau's thresholds wide


@dataclass
class JointVerdict:
    level: int = OK
    seen: int = 0
    detected_ns: int | None = None
    identified_ns: int | None = None
    identified_as: str = ""
    sensor_channel: str = ""
    quiet_since_ns: int | None = None

    def copy(self) -> JointVerdict:
        """A copy (what `dataclasses.replace(self)` gives, several times faster)."""
        return JointVerdict(
            self.level,
            self.seen,
            self.detected_ns,
            self.identified_ns,
            self.identified_as,
            self.sensor_channel,
            self.quiet_since_ns,
        )

    @property
    def message(self) -> str:
        if self.level == ERROR:
            what = self.identified_as.replace("_", " and ")
            where = f" ({self.sensor_channel.replace('_', ' ')})" if self.sensor_channel else ""
            return f"{what} fault{where} identified"
        if self.level == WARN:
            return "fault detected, not yet identified"
        return "no fault"


@dataclass
class DiagnosisStep:
    """Everything the node publishes for one stamp; arrays (4,)."""

    t_ns: int
    residual_position: FloatArray
    residual_sensor: FloatArray
    residual_torque: FloatArray
    threshold_position: FloatArray
    threshold_sensor: FloatArray
    threshold_torque: FloatArray
    threshold_fault: FloatArray
    position: FloatArray
    velocity: FloatArray
    actuator_fault: FloatArray
    sensor_fault_estimate: FloatArray  # O_tau's fault estimate (torque-sensor-driven)
    encoder_fault: FloatArray
    torque_sensor_fault: FloatArray
    flags: npt.NDArray[np.int64]
    verdicts: list[JointVerdict]
    changed: bool


def make_observer(
    kind: str,
    model: StateSpaceModel | None,
    gains: ObserverGains,
    dt: float,
    nominal: PlantParams | None,
    corrector: OutputCorrector | None,
    residual_scale: FloatArray,
    *,
    driven_by: str = "command",
    plugin_params: Any = None,
) -> ModelObserver | MomentumObserver | PluginObserver:
    """The observer `kind`: a built-in (`observers.OBSERVERS`) or an installed plug-in
    (`plugins.observer_plugin`, built with `plugin_params`, its checked parameters)."""
    if kind not in OBSERVERS:
        plugin = observer_plugin(kind)
        if plugin_params is None:
            plugin_params = plugin.parameters({})  # its defaults (None without Params)
        context = ObserverContext(
            dt, nominal, model, corrector, gains, np.asarray(residual_scale, float), driven_by
        )
        return PluginObserver(plugin, context, plugin_params)
    if kind == "gmo":
        if nominal is None:
            raise ValueError("the momentum observer needs the nominal plant parameters")
        return MomentumObserver(nominal, dt)
    if model is None:
        raise ValueError(f"observer '{kind}' needs an identified model")
    return ModelObserver(kind, model, gains, dt, corrector=corrector, residual_scale=residual_scale)


class DiagnosisCore:
    """The residual bank, thresholds and decision logic; see the module docstring."""

    def __init__(
        self,
        config: DiagnosisConfig,
        model: StateSpaceModel | None,
        *,
        nominal: PlantParams | None = None,
        corrector: OutputCorrector | None = None,
        observer_params: Any = None,
    ) -> None:
        """`observer_params`: a plug-in observer's parameter struct (`plugins`)."""
        self.config = config
        scale = np.asarray(config.position_threshold, float)
        self.obs_u = make_observer(
            config.observer,
            model,
            config.gains,
            config.dt,
            nominal,
            corrector,
            scale,
            plugin_params=observer_params,
        )
        self.obs_tau = make_observer(
            config.observer,
            model,
            config.gains,
            config.dt,
            nominal,
            corrector,
            np.asarray(config.sensor_threshold, float),
            driven_by="torque_sensor",
            plugin_params=observer_params,
        )
        # The four channels' thresholds (rows: torque, position, sensor, fault), adapted
        # together; th_* are the rows.
        minimums = [
            config.torque_threshold,
            config.position_threshold,
            config.sensor_threshold,
            config.fault_threshold,
        ]
        self.thresholds = ThresholdBank(minimums, config.dt, config.shape)
        self.th_torque, self.th_position, self.th_sensor, self.th_fault = (
            SlidingThreshold(m, config.dt, config.shape, bank=self.thresholds, row=i)
            for i, m in enumerate(minimums)
        )
        self._together = (
            isinstance(self.obs_u, ModelObserver)
            and isinstance(self.obs_tau, ModelObserver)
            and self.obs_u.steps_with(self.obs_tau)
        )
        self.verdicts = [JointVerdict() for _ in JOINT_NAMES]
        # The torque channel's moving average: the last torque_filter_steps values of
        # tau_sensor - u, a ring of rows, and [rows held, next row].
        self.torque_window = np.zeros((max(1, config.torque_filter_steps), N_JOINTS))
        self.torque_window_state = np.zeros(2, dtype=np.int64)
        # (stamp, O_tau state, O_tau fault, torque sensor, reading, O_u fault) per step.
        self.history: deque[
            tuple[int, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
        ] = deque(maxlen=config.rewind_steps)
        self.started = False
        self.torque_sensor_fault = np.zeros(N_JOINTS)
        # What the fault estimates read while healthy: the identified model's error at the
        # current operating point (a linear model of a nonlinear plant), followed slowly
        # and frozen on a joint from its detection on. Faults are judged as the change
        # from it, so a model offset is neither an alarm nor part of the estimate.
        self.baseline = np.zeros((2, N_JOINTS))  # rows: O_u, O_tau
        self.baseline_steps = 0
        # The momentum observer's residual is already a torque: its threshold widens by
        # the torque jump itself.
        gain = getattr(model, "input_gain", None)
        self.input_gain = np.abs(gain()) if callable(gain) else np.ones(N_JOINTS)
        self.input_gain = np.ascontiguousarray(self.input_gain, dtype=np.float64)
        self.torque_jump = np.zeros(N_JOINTS)
        self._jump_decay = float(np.exp(-config.dt / config.input_memory_s))  # per step
        # the last step's torque sensor reading and raw torque channel (once stepped)
        self.has_previous = False
        self.tau_prev = np.zeros(N_JOINTS)
        self.raw_torque_prev = np.zeros(N_JOINTS)
        self.torque_event_ns = np.full(N_JOINTS, -(2**62), dtype=np.int64)
        self.torque_flag_prev = np.zeros(N_JOINTS, dtype=bool)
        self.flags_prev = np.zeros(N_JOINTS, dtype=np.int64)
        self.reading_jump = np.zeros(N_JOINTS, dtype=bool)
        # what follows from the verdicts, kept up to date by the decision
        # (`_verdicts_changed`)
        self.frozen = np.zeros(N_JOINTS, dtype=bool)
        self.encoder_out = np.zeros(N_JOINTS, dtype=bool)
        self._any_error = False
        self._snapshot: list[JointVerdict] | None = None
        self._no_offset = np.zeros(N_JOINTS)  # the momentum observer's (none)
        # One step of a copy: the kernels load from numba's cache here (the first call in
        # a process also starts LLVM, ~1 s on a busy machine), not at a node's first
        # measurement.
        copy.deepcopy(self).step(0, *np.zeros((4, N_JOINTS)))

    @property
    def baseline_u(self) -> FloatArray:
        """O_u's healthy fault-estimate baseline (4,)."""
        row: FloatArray = self.baseline[0]
        return row

    @property
    def baseline_tau(self) -> FloatArray:
        """O_tau's healthy fault-estimate baseline (4,)."""
        row: FloatArray = self.baseline[1]
        return row

    def start(self, y: FloatArray, v: FloatArray, u: FloatArray) -> None:
        self.obs_u.start(y, v, u)
        self.obs_tau.start(y, v, u)
        self.started = True

    def step(
        self, t_ns: int, y: FloatArray, v: FloatArray, tau_sensor: FloatArray, u_prev: FloatArray
    ) -> DiagnosisStep:
        """Measurement (y, v, tau_sensor) stamped t_ns; u_prev: the command that led to it.

        The arithmetic is compiled (`kernels`: `torque_inputs` before the observers,
        `channels` after them, `after_decision` after the decision); the decision and
        the bookkeeping of verdicts are Python.
        """
        cfg = self.config
        y = np.ascontiguousarray(y, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        tau_sensor = np.array(tau_sensor, dtype=np.float64)  # a copy: the history keeps it
        u_prev = np.ascontiguousarray(u_prev, dtype=np.float64)
        if not self.started:
            self.start(y, v, u_prev)
        obs_u, obs_tau = self.obs_u, self.obs_tau
        model_tau = isinstance(obs_tau, ModelObserver)
        bank = self.thresholds
        # Every threshold of this step (they adapt after the decision), the filtered
        # torque channel and the T-S rules' torque inputs: the part of the torque channel
        # that the fault estimates do not explain yet (r_tau = actuator fault +
        # torque-sensor error; O_u estimates the first, O_tau minus the second), and all of
        # it. A joint whose encoder fault is identified: O_u tracks on the corrected
        # reading (y_u), so its actuator-fault estimate does not take the encoder's error
        # for a torque.
        thresholds = np.empty((4, N_JOINTS))
        inputs = np.empty((4, N_JOINTS))
        rows = np.empty((4, N_JOINTS))
        magnitude = np.empty((4, N_JOINTS))
        flags: npt.NDArray[np.int64] = np.empty(N_JOINTS, dtype=np.int64)
        torque_flag = np.empty(N_JOINTS, dtype=bool)
        reading_jump = np.empty(N_JOINTS, dtype=bool)
        if model_tau:
            assert isinstance(obs_tau, ModelObserver)
            # obs_tau.x and the faults are replaced, never written, by a step, and
            # _on_identified copies them before it writes: kept as they are
            self.history.append((t_ns, obs_tau.x, obs_tau.fault, tau_sensor, y, obs_u.fault))
        # After the observers: both fault estimates as changes from their baselines, O_tau's
        # thresholds widened by the recent torque-sensor jumps (input_uncertainty over
        # input_memory_s), the channels' magnitudes (what the thresholds adapt on), the
        # flags, torque-side events and reading jumps.
        channel_state = (
            t_ns,
            self.has_previous,
            self.tau_prev,
            self.raw_torque_prev,
            self.torque_jump,
            self._jump_decay,
            self.input_gain,
            float(cfg.input_uncertainty),
            float(cfg.jump_factor),
            self.torque_flag_prev,
            self.torque_event_ns,
            self.flags_prev,
        )
        channel_out = (rows, magnitude, flags, torque_flag, reading_jump)
        if self._together:  # the two model observers of one model: all in one call
            assert isinstance(obs_u, ModelObserver)
            assert isinstance(obs_tau, ModelObserver)
            x_u, rows_u = np.empty_like(obs_u.x), np.empty((5, N_JOINTS))
            x_tau, rows_tau = np.empty_like(obs_tau.x), np.empty((5, N_JOINTS))
            args: tuple[Any, ...] = (
                self.torque_window,
                self.torque_window_state,
                tau_sensor,
                u_prev,
                bank.minimum,
                bank.env,
                float(bank.shape.gain),
                self.baseline,
                self.encoder_out,
                y,
                *obs_u._kernel_args,
                *obs_u.kernel_state(),
                *obs_tau.kernel_state(),
                *channel_state,
                thresholds,
                inputs,
                x_u,
                rows_u,
                x_tau,
                rows_tau,
                *channel_out,
            )
            bank_front(*args)
            out_u, out_tau = obs_u.advance(x_u, rows_u), obs_tau.advance(x_tau, rows_tau)
        else:
            torque_inputs(
                self.torque_window,
                self.torque_window_state,
                tau_sensor,
                u_prev,
                bank.minimum,
                bank.env,
                float(bank.shape.gain),
                obs_u.fault,
                obs_tau.fault,
                self.baseline,
                self.encoder_out,
                y,
                obs_tau.sensor_offset if model_tau else self._no_offset,  # type: ignore[union-attr]
                thresholds,
                inputs,
            )
            _, torque_z, torque_raw_z, y_u = inputs
            out_u = obs_u.step(y_u, v, u_prev, torque_z, torque_raw_z)
            out_tau = obs_tau.step(y, v, tau_sensor, torque_z, torque_raw_z)
            channels(
                channel_state[0],
                tau_sensor,
                u_prev,
                inputs[0],
                np.ascontiguousarray(out_u.residual, dtype=np.float64),
                np.ascontiguousarray(out_tau.residual, dtype=np.float64),
                np.ascontiguousarray(out_u.fault, dtype=np.float64),
                np.ascontiguousarray(out_tau.fault, dtype=np.float64),
                self.baseline,
                thresholds,
                *channel_state[1:],
                *channel_out,
            )
        r_torque = inputs[0]
        th_torque, th_position, _, th_fault = thresholds
        self.has_previous = True
        self.reading_jump = reading_jump
        faults = rows[:2]
        fault_u, fault_tau, th_sensor, th_fault_tau = rows
        changed = self._decide(t_ns, flags)

        # After the decision: the thresholds adapt and the fault baselines follow, both
        # frozen on the joints with a verdict; then the T-S fuzzy RFLO's fault estimate
        # (eq. 27: the robust estimate plus the fuzzy term). One rule says "the torque
        # sensor agrees with the encoder" (O_tau is consistent: its residual and fault
        # estimate are near zero), and then the torque channel, a direct measurement of
        # applied minus commanded torque, is the fault; otherwise the position-based
        # estimate of O_u stands. Detection and identification use O_u's own estimate, so
        # the bank's evidence stays independent. On a joint whose encoder fault is
        # identified, O_tau runs on the model alone and its consistency says nothing; the
        # identification found the torque sensor healthy there, so the torque channel is
        # the estimate. (Fed back by the OFLC, O_u's position-based estimate lags the loop
        # by its own dynamics and, at the size of the corrective torques, cancels them
        # into a slow limit cycle.)
        frozen = self.frozen
        # Baseline: a first-order filter (time constant baseline_s), an average while the
        # run is younger than that, frozen on detected joints.
        self.baseline_steps += 1
        a = 1.0 / min(self.baseline_steps, max(1.0, cfg.baseline_s / cfg.dt))
        sh = bank.shape
        actuator_fault = np.empty(N_JOINTS)
        after_decision(
            frozen,
            bank.minimum,
            bank.env,
            bank.integral,
            bank.err_prev,
            magnitude,
            float(bank.dt),
            float(sh.slew),
            float(sh.lam),
            (sh.lam / 2.0) ** 2,
            float(sh.cap),
            self.baseline,
            a,
            faults,
            cfg.observer == "ts_rflo",
            np.ascontiguousarray(out_tau.residual, dtype=np.float64),
            r_torque,
            th_sensor,
            th_fault_tau,
            float(cfg.gains.ts_sharpness),
            self.encoder_out,
            actuator_fault,
        )
        encoder_fault, position = self._sensor_estimates(y, out_u, fault_u, r_torque)
        return DiagnosisStep(
            t_ns=t_ns,
            residual_position=out_u.residual,
            residual_sensor=out_tau.residual,
            residual_torque=r_torque,
            threshold_position=th_position,
            threshold_sensor=th_sensor,
            threshold_torque=th_torque,
            threshold_fault=th_fault,
            position=position,
            velocity=out_u.velocity,
            actuator_fault=actuator_fault,
            sensor_fault_estimate=fault_tau,
            encoder_fault=encoder_fault,
            torque_sensor_fault=self.torque_sensor_fault.copy(),
            flags=flags,
            verdicts=self._verdict_snapshot(),
            changed=changed,
        )

    def _decide(self, t_ns: int, flags: npt.NDArray[np.int64]) -> bool:
        cfg = self.config
        changed = False
        joint_flags = flags.tolist()
        if not any(joint_flags) and all(vd.level == OK for vd in self.verdicts):
            return False  # all quiet: nothing can change (the loop below would find so)
        verdicts = self.verdicts
        if all(
            vd.level != WARN and (f == 0 or vd.level == ERROR)
            for vd, f in zip(verdicts, joint_flags, strict=True)
        ):
            # Latched: the flags are on identified joints only and no joint is undecided,
            # so the loop below would only add them to those joints' `seen` (what follows
            # from the verdicts stays as it is). The common case of a faulty run, which
            # flags on its identified joint for the rest of the run.
            for vd, f in zip(verdicts, joint_flags, strict=True):
                if f & ~vd.seen:
                    vd.seen |= f
                    self._snapshot = None
            return False
        # Joints with a torque-side flag first, so that their coupling into the others is
        # known when those are judged in the same step.
        order = sorted(range(N_JOINTS), key=lambda i: not joint_flags[i] & FLAG_TORQUE)
        for j in order:
            vd = self.verdicts[j]
            f = joint_flags[j]
            before = (vd.level, vd.identified_as)
            if vd.level == OK and f and not self._coupled(j, f, t_ns):
                vd.level, vd.seen, vd.detected_ns = WARN, f, t_ns
                vd.quiet_since_ns = None
            elif vd.level != OK:
                vd.seen |= f
            if vd.level == WARN:
                pattern = PATTERNS.get(vd.seen)
                assert vd.detected_ns is not None
                settled = (t_ns - vd.detected_ns) >= cfg.settle_s * 1e9 - 1
                if pattern is not None and (settled or vd.seen == 7):
                    vd.level, vd.identified_ns = ERROR, t_ns
                    vd.identified_as, vd.sensor_channel = pattern
                    self._on_identified(j, vd)
                elif f == 0:
                    if vd.quiet_since_ns is None:
                        vd.quiet_since_ns = t_ns
                    elif t_ns - vd.quiet_since_ns >= cfg.release_s * 1e9:
                        self.verdicts[j] = vd = JointVerdict()
                else:
                    vd.quiet_since_ns = None
            changed |= before != (vd.level, vd.identified_as)
        self._verdicts_changed()
        return changed

    def _verdicts_changed(self) -> None:
        """What follows from the verdicts, after the decision touched them: the joints
        frozen (any verdict), those with an identified encoder fault, whether any fault is
        identified, and a new snapshot for the steps."""
        self.frozen = np.array([vd.level != OK for vd in self.verdicts])
        self.encoder_out = self._encoder_identified()
        self._any_error = any(vd.level == ERROR for vd in self.verdicts)
        self._snapshot = None

    def _verdict_snapshot(self) -> list[JointVerdict]:
        """Copies of the verdicts for a step, shared by the steps that follow until the
        decision touches them again (a step's verdicts are read, never modified)."""
        if self._snapshot is None:
            self._snapshot = [vd.copy() for vd in self.verdicts]
        return self._snapshot

    def _coupled(self, j: int, flags: int, t_ns: int) -> bool:
        """Observer-only flags on joint j shortly after a torque-side event on another joint
        (its torque channel rose or fell: a fault appearing or going) are that event's
        dynamic coupling (inertia, cables), not a fault of joint j: the torque channel is
        per motor and has no coupling, so a torque-side fault of j itself would raise it."""
        if flags & FLAG_TORQUE or self.reading_jump[j]:
            return False
        window = self.config.coupling_s * 1e9
        others = [i for i in range(N_JOINTS) if i != j]
        return any(0 <= t_ns - int(self.torque_event_ns[i]) <= window for i in others)

    def _encoder_identified(self) -> npt.NDArray[np.bool_]:
        return np.array(
            [vd.level == ERROR and vd.sensor_channel == "encoder" for vd in self.verdicts]
        )

    def _on_identified(self, j: int, vd: JointVerdict) -> None:
        """An encoder fault: restart O_tau on that joint from before the detection and run
        it on the model alone, so the encoder's error shows as y - yhat."""
        if vd.sensor_channel != "encoder" or not isinstance(self.obs_tau, ModelObserver):
            return
        obs = self.obs_tau
        history = list(self.history)
        start = max(
            (
                i
                for i, h in enumerate(history)
                if vd.detected_ns is not None and h[0] <= vd.detected_ns
            ),
            default=None,
        )
        if start is None:
            return
        # Back to the state and fault estimate from before the encoder went wrong, forward
        # on the model alone (driven by the torque sensor) to now. The reading's offset
        # from that prediction at the detection step is the encoder fault, removed from
        # then on: later steps answer the controller's reaction to the faulty reading,
        # and the identified model's torque gain (0.3-0.5 of the physical one, see
        # model.yaml) under-predicts that motion, which would bias a mean over them.
        # (the history holds the observers' arrays themselves: copies are written)
        obs.x, obs.fault = obs.x.copy(), obs.fault.copy()
        x_j = history[start][1][j].copy()
        fault = obs.fault.copy()
        fault[j] = history[start][2][j]
        offsets = []
        for _t, _x, _f, tau, y, _fu in history[start:]:
            x_all = obs.x.copy()
            x_all[j] = x_j
            x_j = obs._propagate(x_all, tau, fault)[j]
            offsets.append(y[j] - (obs.model.C[j] @ x_j + obs.model.c0[j]))
        obs.x[j] = x_j
        obs.fault[j] = fault[j]
        if isinstance(self.obs_u, ModelObserver):
            # O_u restarts from the same state and its own fault estimate from before the
            # detection: it tracks on the corrected reading from now on.
            self.obs_u.x, self.obs_u.fault = self.obs_u.x.copy(), self.obs_u.fault.copy()
            self.obs_u.x[j] = x_j
            self.obs_u.fault[j] = history[start][5][j]
        obs.sensor_offset[j] = float(offsets[0])
        obs.sensor_hold[j] = True

    def _sensor_estimates(
        self,
        y: FloatArray,
        out_u: ObserverOutput,
        fault_u: FloatArray,
        r_torque: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        encoder_fault = np.zeros(N_JOINTS)
        if not self._any_error:
            return encoder_fault, out_u.position  # (the output's own copy)
        position = out_u.position.copy()
        for j, vd in enumerate(self.verdicts):
            if vd.level != ERROR:
                continue
            if vd.sensor_channel == "encoder" and isinstance(self.obs_tau, ModelObserver):
                encoder_fault[j] = self.obs_tau.sensor_offset[j]
                position[j] = y[j] - encoder_fault[j]
            elif vd.sensor_channel == "torque_sensor":
                self.torque_sensor_fault[j] = r_torque[j] - fault_u[j]
        return encoder_fault, position
