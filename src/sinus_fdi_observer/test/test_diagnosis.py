"""Observers, thresholds, detection and identification on a plant whose model is exact.

The synthetic plant is four decoupled damped masses with springs, discretised exactly
(zero-order hold) into ARX(2, 2) and run through the same difference equation, so every
residual is the fault's doing (plus the noise the tests add).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from sinus_fdi_observer.diagnosis import (
    ERROR,
    OK,
    WARN,
    DiagnosisConfig,
    DiagnosisCore,
    SlidingThreshold,
    ThresholdShape,
)
from sinus_fdi_observer.model import ArxParams, StateSpaceModel
from sinus_fdi_observer.observers import ModelObserver, MomentumObserver, ObserverGains
from sinus_fdi_observer.pipeline import Measurement, StepPairer
from sinus_robot_sim.dynamics import (
    SlavePlant,
    force_coefficients,
    gravity_elastic,
    load_plant_params,
)
from sinus_robot_sim.slave import default_plant_file

DT = 0.002
# Joint acceleration per N*m of motor torque, of the order of the slave's (config/plant.yaml)
GAIN = np.array([1.4e3, 1.0e6, 1.0e6, 1.4e6])
STIFF = np.array([0.0, 50.0, 400.0, 200.0])  # 1/s^2
DAMP = np.array([30.0, 20.0, 40.0, 40.0])  # 1/s
ENCODER_STD = np.array([2e-6, 2e-5, 2e-5, 2e-5])
TORQUE_STD = np.array([1e-4, 1e-5, 1e-5, 1e-5])


def synthetic_arx() -> ArxParams:
    a = np.zeros((4, 2))
    b = np.zeros((4, 4, 2))
    for j in range(4):
        num, den, _ = cont2discrete(([GAIN[j]], [1.0, DAMP[j], STIFF[j]]), DT, method="zoh")
        num = np.ravel(num)[-2:]
        a[j] = -den[1:]
        b[j, j] = num
    return ArxParams(a=a, b=b, c=np.zeros(4))


MODEL = StateSpaceModel(synthetic_arx())


class Plant:
    """The same ARX difference equation as the model: the model is exact."""

    def __init__(self, y0: np.ndarray) -> None:
        p = synthetic_arx()
        self.a, self.b = p.a, p.b
        self.y = [y0.copy(), y0.copy()]
        self.u = [np.zeros(4), np.zeros(4)]

    def step(self, u: np.ndarray) -> np.ndarray:
        y_next = (
            self.a[:, 0] * self.y[-1]
            + self.a[:, 1] * self.y[-2]
            + np.einsum("jm,m->j", self.b[:, :, 0], u)
            + np.einsum("jm,m->j", self.b[:, :, 1], self.u[-1])
        )
        self.y = [self.y[-1], y_next]
        self.u = [self.u[-1], u.copy()]
        return y_next


def gains(**kw: object) -> ObserverGains:
    base = {
        "encoder_std": ENCODER_STD,
        "model_std": 0.01 * ENCODER_STD,
        "fault_rate": np.array([0.05, 5e-3, 5e-3, 5e-3]),
    }
    base.update(kw)
    return ObserverGains(**base)  # type: ignore[arg-type]


def config(observer: str = "flo") -> DiagnosisConfig:
    return DiagnosisConfig(
        observer=observer,
        dt=DT,
        torque_threshold=8 * TORQUE_STD,
        position_threshold=8 * ENCODER_STD * 3,
        sensor_threshold=8 * ENCODER_STD * 3,
        fault_threshold=np.array([2e-3, 5e-5, 5e-5, 5e-5]),
        gains=gains(),
    )


def command(k: int) -> np.ndarray:
    t = k * DT
    return np.array([2e-3, 1e-5, 2e-5, 1e-5]) * np.sin(
        2 * np.pi * np.array([1.0, 1.3, 0.7, 2.1]) * t
    )


def simulate(
    steps: int,
    *,
    actuator: tuple[int, float] | None = None,
    encoder: tuple[int, float] | None = None,
    torque: tuple[int, float] | None = None,
    onset: int = 200,
    noise: bool = True,
    seed: int = 0,
    encoder_onset: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(y, v, tau_sensor, u_prev, true_actuator_fault), each (steps, 4)."""
    rng = np.random.default_rng(seed)
    plant = Plant(np.zeros(4))
    ys, vs, taus, us, faults = [], [], [], [], []
    y_prev = np.zeros(4)
    u_prev = np.zeros(4)
    for k in range(steps):
        f = np.zeros(4)
        if actuator and k >= onset:
            f[actuator[0]] = actuator[1]
        y = plant.step(u_prev + f)
        y_meas = y + (rng.standard_normal(4) * ENCODER_STD if noise else 0.0)
        tau = u_prev + f + (rng.standard_normal(4) * TORQUE_STD if noise else 0.0)
        if encoder and k >= (onset if encoder_onset is None else encoder_onset):
            y_meas[encoder[0]] += encoder[1]
        if torque and k >= onset:
            tau[torque[0]] += torque[1]
        ys.append(y_meas)
        vs.append((y - y_prev) / DT)
        taus.append(tau)
        us.append(u_prev.copy())
        faults.append(f)
        y_prev = y
        u_prev = command(k)
    return tuple(np.array(a) for a in (ys, vs, taus, us, faults))  # type: ignore[return-value]


def run_core(core: DiagnosisCore, data: tuple[np.ndarray, ...]) -> list:
    y, v, tau, u, _ = data
    return [core.step(k * 2_000_000, y[k], v[k], tau[k], u[k]) for k in range(len(y))]


@pytest.mark.parametrize("kind", ["flo", "rflo", "ts_rflo"])
def test_healthy_noise_free_residuals_vanish(kind: str) -> None:
    obs = ModelObserver(kind, MODEL, gains(), DT)
    y, v, _tau, u, _ = simulate(600, noise=False)
    obs.reset(y[0], u[0])
    worst_e, worst_f = 0.0, 0.0
    for k in range(1, 600):
        out = obs.step(y[k], v[k], u[k], np.zeros(4))
        worst_e = max(worst_e, float(np.max(np.abs(out.residual))))
        worst_f = max(worst_f, float(np.max(np.abs(out.fault))))
    assert worst_e < 1e-9
    assert worst_f < 1e-6


@pytest.mark.parametrize("kind", ["flo", "rflo", "ts_rflo"])
def test_fault_estimate_converges_to_an_actuator_bias(kind: str) -> None:
    obs = ModelObserver(kind, MODEL, gains(), DT)
    y, v, tau, u, _truth = simulate(1500, actuator=(2, 2e-4), noise=False)
    obs.reset(y[0], u[0])
    est = []
    for k in range(1, 1500):
        raw_z = np.abs(tau[k] - u[k]) / (8 * TORQUE_STD)
        torque_z = np.abs(tau[k] - u[k] - obs.fault) / (8 * TORQUE_STD)
        est.append(obs.step(y[k], v[k], u[k], torque_z, raw_z).fault)
    est = np.array(est)
    assert est[-1, 2] == pytest.approx(2e-4, rel=0.02)
    assert np.all(np.abs(est[-1, [0, 1, 3]]) < 1e-6)


def test_ts_rflo_tracks_an_actuator_fault_faster_than_flo_at_the_same_base_gain() -> None:
    """The T-S rules let the base fault gain stay low (quiet when healthy) and still follow
    an abrupt actuator fault quickly: the torque channel says the fault is there."""
    data = simulate(1200, actuator=(2, 2e-4), onset=400, noise=True)
    y, v, tau, u, _truth = data
    slow = gains(fault_rate=np.array([5e-4, 5e-6, 5e-6, 5e-6]))
    settle, healthy_std = {}, {}
    for kind in ("flo", "ts_rflo"):
        obs = ModelObserver(kind, MODEL, slow, DT)
        obs.reset(y[0], u[0])
        est = []
        for k in range(1, len(y)):
            raw_z = np.abs(tau[k] - u[k]) / (8 * TORQUE_STD)
            torque_z = np.abs(tau[k] - u[k] - obs.fault) / (8 * TORQUE_STD)
            est.append(obs.step(y[k], v[k], u[k], torque_z, raw_z).fault[2])
        est = np.array(est)
        after = np.abs(est[399:] - 2e-4) < 0.1 * 2e-4
        settle[kind] = int(np.argmax(after))
        healthy_std[kind] = float(np.std(est[100:399]))
    assert settle["ts_rflo"] * 3 < settle["flo"]
    # and stays about as quiet while healthy (both far below the fault's size)
    assert healthy_std["ts_rflo"] < 2.0 * healthy_std["flo"]
    assert healthy_std["ts_rflo"] < 1e-3 * 2e-4


@pytest.mark.parametrize(
    ("fault", "expected", "channel"),
    [
        ({"actuator": (2, 2e-4)}, "actuator", ""),
        ({"encoder": (1, 0.01)}, "sensor", "encoder"),
        ({"torque": (0, 6e-3)}, "sensor", "torque_sensor"),
        ({"actuator": (3, 2e-4), "encoder": (3, 0.01)}, "actuator_sensor", "encoder"),
    ],
)
@pytest.mark.parametrize("observer", ["flo", "rflo", "ts_rflo"])
def test_faults_are_detected_and_identified_on_their_joint(
    observer: str, fault: dict, expected: str, channel: str
) -> None:
    joint = next(iter(fault.values()))[0]
    core = DiagnosisCore(config(observer), MODEL)
    steps = run_core(core, simulate(800, onset=300, **fault))
    before = [s for s in steps if s.t_ns < 300 * 2_000_000]
    assert all(vd.level == OK for s in before for vd in s.verdicts)
    final = steps[-1].verdicts
    assert final[joint].level == ERROR
    assert final[joint].identified_as == expected
    assert final[joint].sensor_channel == channel
    assert final[joint].detected_ns is not None
    assert 300 * 2_000_000 <= final[joint].detected_ns <= 320 * 2_000_000
    assert all(final[j].level == OK for j in range(4) if j != joint)


def test_healthy_noisy_run_raises_no_alarm() -> None:
    for seed in range(3):
        core = DiagnosisCore(config("ts_rflo"), MODEL)
        steps = run_core(core, simulate(2000, seed=seed))
        assert all(vd.level == OK for s in steps for vd in s.verdicts)
        assert not any(s.changed for s in steps)


def test_encoder_fault_estimate_recovers_the_bias() -> None:
    core = DiagnosisCore(config("flo"), MODEL)
    data = simulate(900, onset=300, encoder=(2, 0.01))
    steps = run_core(core, data)
    assert steps[-1].verdicts[2].sensor_channel == "encoder"
    late = np.array([s.encoder_fault[2] for s in steps[-200:]])
    assert np.mean(late) == pytest.approx(0.01, rel=0.05)
    # The position estimate a controller would track is the true one, not the reading.
    true_position = data[0][-1, 2] - 0.01
    assert steps[-1].position[2] == pytest.approx(true_position, abs=1e-3)
    assert abs(data[0][-1, 2] - true_position) > 5e-3


def test_warn_comes_before_error_and_status_changes_are_flagged() -> None:
    core = DiagnosisCore(config("flo"), MODEL)
    steps = run_core(core, simulate(700, onset=300, actuator=(0, 6e-3)))
    levels = [s.verdicts[0].level for s in steps]
    first_warn = levels.index(WARN)
    first_error = levels.index(ERROR)
    assert first_warn < first_error
    assert steps[first_warn].changed and steps[first_error].changed
    assert steps[-1].verdicts[0].identified_ns == steps[first_error].t_ns


def test_sliding_threshold_rises_at_bounded_rate_and_freezes() -> None:
    th = SlidingThreshold(np.ones(4), DT, ThresholdShape(slew=2.0, lam=20.0, gain=0.5, cap=1.0))
    frozen = np.array([False, False, False, True])
    for _ in range(50):  # 0.1 s of a residual at 5x the minimum
        th.adapt(np.full(4, 5.0), frozen)
    # env rises at most slew * t = 0.2, so TH <= 1 * (1 + 0.5 * 0.2)
    assert np.all(th.value[:3] <= 1.1 + 1e-12)
    assert np.all(th.value[:3] > 1.0)
    assert th.value[3] == 1.0
    for _ in range(2000):
        th.adapt(np.full(4, 5.0), frozen)
    assert np.all(th.value[:3] <= 1.5 + 1e-12)  # capped at minimum * (1 + gain * cap)


def test_momentum_observer_estimates_an_actuator_bias_on_the_nominal_plant() -> None:
    nominal = load_plant_params(default_plant_file())
    plant = SlavePlant(nominal, np.array([0.01, 0.0, 1.0, 0.5]))
    gmo = MomentumObserver(nominal, DT, bandwidth_hz=20.0)
    q0 = plant.q.copy()
    hold = np.linalg.solve(force_coefficients(q0, nominal), gravity_elastic(q0, nominal))
    gmo.reset(plant.q, plant.qd)
    bias = np.array([0.0, 0.0, 0.0008, 0.0])
    estimates = []
    for k in range(600):
        u = hold + np.array([1e-3, 1e-5, 1e-5, 1e-5]) * np.sin(k * DT * 6.0)
        applied = u + (bias if k >= 200 else 0.0)
        plant.step(applied, DT)
        estimates.append(gmo.step(plant.q, plant.qd, u, np.zeros(4)).fault)
    est = np.array(estimates)
    assert np.all(np.abs(est[150:199]) < 5e-5)
    assert est[-1, 2] == pytest.approx(0.0008, rel=0.05)


def test_pairer_waits_for_the_command_that_led_to_a_state() -> None:
    pairer = StepPairer(wait=True)
    m0 = Measurement(0, np.zeros(4), np.zeros(4), np.full(4, 0.5))
    m1 = Measurement(2, np.ones(4), np.zeros(4), np.zeros(4))
    pairer.add_measurement(m0)
    first = list(pairer.ready())
    assert len(first) == 1 and np.all(first[0][1] == 0.5)  # torque sensor stands in
    pairer.add_measurement(m1)
    assert list(pairer.ready()) == []  # the command stamped 0 has not arrived
    pairer.add_command(0, np.full(4, 0.25))
    out = list(pairer.ready())
    assert len(out) == 1 and out[0][0] is m1 and np.all(out[0][1] == 0.25)


def test_pairer_goes_on_when_the_awaited_command_can_no_longer_come() -> None:
    """A node started late: its history of commands begins after the measurements'."""
    pairer = StepPairer(wait=True)
    for k in range(4):
        pairer.add_measurement(Measurement(2 * k, np.zeros(4), np.zeros(4), np.full(4, 0.5)))
    assert len(list(pairer.ready())) == 1  # stamp 0; stamp 2 awaits the command of 0
    pairer.add_command(4, np.full(4, 0.25))  # 0 and 2 will never come: 4 is newer
    out = list(pairer.ready())
    assert [m.t_ns for m, _ in out] == [2, 4, 6]
    assert np.all(out[0][1] == 0.5)  # no command before 0: the torque sensor stands in
    assert np.all(out[1][1] == 0.5)  # nor before 2
    assert np.all(out[2][1] == 0.25)  # 6 has its own again
    pairer.add_measurement(Measurement(8, np.zeros(4), np.zeros(4), np.zeros(4)))
    assert list(pairer.ready()) == []  # and waits for the command of 6 as before
    pairer.add_command(6, np.full(4, 0.75))
    out = list(pairer.ready())
    assert [m.t_ns for m, _ in out] == [8] and np.all(out[0][1] == 0.75)


def test_realtime_pairer_uses_the_latest_command() -> None:
    pairer = StepPairer(wait=False)
    pairer.add_measurement(Measurement(0, np.zeros(4), np.zeros(4), np.zeros(4)))
    list(pairer.ready())
    pairer.add_command(7, np.full(4, 0.1))
    pairer.add_measurement(Measurement(10, np.zeros(4), np.zeros(4), np.zeros(4)))
    out = list(pairer.ready())
    assert len(out) == 1 and np.all(out[0][1] == 0.1)


@pytest.mark.parametrize(
    ("encoder_onset", "bias", "flagged"),
    [(302, 0.0015, False), (302, 0.01, True), (700, 0.0015, True), (700, 0.01, True)],
)
def test_observer_flags_right_after_a_torque_side_fault_elsewhere_count_as_coupling(
    encoder_onset: int, bias: float, flagged: bool
) -> None:
    """The physical joints are coupled (inertia, cables), so a torque-side fault on one
    joint briefly disturbs the others' observers; those are not faults of their own.
    Except a jump of the reading: both observers' errors leaping from quiet to
    `jump_factor` (5) thresholds in one step is no coupled motion (0.01 here is ~20
    thresholds). The price left: a small encoder-only fault (0.0015, ~3 thresholds)
    within coupling_s of the first goes unseen."""
    core = DiagnosisCore(config("flo"), MODEL)
    data = simulate(
        1000, onset=300, actuator=(2, 2e-4), encoder=(3, bias), encoder_onset=encoder_onset
    )
    final = run_core(core, data)[-1].verdicts
    assert final[2].identified_as == "actuator"
    assert (final[3].level == ERROR) is flagged
    if flagged:
        assert final[3].sensor_channel == "encoder"


def test_encoder_estimate_is_taken_before_the_loop_reacts_to_the_faulty_reading() -> None:
    """A controller answers an encoder jump at once with a torque kick; the identified
    model under-predicts the plant's answer (here the plant's torque gain is twice the
    model's). The estimate comes from the detection step, before that answer."""
    core = DiagnosisCore(config("ts_rflo"), MODEL)
    plant = Plant(np.zeros(4))
    plant.b = 2.0 * plant.b
    rng = np.random.default_rng(3)
    u_prev = np.zeros(4)
    bias, onset = 0.01, 300
    steps = []
    for k in range(700):
        y = plant.step(u_prev)
        y_meas = y + rng.standard_normal(4) * ENCODER_STD
        if k >= onset:
            y_meas[2] += bias
        tau = u_prev + rng.standard_normal(4) * TORQUE_STD
        steps.append(core.step(k * 2_000_000, y_meas, np.zeros(4), tau, u_prev))
        u_prev = 0.5 * command(k)
        if onset <= k < onset + 10:  # the loop's reaction to the jump it sees
            u_prev[2] -= 2e-4
    final = steps[-1].verdicts[2]
    assert final.level == ERROR and final.sensor_channel == "encoder"
    assert steps[-1].encoder_fault[2] == pytest.approx(bias, rel=0.03)


def test_ts_actuator_estimate_on_an_identified_encoder_fault_is_the_torque_channel() -> None:
    """Actuator and encoder fault on one joint of a plant the model knows only roughly
    (torque gain 1.5x the model's): once the encoder fault is identified, the T-S
    estimate is the torque sensor's measure of the fault, not the position-based one
    (which reads 1.5x the fault here, the model's gain error)."""
    core = DiagnosisCore(config("ts_rflo"), MODEL)
    plant = Plant(np.zeros(4))
    plant.b = 1.5 * plant.b
    rng = np.random.default_rng(4)
    u_prev = np.zeros(4)
    fault, bias, onset = 2e-4, 0.01, 300
    steps = []
    for k in range(900):
        f = np.array([0.0, 0.0, 0.0, fault if k >= onset else 0.0])
        y = plant.step(u_prev + f)
        y_meas = y + rng.standard_normal(4) * ENCODER_STD
        if k >= onset:
            y_meas[3] += bias
        tau = u_prev + f + rng.standard_normal(4) * TORQUE_STD
        steps.append(core.step(k * 2_000_000, y_meas, np.zeros(4), tau, u_prev))
        u_prev = 0.5 * command(k)
    assert steps[-1].verdicts[3].identified_as == "actuator_sensor"
    late = np.array([s.actuator_fault[3] for s in steps[-200:]])
    assert np.mean(late) == pytest.approx(fault, rel=0.1)
    assert np.std(late) < 0.1 * fault


def test_a_latched_fault_does_not_hide_a_later_fault_on_another_joint() -> None:
    """Once joint 0's actuator fault is identified, its flags take the decision's
    latched path (they can only add to its `seen`); a later encoder fault on joint 2 is
    still detected and identified, and joint 0's verdict stays as it was given."""
    core = DiagnosisCore(config("flo"), MODEL)
    data = simulate(1100, onset=300, actuator=(0, 6e-3), encoder=(2, 0.01), encoder_onset=700)
    steps = run_core(core, data)
    first = next(s for s in steps if s.verdicts[0].level == ERROR)
    assert first.t_ns < 700 * 2_000_000
    final = steps[-1].verdicts
    assert (final[0].level, final[0].identified_as) == (ERROR, "actuator")
    assert final[0].identified_ns == first.verdicts[0].identified_ns
    assert final[2].level == ERROR and final[2].sensor_channel == "encoder"
    assert 700 * 2_000_000 <= final[2].detected_ns <= 720 * 2_000_000
    # latched steps flagging joint 0 only: each step's verdicts hold every flag seen so far
    latched = [
        (k, s)
        for k, s in enumerate(steps)
        if first.t_ns < s.t_ns < 700 * 2_000_000 and s.flags[0] and not s.flags[1:].any()
    ]
    assert len(latched) > 10
    for k, s in latched:
        assert s.verdicts[0].seen & int(s.flags[0]) == int(s.flags[0])
        assert not s.changed
        previous = steps[k - 1]
        if previous.verdicts[0].seen == s.verdicts[0].seen:
            assert previous.verdicts is s.verdicts  # nothing changed: one snapshot shared
