"""The fault-tolerant control laws (oflc.py) and the controller node's estimate handling.

The control-law tests are pure numpy; the closed loops run `sinus_robot_sim.dynamics`
in-process at 500 Hz on the nominal parameters perturbed by 15 % (seed 0), four RK4
substeps of 0.5 ms per step. The node tests at the end call the node's callbacks directly
with its publishers replaced by lists (no DDS traffic), in a ROS domain of their own.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ftc_harness import ControllerHarness, effort
from numpy.testing import assert_allclose, assert_array_equal

from sinus_common.conversions import joint_state
from sinus_fdi_observer.fuzzy import table4_system
from sinus_ftc_controller.flc import FeedbackLinearizationController
from sinus_ftc_controller.oflc import (
    ALPHA_RANGE,
    AdaptiveConfig,
    AdaptiveFuzzyOflc,
    ObserverBasedFlc,
    default_flc_config,
)
from sinus_robot_sim.dynamics import SlavePlant, load_plant_params, perturbed

PLANT_YAML = Path(__file__).resolve().parents[2] / "sinus_robot_sim" / "config" / "plant.yaml"
DT = 0.002
HOME = np.array([0.002, 0.0, 0.05, 0.9])  # the console's rest pose
ZERO = np.zeros(4)
DEFLECTION = 2


@pytest.fixture(scope="module")
def nominal():  # type: ignore[no-untyped-def]
    return load_plant_params(PLANT_YAML)


@pytest.fixture(scope="module")
def true_plant(nominal):  # type: ignore[no-untyped-def]
    return perturbed(nominal, np.random.default_rng(0), 0.15)


def states(n: int, seed: int = 7) -> Iterator[tuple[np.ndarray, ...]]:
    """Random but legal (q, qd, q_d, qd_d, qdd_d), some far enough off to saturate."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = HOME + rng.uniform(-1, 1, 4) * np.array([0.001, 0.2, 0.04, 0.1]) + [0.01, 0, 1, 0]
        qd = rng.normal(0, 1, 4) * np.array([0.005, 0.3, 0.3, 0.3])
        far = 10.0 ** rng.uniform(-1.0, 1.5)  # now and then an error that saturates
        q_d = q + far * rng.normal(0, 1, 4) * np.array([2e-4, 0.02, 0.05, 0.02])
        qd_d = qd + far * rng.normal(0, 1, 4) * np.array([0.002, 0.1, 0.2, 0.1])
        qdd_d = rng.normal(0, 1, 4) * np.array([0.01, 1.0, 1.0, 1.0])
        yield q, qd, q_d, qd_d, qdd_d


def simulate(  # type: ignore[no-untyped-def]
    law,
    true_params,
    *,
    steps: int,
    target=None,
    target_from: int = 0,
    bias=None,
    bias_from: int = 0,
    actuator_estimate=None,
    encoder_fault=None,
    **step_kwargs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop from rest at HOME: true positions (steps, 4) and scales (steps, 4).

    `bias` (4,) [N*m] is added to the command from step `bias_from` (an actuator fault);
    `actuator_estimate` True feeds the law that same bias as its estimate (an ideal
    estimator). `encoder_fault` (4,) is added to the measured position and given to the
    law as its estimate. The setpoint is HOME, and `target` from step `target_from`.
    """
    plant = SlavePlant(true_params, HOME, substeps=4)
    bias = ZERO if bias is None else np.asarray(bias)
    offset = ZERO if encoder_fault is None else np.asarray(encoder_fault)
    q_out = np.empty((steps, 4))
    scale_out = np.ones((steps, 4))
    for k in range(steps):
        q_d = HOME if target is None or k < target_from else np.asarray(target)
        b = bias if k >= bias_from else ZERO
        kwargs = dict(step_kwargs)
        if actuator_estimate:
            kwargs["actuator_fault"] = b
        if encoder_fault is not None:
            kwargs["encoder_fault"] = offset
        if isinstance(law, FeedbackLinearizationController):
            u = law.step(plant.q + offset, plant.qd, q_d, ZERO, ZERO, DT)
        else:
            u = law.step(plant.q + offset, plant.qd, q_d, ZERO, ZERO, DT, **kwargs)
        plant.step(u + b, DT)
        q_out[k] = plant.q
        if isinstance(law, AdaptiveFuzzyOflc):
            scale_out[k] = law.gain_scale
    return q_out, scale_out


# --- OFLC (eq. 34) ---------------------------------------------------------------------


def test_oflc_with_zero_estimates_is_the_flc_bit_for_bit(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    flc = FeedbackLinearizationController(cfg, nominal)
    oflc = ObserverBasedFlc(cfg, nominal)
    saturated_seen = np.zeros(4, dtype=bool)
    for i, (q, qd, q_d, qd_d, qdd_d) in enumerate(states(300)):
        expected = flc.step(q, qd, q_d, qd_d, qdd_d, DT)
        if i % 2:
            got = oflc.step(q, qd, q_d, qd_d, qdd_d, DT, actuator_fault=ZERO, encoder_fault=ZERO)
        else:
            got = oflc.step(q, qd, q_d, qd_d, qdd_d, DT)
        assert_array_equal(got, expected)
        assert_array_equal(oflc.saturated, flc.saturated)
        saturated_seen |= flc.saturated
    assert saturated_seen.any()  # the sequence did exercise the saturation path


def test_actuator_estimate_is_taken_off_the_command(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    flc = FeedbackLinearizationController(cfg, nominal)
    oflc = ObserverBasedFlc(cfg, nominal)
    limit = np.asarray(nominal.max_torque)
    f_hat = np.array([0.002, -0.001, 0.3 * limit[DEFLECTION], 0.0005])
    checked = clipped = 0
    for q, qd, q_d, qd_d, qdd_d in states(300, seed=11):
        wanted = flc.step(q, qd, q_d, qd_d, qdd_d, DT)
        u = oflc.step(q, qd, q_d, qd_d, qdd_d, DT, actuator_fault=f_hat)
        assert_array_equal(oflc.wanted, wanted)
        assert np.all(np.abs(u) <= limit)
        inside = np.abs(wanted - f_hat) <= limit
        # The faulty drive applies u + f: exactly what the FLC wanted, within saturation.
        assert_allclose((u + f_hat)[inside], wanted[inside], rtol=1e-12, atol=1e-15)
        assert_array_equal(u[~inside], np.sign(wanted - f_hat)[~inside] * limit[~inside])
        assert np.all(oflc.saturated[~inside])
        checked += int(inside.sum())
        clipped += int((~inside).sum())
    assert checked > 500 and clipped > 0


def test_encoder_estimate_corrects_the_tracked_position(nominal, true_plant) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    # One step: the OFLC on (q + s) with estimate s is the FLC on q.
    s_hat = np.array([1e-4, -0.01, 0.04, 0.02])
    flc = FeedbackLinearizationController(cfg, nominal)
    oflc = ObserverBasedFlc(cfg, nominal)
    for q, qd, q_d, qd_d, qdd_d in states(50, seed=3):
        assert_allclose(
            oflc.step(q + s_hat, qd, q_d, qd_d, qdd_d, DT, encoder_fault=s_hat),
            flc.step(q, qd, q_d, qd_d, qdd_d, DT),
            rtol=1e-12,
            atol=1e-18,
        )
    # Closed loop, a deflection encoder reading 0.04 rad high (the paper's sensor fault):
    # the FLC parks the true joint 0.04 rad low, the OFLC on the setpoint.
    bias = np.array([0.0, 0.0, 0.04, 0.0])
    q_flc, _ = simulate(
        FeedbackLinearizationController(cfg, nominal), true_plant, steps=300, encoder_fault=bias
    )
    q_oflc, _ = simulate(ObserverBasedFlc(cfg, nominal), true_plant, steps=300, encoder_fault=bias)
    err_flc = abs(q_flc[-50:, DEFLECTION] - HOME[DEFLECTION]).mean()
    err_oflc = abs(q_oflc[-50:, DEFLECTION] - HOME[DEFLECTION]).mean()
    # measured: FLC 0.042 rad (still settling onto the 0.04 offset), OFLC 2.6e-5 rad (the
    # healthy loop's own start-up transient: the same number without the fault)
    assert err_flc == pytest.approx(0.04, rel=0.1)
    assert err_oflc < 1e-4


def test_oflc_cancels_an_actuator_bias_the_flc_cannot(nominal, true_plant) -> None:  # type: ignore[no-untyped-def]
    """The paper's actuator condition: deflection bias +30 % of max_torque, from 0.3 s."""
    cfg = default_flc_config(nominal.max_torque)
    bias = np.zeros(4)
    bias[DEFLECTION] = 0.3 * nominal.max_torque[DEFLECTION]
    onset, steps = 150, 400
    common = {"steps": steps, "bias": bias, "bias_from": onset}
    runs = {
        "flc": simulate(FeedbackLinearizationController(cfg, nominal), true_plant, **common)[0],
        "oflc": simulate(
            ObserverBasedFlc(cfg, nominal), true_plant, actuator_estimate=True, **common
        )[0],
        "healthy": simulate(ObserverBasedFlc(cfg, nominal), true_plant, steps=steps)[0],
    }
    # right after the onset: the 0.4 s from 0.1 s after it
    window = slice(onset + 50, steps)
    err = {k: np.abs(q[window, DEFLECTION] - HOME[DEFLECTION]).mean() for k, q in runs.items()}
    # measured: FLC 0.31 rad (its integral's bound cannot hold 0.0012 N*m), OFLC 5.7e-5 rad,
    # the same as without the fault (what is left of the start-up transient)
    assert err["flc"] > 0.2
    assert err["oflc"] < 1e-3 * err["flc"]
    assert err["oflc"] < 1.01 * err["healthy"] + 1e-7
    # the other joints are not disturbed by the compensation
    others = [0, 1, 3]
    assert_allclose(runs["oflc"][:, others], runs["healthy"][:, others], rtol=0, atol=1e-9)


# --- adaptive fuzzy OFLC (eqs. 35-36, Table 4) ---------------------------------------------


def test_alpha_stays_in_its_universe_and_is_vectorised(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    rng = np.random.default_rng(5)
    for adaptive in (AdaptiveConfig(), AdaptiveConfig(symmetric=False)):
        law = AdaptiveFuzzyOflc(cfg, nominal, adaptive)
        # errors from far inside to far beyond the universes (x1e3 the full scale)
        e = (
            rng.normal(0, 1, (500, 4))
            * adaptive.error_full_scale
            * 10.0 ** rng.uniform(-3, 3, (500, 1))
        )
        de = (
            rng.normal(0, 1, (500, 4))
            * adaptive.change_full_scale
            * 10.0 ** rng.uniform(-3, 3, (500, 1))
        )
        alpha = law.alpha_online(e, de)
        assert alpha.shape == (500, 4)
        assert np.all((alpha >= ALPHA_RANGE[0]) & (alpha <= ALPHA_RANGE[1]))
        assert alpha.max() - alpha.min() > 1.0  # it does adapt over this range
        # one call for the four joints = four scalar evaluations of Table 4
        fuzzy = table4_system()
        e_n, de_n = law.fuzzy_inputs(e[0], de[0])
        assert_allclose(
            law.alpha_online(e[0], de[0]),
            [float(fuzzy.evaluate(e_n[j], de_n[j])) for j in range(4)],
            rtol=1e-12,
        )


def test_fuzzy_inputs_normalisation(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    signed = AdaptiveFuzzyOflc(cfg, nominal, AdaptiveConfig(symmetric=False, error_sign=-1.0))
    full_e = signed.adaptive.error_full_scale
    full_de = signed.adaptive.change_full_scale
    e_n, de_n = signed.fuzzy_inputs(full_e, -0.5 * full_de)
    # paper's sign: e = measured - desired = -(q_d - q)
    assert_allclose(e_n, np.full(4, -0.1))
    assert_allclose(de_n, np.full(4, 1.0))
    sym = AdaptiveFuzzyOflc(cfg, nominal)
    e = np.array([1e-4, -0.01, 0.02, -0.03])
    de = np.array([0.01, 0.5, -0.7, 1.2])
    assert_allclose(sym.alpha_online(e, de), sym.alpha_online(-e, -de), rtol=1e-12)
    # growing error magnitude -> gains up (PB), shrinking -> gains down (PS), rest -> 1
    growing = sym.alpha_online(np.full(4, 0.5) * full_e, np.full(4, 0.5) * full_de)
    shrinking = sym.alpha_online(np.full(4, 0.5) * full_e, np.full(4, -0.5) * full_de)
    assert np.all(growing / sym.reference > 1.5)
    assert np.all(shrinking / sym.reference < 1.0)
    assert float(sym.alpha_online(ZERO, ZERO)[0]) == pytest.approx(sym.reference, abs=1e-12)
    assert sym.reference == pytest.approx(0.53, abs=0.01)


def test_forced_alpha_at_the_reference_is_the_oflc(nominal) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    f_hat = np.array([1e-4, 0.0, 0.001, 0.0])
    s_hat = np.array([0.0, 0.001, 0.01, 0.0])
    oflc = ObserverBasedFlc(cfg, nominal)
    flc = FeedbackLinearizationController(cfg, nominal)
    default_ref = AdaptiveFuzzyOflc(cfg, nominal)
    literal = AdaptiveFuzzyOflc(cfg, nominal, AdaptiveConfig(alpha_reference=1.0))
    for q, qd, q_d, qd_d, qdd_d in states(200, seed=13):
        want = oflc.step(q, qd, q_d, qd_d, qdd_d, DT, actuator_fault=f_hat, encoder_fault=s_hat)
        got = default_ref.step(
            q,
            qd,
            q_d,
            qd_d,
            qdd_d,
            DT,
            actuator_fault=f_hat,
            encoder_fault=s_hat,
            alpha=np.full(4, default_ref.reference),
        )
        assert_array_equal(got, want)
        assert_array_equal(default_ref.gain_scale, np.ones(4))
        # eq. 36 literally with alpha = 1 and no estimates: the FLC itself
        assert_array_equal(
            literal.step(q, qd, q_d, qd_d, qdd_d, DT, alpha=np.ones(4)),
            flc.step(q, qd, q_d, qd_d, qdd_d, DT),
        )
    # and a factor scales kp, kd, ki alike (eq. 36)
    scaled = default_ref.scaled_config(np.array([0.5, 1.0, 2.0, 3.0]))
    assert_allclose(scaled.kp / cfg.kp, [0.5, 1.0, 2.0, 3.0])
    assert_allclose(scaled.kd / cfg.kd, [0.5, 1.0, 2.0, 3.0])
    assert_allclose(scaled.ki / cfg.ki, [0.5, 1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="alpha must be in"):
        default_ref.step(HOME, ZERO, HOME, ZERO, ZERO, DT, alpha=np.full(4, 2.5))


def test_adaptive_closed_loop_tracks_a_setpoint_step(nominal, true_plant) -> None:  # type: ignore[no-untyped-def]
    cfg = default_flc_config(nominal.max_torque)
    step = np.array([0.001, 0.1, 0.1, 0.05])
    law = AdaptiveFuzzyOflc(cfg, nominal)
    start, steps = 25, 400
    q, scale = simulate(law, true_plant, steps=steps, target=HOME + step, target_from=start)
    err = np.abs(q - (HOME + step)) / step
    # the factor was used: gains up while the error grew, never beyond Table 4's bounds,
    # and back to the base gains once on target (measured: 1.42-1.58 up, 0.99-1.02 at end)
    assert scale[start : start + 25].max(axis=0).min() > 1.3
    assert np.all(scale >= ALPHA_RANGE[0] / law.reference)
    assert np.all(scale <= ALPHA_RANGE[1] / law.reference)
    assert_allclose(scale[-1], 1.0, atol=0.1)
    # stable and on target (measured: overshoot 17-21 %, within 2.9 % of the step from
    # 0.5 s after it, the deflection's slow integral mode the last to settle)
    assert np.all((q - HOME).max(axis=0) / step < 1.3)
    assert np.all(err[start + 250 :].max(axis=0) < 0.05)
    # no worse than the fixed-gain law on the same step (measured: mean error over the
    # first 0.3 s 0.22-0.23 of the step against 0.23-0.24)
    q_flc, _ = simulate(
        ObserverBasedFlc(cfg, nominal),
        true_plant,
        steps=steps,
        target=HOME + step,
        target_from=start,
    )
    err_flc = np.abs(q_flc - (HOME + step)) / step
    window = slice(start, start + 150)
    assert np.all(err[window].mean(axis=0) <= 1.02 * err_flc[window].mean(axis=0))


def test_adaptive_without_estimates_shrinks_the_flc_error_under_a_fault(
    nominal, true_plant
) -> None:  # type: ignore[no-untyped-def]
    """Table 4 raises the gains while the bias drags the joint off: smaller error."""
    cfg = default_flc_config(nominal.max_torque)
    bias = np.zeros(4)
    bias[DEFLECTION] = 0.3 * nominal.max_torque[DEFLECTION]
    kwargs = {"steps": 250, "bias": bias, "bias_from": 50}
    q_flc, _ = simulate(FeedbackLinearizationController(cfg, nominal), true_plant, **kwargs)
    q_ad, scale = simulate(AdaptiveFuzzyOflc(cfg, nominal), true_plant, **kwargs)
    err_flc = np.abs(q_flc[100:, DEFLECTION] - HOME[DEFLECTION]).mean()
    err_ad = np.abs(q_ad[100:, DEFLECTION] - HOME[DEFLECTION]).mean()
    # measured: FLC 0.31 rad, adaptive 0.073 rad at a mean gain scale of 2.5
    assert err_ad < 0.35 * err_flc
    assert scale[100:, DEFLECTION].mean() > 2.0


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"error_full_scale": np.array([1.0, 0.0, 1.0, 1.0])}, "error_full_scale"),
        ({"change_full_scale": np.array([1.0, 1.0])}, "change_full_scale"),
        ({"error_sign": 0.5}, "error_sign"),
        ({"alpha_reference": 3.0}, "alpha_reference"),
        ({"smoothing_s": -1.0}, "smoothing_s"),
    ],
)
def test_bad_adaptive_config_is_named(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AdaptiveConfig(**changes)


def test_bad_estimates_are_named(nominal) -> None:  # type: ignore[no-untyped-def]
    oflc = ObserverBasedFlc(default_flc_config(nominal.max_torque), nominal)
    with pytest.raises(ValueError, match="actuator_fault"):
        oflc.step(HOME, ZERO, HOME, ZERO, ZERO, DT, actuator_fault=np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="encoder_fault"):
        oflc.step(HOME, ZERO, HOME, ZERO, ZERO, DT, encoder_fault=np.zeros(3))


# --- the controller node: waiting for the estimates, falling back, /ftc/gains ------------

DT_NS = 2_000_000
# The estimates of a deflection fault (actuator, encoder) and a setpoint off home there.
F_HAT = np.array([0.0, 0.0, 0.0012, 0.0])
S_HAT = np.array([0.0, 0.0, 0.02, 0.0])
Q_D = HOME + np.array([0.0, 0.0, 0.01, 0.0])


class Captured(ControllerHarness):
    """The node with stamps in control steps (k * DT_NS); setpoints default to HOME at
    rest. The estimate wait is short, on the fake steady clock (`wall`)."""

    def __init__(self, context: Any, **params: Any) -> None:
        params.setdefault("lockstep_estimate_wait_s", 0.05)
        super().__init__(context, **params)

    def state(self, k: int, q: np.ndarray = HOME, qd: np.ndarray = ZERO) -> None:
        self.node.on_state(joint_state(k * DT_NS, q, qd, ZERO))

    def setpoint(self, k: int, q_d: np.ndarray = HOME) -> None:
        self.node.on_setpoint(joint_state(k * DT_NS, q_d, ZERO))

    def estimates(self, k: int, f_hat: np.ndarray, s_hat: np.ndarray) -> None:
        self.node.on_state_estimate(joint_state(k * DT_NS, HOME, ZERO, f_hat))
        self.node.on_sensor_fault_estimate(joint_state(k * DT_NS, s_hat, None, ZERO))

    def estimates_status(self) -> tuple[int, str]:
        return self.status("controller: estimates")[:2]


def test_node_flc_answers_at_once_and_publishes_unit_gains(rclpy_context: Any) -> None:
    cap = Captured(rclpy_context)
    node = cap.node
    for name in (
        "controller",
        "estimate_timeout_s",
        "lockstep_estimate_wait_s",
        "fuzzy_inputs",
        "alpha_reference",
    ):
        assert node.has_parameter(name), name
    assert node.get_parameter("controller").value == "flc"
    assert node.get_parameter("estimate_timeout_s").value == pytest.approx(0.05)
    cap.state(0)
    assert cap.commands == []  # lock-step: waits for the setpoint
    cap.setpoint(0, HOME + 0.01)
    assert len(cap.commands) == 1
    assert cap.commands[0].header.stamp.nanosec == 0
    assert list(cap.gains[0].position) == [1.0] * 4
    assert list(cap.gains[0].velocity) == []
    # flc keeps its diagnostics as they were: no estimates status
    assert all(s.name != "controller: estimates" for s in cap.diagnostics[0].status)


def step_0_with_estimates(cap: Captured, twin: ObserverBasedFlc) -> np.ndarray:
    """Step 0: state and setpoint, then the estimates: answered with them; the command
    the twin law computes for it."""
    cap.state(0)
    cap.setpoint(0, Q_D)
    assert cap.commands == []
    cap.estimates(0, F_HAT, S_HAT)
    assert len(cap.commands) == 1
    return twin.step(HOME, ZERO, Q_D, ZERO, ZERO, 0.0, actuator_fault=F_HAT, encoder_fault=S_HAT)


def test_node_oflc_waits_for_the_estimates_then_falls_back_and_recovers(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, controller="oflc")
    twin = ObserverBasedFlc(default_flc_config(nominal.max_torque), nominal)
    want = step_0_with_estimates(cap, twin)
    assert_array_equal(effort(cap.commands[0]), want)
    assert cap.estimates_status() == (0, "observer estimates in use")
    # step 1: no estimates; nothing before the wall-clock timeout, FLC after it
    cap.state(1)
    cap.setpoint(1, Q_D)
    cap.wall += 0.04
    cap.node.check_deadline()
    assert len(cap.commands) == 1
    cap.wall += 0.02
    cap.node.check_deadline()
    assert len(cap.commands) == 2
    want = twin.step(HOME, ZERO, Q_D, ZERO, ZERO, DT)
    assert_array_equal(effort(cap.commands[1]), want)
    assert cap.estimates_status() == (1, "observer estimates stale: FLC on the measurement")
    assert list(cap.gains[-1].position) == [1.0] * 4
    # the late estimate of step 1 changes nothing; step 2's is used again: back to OK
    cap.estimates(1, F_HAT, S_HAT)
    assert len(cap.commands) == 2
    cap.estimates(2, F_HAT, S_HAT)  # estimates may come before the state
    cap.state(2)
    cap.setpoint(2, Q_D)
    assert len(cap.commands) == 3
    want = twin.step(HOME, ZERO, Q_D, ZERO, ZERO, DT, actuator_fault=F_HAT, encoder_fault=S_HAT)
    assert_array_equal(effort(cap.commands[2]), want)
    assert cap.estimates_status() == (0, "observer estimates in use")
    assert [m.header.stamp.nanosec for m in cap.commands] == [0, DT_NS, 2 * DT_NS]


def test_node_lockstep_does_not_wait_again_for_an_observer_that_went_silent(
    rclpy_context: Any, nominal
) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, controller="oflc")
    twin = ObserverBasedFlc(default_flc_config(nominal.max_torque), nominal)
    step_0_with_estimates(cap, twin)
    # step 1: the observer stops; answered by the FLC after the wall-clock wait
    cap.state(1)
    cap.setpoint(1, Q_D)
    cap.wall += 0.06
    cap.node.check_deadline()
    assert len(cap.commands) == 2
    twin.step(HOME, ZERO, Q_D, ZERO, ZERO, DT)
    # steps 2-4: still silent, each answered at once (no wait, no deadline check)
    for k in (2, 3, 4):
        cap.state(k)
        cap.setpoint(k, Q_D)
        assert len(cap.commands) == k + 1
        assert_array_equal(effort(cap.commands[k]), twin.step(HOME, ZERO, Q_D, ZERO, ZERO, DT))
        assert cap.estimates_status()[0] == 1
    # the observer is back (its estimate of step 4 comes late): step 5 waits for its own
    cap.estimates(4, F_HAT, S_HAT)
    cap.state(5)
    cap.setpoint(5, Q_D)
    assert len(cap.commands) == 5
    cap.estimates(5, F_HAT, S_HAT)
    assert len(cap.commands) == 6
    want = twin.step(HOME, ZERO, Q_D, ZERO, ZERO, DT, actuator_fault=F_HAT, encoder_fault=S_HAT)
    assert_array_equal(effort(cap.commands[5]), want)
    assert cap.estimates_status() == (0, "observer estimates in use")
    assert cap.node.supervisor.fallbacks == 4


def test_node_adaptive_publishes_its_gain_scale(rclpy_context: Any, nominal) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, controller="adaptive")
    twin = AdaptiveFuzzyOflc(default_flc_config(nominal.max_torque), nominal)
    q_d = HOME + np.array([2e-4, 0.02, 0.02, 0.02])
    for k in range(3):
        cap.state(k)
        cap.setpoint(k, q_d)
        cap.estimates(k, ZERO, ZERO)
        want = twin.step(HOME, ZERO, q_d, ZERO, ZERO, 0.0 if k == 0 else DT)
        assert_array_equal(effort(cap.commands[k]), want)
        assert_allclose(cap.gains[k].position, twin.gain_scale, rtol=1e-15)
        assert_allclose(cap.gains[k].velocity, twin.alpha, rtol=1e-15)
    assert min(cap.gains[-1].position) > 1.0  # error appearing: gains up
    # no estimates for step 3: the FLC on the measurement, base gains, scale 1
    cap.state(3)
    cap.setpoint(3, q_d)
    cap.wall += 0.051
    cap.node.check_deadline()
    want = twin.step(HOME, ZERO, q_d, ZERO, ZERO, DT, alpha=np.full(4, twin.reference))
    assert_array_equal(effort(cap.commands[3]), want)
    assert list(cap.gains[3].position) == [1.0] * 4
    assert cap.estimates_status()[0] == 1


def test_node_real_time_uses_the_latest_estimates_while_fresh(rclpy_context: Any, nominal) -> None:  # type: ignore[no-untyped-def]
    cap = Captured(rclpy_context, controller="oflc", use_sim_time=False)
    cap.node.now_ns = lambda: 0  # the hand-made stamps are near 0, so is "now"
    twin = ObserverBasedFlc(default_flc_config(nominal.max_torque), nominal)
    f_hat = np.array([0.0, 0.0, 0.001, 0.0])
    cap.setpoint(0)
    cap.state(0)  # no estimates yet: FLC, WARN
    assert_array_equal(effort(cap.commands[-1]), twin.step(HOME, ZERO, HOME, ZERO, ZERO, 0.0))
    assert cap.estimates_status()[0] == 1
    cap.estimates(0, f_hat, ZERO)
    cap.state(1)  # the estimate is one step old: used
    want = twin.step(HOME, ZERO, HOME, ZERO, ZERO, DT, actuator_fault=f_hat, encoder_fault=ZERO)
    assert_array_equal(effort(cap.commands[-1]), want)
    assert cap.estimates_status()[0] == 0
    cap.state(30)  # 60 ms after the latest estimate (> 50 ms): FLC again
    want = twin.step(HOME, ZERO, HOME, ZERO, ZERO, 29 * DT)
    assert_array_equal(effort(cap.commands[-1]), want)
    assert cap.estimates_status()[0] == 1


@pytest.mark.parametrize(
    ("params", "match"),
    [({"controller": "pid"}, "controller"), ({"fuzzy_inputs": "odd"}, "fuzzy_inputs")],
)
def test_node_rejects_bad_parameters(
    rclpy_context: Any, params: dict[str, Any], match: str
) -> None:
    from sinus_common.node import StartupError

    with pytest.raises(StartupError, match=match):
        Captured(rclpy_context, **params)


def test_node_lockstep_deadline_timer_runs_on_the_wall_clock(rclpy_context: Any) -> None:
    """With /clock standing still (nobody publishes it), the timer still ends the wait."""
    import time

    from rclpy.executors import SingleThreadedExecutor

    cap = Captured(rclpy_context, controller="oflc", lockstep_estimate_wait_s=0.05)
    cap.node.wall_clock = time.monotonic
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(cap.node)
    try:
        # step 0 with its estimates (the wait is armed by the first estimate), then
        # step 1 without
        cap.state(0)
        cap.setpoint(0)
        cap.estimates(0, np.zeros(4), np.zeros(4))
        assert len(cap.commands) == 1
        cap.state(1)
        cap.setpoint(1)
        start = time.monotonic()
        while len(cap.commands) < 2 and time.monotonic() - start < 2.0:
            executor.spin_once(timeout_sec=0.01)
        waited = time.monotonic() - start
    finally:
        executor.remove_node(cap.node)
        cap.node.destroy_node()
    assert len(cap.commands) == 2
    assert 0.04 <= waited < 1.0
    assert cap.estimates_status()[0] == 1


def test_node_lockstep_waits_for_the_first_estimates_without_a_deadline(rclpy_context: Any) -> None:
    """Before the observer's first estimate a slow start-up is no fault: step 0 waits."""
    cap = Captured(rclpy_context, controller="oflc", lockstep_estimate_wait_s=0.05)
    cap.state(0)
    cap.setpoint(0)
    cap.wall += 10.0
    cap.node.check_deadline()
    assert cap.commands == []
    cap.estimates(0, np.zeros(4), np.zeros(4))
    assert len(cap.commands) == 1
    assert cap.estimates_status()[0] == 0
