"""The fault scenario parser and the fault injector (pure core)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose, assert_array_equal

from sinus_common.joints import JOINT_NAMES, ConfigError
from sinus_robot_sim.faults import (
    FAULT_CLASS,
    KINDS,
    SENSOR_CHANNEL,
    STUCK_AT_READING,
    FaultInjector,
    FaultScenarioError,
    FaultSpec,
    load_scenario_faults,
    parse_faults,
)

CATALOGUE = Path(__file__).resolve().parents[1] / "config" / "scenarios"
MAX_TORQUE = np.array([0.016, 0.008, 0.004, 0.004])  # config/plant.yaml

U = np.array([0.001, -0.0005, 0.0002, 0.0001])
Q = np.array([0.010, 0.3, 1.2, 0.5])
V = np.array([0.004, -0.1, 0.2, 0.05])
TAU = np.array([0.0011, -0.0004, 0.0003, 0.00005])


def spec(kind: str, joint: str = "deflection", **kw: object) -> FaultSpec:
    kw.setdefault("onset_s", 1.0)
    if kind not in STUCK_AT_READING:
        kw.setdefault("magnitude", 0.5)
    return FaultSpec(index=kw.pop("index", 0), kind=kind, joint=joint, **kw)  # type: ignore[arg-type]


def others(j: int) -> list[int]:
    return [i for i in range(4) if i != j]


# --- the catalogue ------------------------------------------------------------------------


def catalogue() -> list[Path]:
    return sorted(CATALOGUE.glob("*.yaml"))


def test_catalogue_holds_the_required_scenarios() -> None:
    names = {p.stem for p in catalogue()}
    required = {"normal", "multisine", "steps", "actuator", "sensor", "actuator_sensor"}
    required |= {f"{c}_{j}" for c in ("actuator", "sensor") for j in JOINT_NAMES}
    required |= {f"{c}_{p}" for c in ("actuator", "sensor") for p in ("incipient", "intermittent")}
    assert required <= names


@pytest.mark.parametrize("path", catalogue(), ids=lambda p: p.stem)
def test_every_catalogued_scenario_loads(path: Path) -> None:
    faults = load_scenario_faults(path)
    data = yaml.safe_load(path.read_text())
    assert data["description"]
    assert path.read_text().startswith("#")  # the comment saying why the magnitude
    if path.stem in ("normal", "multisine", "identification_access", "steps"):
        assert faults == ()
        return
    if path.stem.startswith("link_"):  # a healthy robot behind a faulty master link
        assert faults == ()
        assert data["link"] and all(f["onset_s"] == 1.0 for f in data["link"])
        return
    assert data["trajectory"] == "sinus_access"
    assert data["duration_s"] == 3.0
    assert faults
    assert all(f.onset_s == 1.0 for f in faults)
    for f in faults:
        # Fault classes and joints agree with the scenario's name.
        name = path.stem
        if name.startswith("actuator_") and name != "actuator_sensor":
            assert f.fault_class == "actuator"
        if name.startswith("sensor_"):
            assert f.fault_class == "sensor"
        suffix = name.split("_")[-1]
        if suffix in JOINT_NAMES:
            assert f.joint == suffix
        if f.kind in ("actuator_bias", "actuator_stuck"):
            fraction = abs(f.magnitude or 0.0) / MAX_TORQUE[f.joint_index]
            assert 0.3 <= fraction <= 0.6, (name, fraction)


def test_paper_conditions_are_on_deflection_and_combine() -> None:
    actuator = load_scenario_faults(CATALOGUE / "actuator.yaml")
    sensor = load_scenario_faults(CATALOGUE / "sensor.yaml")
    both = load_scenario_faults(CATALOGUE / "actuator_sensor.yaml")
    assert [f.joint for f in (*actuator, *sensor)] == ["deflection", "deflection"]
    assert [(f.kind, f.magnitude) for f in both] == [
        (f.kind, f.magnitude) for f in (*actuator, *sensor)
    ]
    assert {f.fault_class for f in both} == {"actuator", "sensor"}


def test_catalogue_profiles() -> None:
    assert load_scenario_faults(CATALOGUE / "actuator_incipient.yaml")[0].profile == "incipient"
    for name in ("actuator_intermittent", "sensor_intermittent"):
        f = load_scenario_faults(CATALOGUE / f"{name}.yaml")[0]
        assert (f.on_s, f.off_s) == (0.3, 0.3)
    f = load_scenario_faults(CATALOGUE / "sensor_incipient.yaml")[0]
    assert f.kind == "encoder_drift" or f.profile == "incipient"


def test_catalogue_uses_a_variety_of_kinds() -> None:
    kinds = {f.kind for p in catalogue() for f in load_scenario_faults(p)}
    assert {"actuator_bias", "actuator_stuck", "actuator_loss", "actuator_drift"} <= kinds
    assert {"encoder_bias", "encoder_scale", "encoder_stuck", "torque_bias"} <= kinds


# --- parsing errors -----------------------------------------------------------------------

GOOD = {"kind": "encoder_bias", "joint": "rotation", "onset_s": 1.0, "magnitude": 0.04}


def bad(**changes: object) -> list[dict[str, object]]:
    item = {**GOOD, **changes}
    return [dict(GOOD), {k: v for k, v in item.items() if v != "<drop>"}]


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (bad(onset_s=-0.5), r"^x\.yaml: faults\[1\]\.onset_s: must be >= 0$"),
        (bad(onset_s="soon"), r"^x\.yaml: faults\[1\]\.onset_s: must be a number"),
        (bad(onset_s=True), r"^x\.yaml: faults\[1\]\.onset_s: must be a number"),
        (bad(onset_s="<drop>"), r"^x\.yaml: faults\[1\]\.onset_s: missing"),
        (bad(kind="<drop>"), r"^x\.yaml: faults\[1\]\.kind: missing"),
        (bad(joint="<drop>"), r"^x\.yaml: faults\[1\]\.joint: missing"),
        (bad(kind="encoder_melt"), r"^x\.yaml: faults\[1\]\.kind: unknown kind 'encoder_melt'"),
        (bad(kind=3), r"^x\.yaml: faults\[1\]\.kind: must be a string"),
        (bad(joint="elbow"), r"^x\.yaml: faults\[1\]\.joint: unknown joint 'elbow'"),
        (bad(magnitude="<drop>"), r"^x\.yaml: faults\[1\]\.magnitude: missing"),
        (bad(magnitude="big"), r"^x\.yaml: faults\[1\]\.magnitude: must be a number"),
        (bad(magnitude=float("nan")), r"^x\.yaml: faults\[1\]\.magnitude: must be a number"),
        (
            bad(kind="actuator_loss", magnitude=1.5),
            r"^x\.yaml: faults\[1\]\.magnitude: must be in \[0, 1\]",
        ),
        (bad(kind="encoder_noise", magnitude=-1e-3), r"faults\[1\]\.magnitude: must be >= 0"),
        (bad(kind="encoder_scale", magnitude=-1.0), r"faults\[1\]\.magnitude: must be > -1"),
        (bad(duration_s=0), r"^x\.yaml: faults\[1\]\.duration_s: must be > 0"),
        (bad(duration_s="long"), r"^x\.yaml: faults\[1\]\.duration_s: must be a number"),
        (bad(profile="sudden"), r"^x\.yaml: faults\[1\]\.profile: unknown profile 'sudden'"),
        (bad(profile="incipient"), r"^x\.yaml: faults\[1\]\.ramp_s: missing"),
        (bad(profile="incipient", ramp_s=0.0), r"^x\.yaml: faults\[1\]\.ramp_s: must be > 0"),
        (bad(ramp_s=1.0), r"^x\.yaml: faults\[1\]\.ramp_s: only with profile: incipient"),
        (
            bad(kind="encoder_stuck", profile="incipient", ramp_s=1.0),
            r"^x\.yaml: faults\[1\]\.profile: a encoder_stuck fault cannot be incipient",
        ),
        (
            bad(kind="actuator_stuck", profile="incipient", ramp_s=1.0),
            r"faults\[1\]\.profile: a actuator_stuck fault cannot be incipient",
        ),
        (bad(intermittent=[0.3, 0.3]), r"^x\.yaml: faults\[1\]\.intermittent: must be a mapping"),
        (bad(intermittent={"on_s": 0.3}), r"^x\.yaml: faults\[1\]\.intermittent\.off_s: missing"),
        (
            bad(intermittent={"on_s": 0.3, "off_s": -1}),
            r"^x\.yaml: faults\[1\]\.intermittent\.off_s: must be > 0",
        ),
        (
            bad(intermittent={"on_s": 0.3, "off_s": 0.3, "phase": 0}),
            r"^x\.yaml: faults\[1\]\.intermittent\.phase: unknown field",
        ),
        (bad(severity=2), r"^x\.yaml: faults\[1\]\.severity: unknown field"),
        ([GOOD, "encoder_bias"], r"^x\.yaml: faults\[1\]: must be a mapping"),
        ({"kind": "encoder_bias"}, r"^x\.yaml: faults: must be a list"),
    ],
)
def test_bad_faults_name_file_and_field(items: object, match: str) -> None:
    with pytest.raises(FaultScenarioError, match=match) as info:
        parse_faults(items, "x.yaml")
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, ConfigError)
    assert info.value.source == "x.yaml"


def test_good_faults_parse_with_defaults() -> None:
    faults = parse_faults(
        [
            GOOD,
            {"kind": "encoder_stuck", "joint": "gripper", "onset_s": 0, "duration_s": None},
            {
                "kind": "actuator_bias",
                "joint": "translation",
                "onset_s": 2,
                "magnitude": 0.004,
                "profile": "incipient",
                "ramp_s": 0.5,
                "intermittent": {"on_s": 0.1, "off_s": 0.2},
            },
        ],
        "x.yaml",
    )
    assert [f.index for f in faults] == [0, 1, 2]
    assert faults[0] == FaultSpec(0, "encoder_bias", "rotation", 1.0, 0.04)
    assert faults[1].magnitude is None and faults[1].duration_s is None
    assert faults[1].profile == "abrupt"
    assert (faults[2].ramp_s, faults[2].on_s, faults[2].off_s) == (0.5, 0.1, 0.2)
    assert isinstance(faults[2].onset_s, float)
    assert parse_faults(None, "x.yaml") == ()
    assert parse_faults([], "x.yaml") == ()
    assert parse_faults([f.to_mapping() for f in faults], "x.yaml") == faults


def test_load_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text(
        "trajectory: sinus_access\nfaults:\n"
        "  - {kind: encoder_bias, joint: x, onset_s: 1, magnitude: 1}\n"
    )
    with pytest.raises(FaultScenarioError, match=r"broken\.yaml: faults\[0\]\.joint: unknown"):
        load_scenario_faults(path)
    # The file's own errors: test_scenario_yaml.


def test_programmatic_specs_are_checked_too() -> None:
    with pytest.raises(FaultScenarioError, match=r"faults\[4\]\.onset_s: must be >= 0"):
        FaultSpec(4, "encoder_bias", "rotation", -1.0, 0.1)


def test_class_and_channel_tables_cover_every_kind() -> None:
    assert set(FAULT_CLASS) == set(SENSOR_CHANNEL) == set(KINDS)
    assert {FAULT_CLASS[k] for k in KINDS} == {"actuator", "sensor"}
    assert SENSOR_CHANNEL["actuator_loss"] == "actuator"
    assert SENSOR_CHANNEL["encoder_scale"] == "encoder"
    assert SENSOR_CHANNEL["torque_stuck"] == "torque_sensor"
    assert all(FAULT_CLASS[k] == "actuator" for k in KINDS if SENSOR_CHANNEL[k] == "actuator")


# --- injection: each kind on its joint only ------------------------------------------------


@pytest.mark.parametrize("j", range(4))
@pytest.mark.parametrize(
    ("kind", "magnitude", "expected"),
    [
        ("actuator_loss", 0.7, lambda u: 0.3 * u),
        ("actuator_bias", 0.002, lambda u: u + 0.002),
        ("actuator_stuck", 0.003, lambda u: 0.003),
        ("actuator_drift", 0.001, lambda u: u + 0.001 * 0.5),  # 0.5 s after onset
    ],
)
def test_actuator_kinds(j: int, kind: str, magnitude: float, expected: object) -> None:
    injector = FaultInjector([spec(kind, JOINT_NAMES[j], magnitude=magnitude)])
    before = injector.apply_actuator(0.9, U)
    assert_array_equal(before, U)
    applied = injector.apply_actuator(1.5, U)
    assert applied[j] == pytest.approx(expected(U[j]), rel=1e-12, abs=1e-15)  # type: ignore[operator]
    assert_array_equal(applied[others(j)], U[others(j)])


@pytest.mark.parametrize("j", range(4))
@pytest.mark.parametrize(
    ("kind", "magnitude", "q_of", "v_of"),
    [
        ("encoder_bias", 0.04, lambda q, v: q + 0.04, lambda q, v: v),
        ("encoder_drift", 0.01, lambda q, v: q + 0.01 * 0.5, lambda q, v: v + 0.01),
        ("encoder_scale", 0.2, lambda q, v: 1.2 * q, lambda q, v: 1.2 * v),
    ],
)
def test_encoder_kinds(j: int, kind: str, magnitude: float, q_of: object, v_of: object) -> None:
    injector = FaultInjector([spec(kind, JOINT_NAMES[j], magnitude=magnitude)])
    q, v, tau = injector.apply_sensor(1.5, Q, V, TAU)
    assert q[j] == pytest.approx(q_of(Q[j], V[j]), rel=1e-12)  # type: ignore[operator]
    assert v[j] == pytest.approx(v_of(Q[j], V[j]), rel=1e-12)  # type: ignore[operator]
    assert_array_equal(q[others(j)], Q[others(j)])
    assert_array_equal(v[others(j)], V[others(j)])
    assert_array_equal(tau, TAU)


@pytest.mark.parametrize("j", range(4))
def test_torque_bias_only_moves_the_torque_reading(j: int) -> None:
    injector = FaultInjector([spec("torque_bias", JOINT_NAMES[j], magnitude=0.002)])
    q, v, tau = injector.apply_sensor(1.5, Q, V, TAU)
    assert tau[j] == pytest.approx(TAU[j] + 0.002)
    assert_array_equal(tau[others(j)], TAU[others(j)])
    assert_array_equal(q, Q)
    assert_array_equal(v, V)
    assert_array_equal(injector.apply_actuator(1.5, U), U)  # a sensor fault spares the drive


def test_actuator_faults_leave_the_sensors_alone() -> None:
    injector = FaultInjector([spec("actuator_bias", magnitude=0.002)])
    q, v, tau = injector.apply_sensor(1.5, Q, V, TAU)
    assert_array_equal(np.concatenate([q, v, tau]), np.concatenate([Q, V, TAU]))


def test_inputs_are_not_modified() -> None:
    u, q, v, tau = U.copy(), Q.copy(), V.copy(), TAU.copy()
    injector = FaultInjector([spec("actuator_loss"), spec("encoder_bias", index=1)])
    injector.apply_actuator(2.0, u)
    injector.apply_sensor(2.0, q, v, tau)
    assert_array_equal(u, U)
    assert_array_equal(q, Q)
    assert_array_equal(v, V)
    assert_array_equal(tau, TAU)


def test_encoder_stuck_freezes_the_reading_at_onset() -> None:
    injector = FaultInjector([spec("encoder_stuck", "translation")])
    q0, _, _ = injector.apply_sensor(0.998, Q, V, TAU)
    assert q0[0] == Q[0]
    # The first message at or after onset gives the held value.
    q1, v1, _ = injector.apply_sensor(1.0, Q + 0.001, V, TAU)
    assert q1[0] == pytest.approx(Q[0] + 0.001)
    assert v1[0] == 0.0
    q2, v2, tau2 = injector.apply_sensor(1.5, Q + 0.005, V, TAU)
    assert q2[0] == pytest.approx(Q[0] + 0.001)
    assert v2[0] == 0.0
    assert_array_equal(q2[1:], (Q + 0.005)[1:])
    assert_array_equal(v2[1:], V[1:])
    assert_array_equal(tau2, TAU)


def test_torque_stuck_freezes_the_torque_reading_at_onset() -> None:
    injector = FaultInjector([spec("torque_stuck", "rotation", onset_s=0.5)])
    _, _, tau1 = injector.apply_sensor(0.6, Q, V, TAU)  # first message after onset
    _, v2, tau2 = injector.apply_sensor(0.7, Q, V, TAU * 3.0)
    assert tau1[1] == TAU[1]
    assert tau2[1] == TAU[1]
    assert_array_equal(tau2[[0, 2, 3]], (TAU * 3.0)[[0, 2, 3]])
    assert_array_equal(v2, V)


def test_intermittent_stuck_recaptures_in_each_window() -> None:
    injector = FaultInjector([spec("encoder_stuck", "gripper", on_s=0.2, off_s=0.2)])
    assert injector.apply_sensor(1.0, Q, V, TAU)[0][3] == Q[3]
    assert injector.apply_sensor(1.1, Q + 1, V, TAU)[0][3] == Q[3]
    assert injector.apply_sensor(1.3, Q + 2, V, TAU)[0][3] == Q[3] + 2  # off: live reading
    assert injector.apply_sensor(1.4, Q + 3, V, TAU)[0][3] == Q[3] + 3  # on again: re-held
    assert injector.apply_sensor(1.5, Q + 4, V, TAU)[0][3] == Q[3] + 3


# --- timing -------------------------------------------------------------------------------


def test_onset_is_inclusive_and_duration_exclusive() -> None:
    injector = FaultInjector([spec("actuator_bias", magnitude=0.002, duration_s=0.5)])
    times = [0.998, 1.0, 1.002, 1.498, 1.5, 2.0]
    active = [bool(injector.active(t)) for t in times]
    assert active == [False, True, True, True, False, False]
    biased = [injector.apply_actuator(t, U)[2] - U[2] for t in times]
    assert_allclose(biased, [0, 0.002, 0.002, 0.002, 0, 0], atol=1e-15)


def test_permanent_fault_stays() -> None:
    injector = FaultInjector([spec("encoder_bias", magnitude=0.04)])
    assert injector.active(1e4)
    assert injector.apply_sensor(1e4, Q, V, TAU)[0][2] == pytest.approx(Q[2] + 0.04)


def test_intermittent_windows_repeat_from_onset_until_the_end() -> None:
    f = spec("actuator_bias", magnitude=0.002, duration_s=1.5, on_s=0.3, off_s=0.3)
    injector = FaultInjector([f])
    t = np.round(np.arange(0.9, 2.7, 0.002), 9)
    on = np.array([bool(injector.active(x)) for x in t])
    expected = (t >= 1.0) & (t < 2.5) & (np.round((t - 1.0) * 1000).astype(int) % 600 < 300)
    assert_array_equal(on, expected)
    # On 2 ms stamps: exactly 150 stamps per on-window and 3 windows (1.0, 1.6, 2.2 s).
    assert on.sum() == 3 * 150
    assert injector.active(1.298) and not injector.active(1.3)
    assert injector.active(1.6) and not injector.active(1.598)


def test_incipient_ramp_is_linear_then_holds() -> None:
    injector = FaultInjector(
        [spec("actuator_bias", magnitude=0.002, profile="incipient", ramp_s=1.0)]
    )
    for t, fraction in [(0.9, 0.0), (1.0, 0.0), (1.25, 0.25), (1.5, 0.5), (2.0, 1.0), (3.0, 1.0)]:
        bias = injector.apply_actuator(t, U)[2] - U[2]
        assert bias == pytest.approx(0.002 * fraction, abs=1e-15), t


def test_incipient_loss_and_encoder_bias_ramp_consistently() -> None:
    loss = FaultInjector([spec("actuator_loss", magnitude=0.8, profile="incipient", ramp_s=2.0)])
    assert loss.apply_actuator(2.0, U)[2] == pytest.approx(U[2] * (1 - 0.4))
    bias = FaultInjector([spec("encoder_bias", magnitude=0.04, profile="incipient", ramp_s=2.0)])
    q, v, _ = bias.apply_sensor(2.0, Q, V, TAU)
    assert q[2] == pytest.approx(Q[2] + 0.02)
    assert v[2] == pytest.approx(V[2] + 0.02)  # the reading moves at 0.04 / 2 s during the ramp
    q, v, _ = bias.apply_sensor(4.0, Q, V, TAU)
    assert v[2] == pytest.approx(V[2])


def test_drift_integrates_the_ramped_rate() -> None:
    drift = FaultInjector([spec("encoder_drift", magnitude=0.01, profile="incipient", ramp_s=1.0)])
    q, v, _ = drift.apply_sensor(1.5, Q, V, TAU)
    assert q[2] == pytest.approx(Q[2] + 0.01 * 0.5**2 / 2)
    assert v[2] == pytest.approx(V[2] + 0.005)
    q, v, _ = drift.apply_sensor(3.0, Q, V, TAU)
    assert q[2] == pytest.approx(Q[2] + 0.01 * (2.0 - 0.5))
    assert v[2] == pytest.approx(V[2] + 0.01)
    actuator = FaultInjector([spec("actuator_drift", "gripper", magnitude=0.001)])
    assert actuator.apply_actuator(3.0, U)[3] == pytest.approx(U[3] + 0.002)


def test_faults_compose_in_list_order_on_one_joint() -> None:
    injector = FaultInjector(
        [
            spec("actuator_loss", magnitude=0.5, index=0),
            spec("actuator_bias", magnitude=0.001, onset_s=2.0, index=1),
        ]
    )
    assert injector.apply_actuator(1.5, U)[2] == pytest.approx(0.5 * U[2])
    assert injector.apply_actuator(2.5, U)[2] == pytest.approx(0.5 * U[2] + 0.001)
    assert [f.index for f in injector.active(2.5)] == [0, 1]


# --- noise --------------------------------------------------------------------------------


def noise_run(seed: int, steps: int = 400) -> np.ndarray:
    injector = FaultInjector(
        [
            spec("encoder_noise", "rotation", magnitude=0.01, index=0),
            spec("torque_noise", "translation", magnitude=0.001, index=1),
        ],
        seed=seed,
    )
    rows = []
    for k in range(steps):
        q, v, tau = injector.apply_sensor(k * 0.01, Q, V, TAU)
        rows.append(np.concatenate([q, v, tau]))
    return np.array(rows)


def test_noise_is_seeded_and_reproducible() -> None:
    a, b, c = noise_run(3), noise_run(3), noise_run(4)
    assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_noise_statistics_and_channels() -> None:
    out = noise_run(0, steps=4100)
    before, after = out[:100], out[100:]  # onset 1.0 s at 0.01 s per step
    assert_array_equal(before, np.tile(np.concatenate([Q, V, TAU]), (100, 1)))
    q_rot, v_rot, tau_tr = after[:, 1] - Q[1], after[:, 5] - V[1], after[:, 8] - TAU[0]
    assert np.std(q_rot) == pytest.approx(0.01, rel=0.05)
    assert np.std(v_rot) == pytest.approx(20 * 0.01, rel=0.05)
    assert np.std(tau_tr) == pytest.approx(0.001, rel=0.05)
    assert abs(np.mean(q_rot)) < 5 * 0.01 / np.sqrt(len(q_rot))
    untouched = [0, 2, 3, 4, 6, 7, 9, 10, 11]
    assert_array_equal(
        after[:, untouched], np.tile(np.concatenate([Q, V, TAU]), (4000, 1))[:, untouched]
    )


# --- truth --------------------------------------------------------------------------------


def test_truth_lists_active_kinds_classes_and_ids_per_joint() -> None:
    injector = FaultInjector(
        [
            spec("actuator_bias", "deflection", magnitude=0.001, index=0),
            spec("encoder_bias", "deflection", magnitude=0.04, onset_s=1.5, index=1),
            spec("encoder_stuck", "translation", duration_s=0.2, index=2),
        ]
    )
    quiet = injector.truth(0.5)
    assert [t.joint for t in quiet] == list(JOINT_NAMES)
    assert all(not t.faulty and t.message == "no fault" for t in quiet)
    assert quiet[0].values() == {"active": "", "classes": "", "ids": ""}

    early = injector.truth(1.1)
    assert early[0].values() == {"active": "encoder_stuck", "classes": "sensor", "ids": "2"}
    assert early[2].values() == {"active": "actuator_bias", "classes": "actuator", "ids": "0"}
    assert early[2].message == "actuator_bias active"
    assert not early[1].faulty and not early[3].faulty

    late = injector.truth(1.6)
    assert not late[0].faulty  # the stuck encoder lasted 0.2 s
    assert late[2].values() == {
        "active": "actuator_bias,encoder_bias",
        "classes": "actuator,sensor",
        "ids": "0,1",
    }
    assert late[2].message == "actuator_bias, encoder_bias active"
