"""The runtime form of the identified models, the fuzzy corrector, and model files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sinus_fdi_observer.model import (
    MODEL_KINDS,
    ArxParams,
    FuzzyCorrector,
    IdentifiedModel,
    LaguerreParams,
    ModelError,
    Predictor,
    StateSpaceModel,
    default_model_path,
    load_model,
    model_to_mapping,
    save_model,
)

N = 4
JOINTS = ("translation", "rotation", "deflection", "gripper")


def arx_model(seed: int = 0) -> StateSpaceModel:
    rng = np.random.default_rng(seed)
    a = np.tile([1.2, -0.4, 0.1], (N, 1)) + 0.01 * rng.normal(size=(N, 3))
    return StateSpaceModel(ArxParams(a, 0.1 * rng.normal(size=(N, N, 2)), rng.normal(size=N)))


def laguerre_model(seed: int = 1) -> StateSpaceModel:
    rng = np.random.default_rng(seed)
    return StateSpaceModel(
        LaguerreParams(
            np.array([0.3, 0.6, 0.9, 0.0]),
            np.array([0.5, 0.2, 0.8, 0.95]),
            0.3 * rng.normal(size=(N, 3)),
            0.2 * rng.normal(size=(N, N, 2)),
            rng.normal(size=N),
        )
    )


def series(t_len: int = 300, seed: int = 2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return 0.01 * rng.standard_normal((t_len, N)).cumsum(axis=0), rng.standard_normal((t_len, N))


def identified() -> IdentifiedModel:
    return IdentifiedModel(
        arx_model(),
        laguerre_model(),
        FuzzyCorrector([1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0], [0.0, 1e-3, -2e-3, 0.0]),
        0.002,
        {
            "horizon_steps": 25,
            "held_out": {
                "samples": 10,
                "fits": {k: {"nrmse_1": dict.fromkeys(JOINTS, 0.5)} for k in MODEL_KINDS},
            },
        },
        {"command": "python -m sinus_fdi_observer.identify x --out y", "source_bags": ["x"]},
    )


# --- state-space form ---------------------------------------------------------------------


@pytest.mark.parametrize("make", [arx_model, laguerre_model])
def test_shapes_of_the_stacked_form(make: object) -> None:
    model = make()  # type: ignore[operator]
    n = model.n_state
    assert model.A.shape == (N, n, n) and model.B_u.shape == (N, n, N)
    assert model.B_y.shape == (N, n) and model.d.shape == (N, n)
    assert model.C.shape == (N, n) and model.c0.shape == (N,)
    assert n == 3 + N * 2


@pytest.mark.parametrize("make", [arx_model, laguerre_model])
def test_initial_state_is_a_fixed_point(make: object) -> None:
    model = make()  # type: ignore[operator]
    y0 = np.array([0.02, 0.1, 2.0, 0.5])
    u0 = np.array([1e-3, -2e-4, 3e-3, 1e-4])
    x0 = model.initial_state(y0, u0)
    np.testing.assert_allclose(model.step(x0, y0, u0), x0, atol=1e-12)
    # and constant data then gives a constant prediction, no transient
    yhat = model.simulate(np.tile(y0, (50, 1)), np.tile(u0, (50, 1)))
    np.testing.assert_allclose(yhat, np.tile(model.output(x0), (50, 1)), atol=1e-12)


def test_arx_state_holds_the_lags() -> None:
    model = arx_model()
    y, u = series(10)
    x = model.states(y, u)[6]  # built from data up to step 5
    j = 1
    np.testing.assert_allclose(x[j, :3], [y[5, j], y[4, j], y[3, j]])
    np.testing.assert_allclose(x[j, 3:5], [u[5, 0], u[4, 0]])
    np.testing.assert_allclose(x[j, 9:11], [u[5, 3], u[4, 3]])


@pytest.mark.parametrize("make", [arx_model, laguerre_model])
def test_step_and_simulate_agree(make: object) -> None:
    model = make()  # type: ignore[operator]
    y, u = series(40)
    x = model.initial_state(y[0], u[0])
    manual = []
    for k in range(40):
        manual.append(model.output(x))
        x = model.step(x, y[k], u[k])
    np.testing.assert_allclose(model.simulate(y, u), np.array(manual), atol=1e-12)


@pytest.mark.parametrize("make", [arx_model, laguerre_model])
def test_predict_ahead_runs_the_model_on_its_own_output(make: object) -> None:
    model = make()  # type: ignore[operator]
    y, u = series(60)
    horizon = 5
    ahead = model.predict_ahead(y, u, horizon)
    assert np.all(np.isnan(ahead[: horizon - 1]))
    np.testing.assert_allclose(model.predict_ahead(y, u, 1), model.simulate(y, u), atol=1e-12)
    k = 30  # manual: measured state x(k-H+1), then H-1 steps on the model's own output
    x = model.states(y, u)[k - horizon + 1]
    for i in range(horizon - 1):
        x = model.step(x, model.output(x), u[k - horizon + 1 + i])
    np.testing.assert_allclose(ahead[k], model.output(x), atol=1e-12)


@pytest.mark.parametrize("make", [arx_model, laguerre_model])
def test_input_gain_is_the_two_step_sensitivity(make: object) -> None:
    model = make()  # type: ignore[operator]
    y0, u0 = np.full(N, 0.1), np.full(N, 0.01)
    du = 1e-3

    def two_steps(bump: int) -> np.ndarray:
        x = model.initial_state(y0, u0)
        u_k = u0.copy()
        if bump >= 0:
            u_k[bump] += du
        x = model.step(x, model.output(x), u_k)  # u(k) acts
        x = model.step(x, model.output(x), u0)  # model runs on its own prediction
        return model.output(x)  # yhat(k+2)

    ref = two_steps(-1)
    expected = np.array([(two_steps(j)[j] - ref[j]) / du for j in range(N)])
    np.testing.assert_allclose(model.input_gain(), expected, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.diagonal(model.markov_parameters(2)[1]), expected, rtol=1e-6)


def test_arx_markov_parameters_are_the_impulse_response() -> None:
    p = ArxParams(
        np.tile([0.5], (N, 1)), np.tile([[2.0]], (N, N, 1)) * np.eye(N)[:, :, None], np.zeros(N)
    )
    h = StateSpaceModel(p).markov_parameters(3)
    np.testing.assert_allclose(np.diagonal(h, axis1=1, axis2=2), [[2.0] * 4, [1.0] * 4, [0.5] * 4])
    assert h[0, 0, 1] == 0.0


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="zeta_a"):
        LaguerreParams(
            np.full(N, 1.0), np.zeros(N), np.zeros((N, 1)), np.zeros((N, N, 1)), np.zeros(N)
        )
    with pytest.raises(ValueError, match="b: must have shape"):
        ArxParams(np.zeros((N, 2)), np.zeros((N, 3, 2)), np.zeros(N))


# --- fuzzy corrector and predictor --------------------------------------------------------


def test_fuzzy_correction_scales_clips_and_weighs() -> None:
    fz = FuzzyCorrector([10.0] * 4, [1.0] * 4, [1.0, 2.0, 0.0, -1.0])
    table = fz.system
    e = np.array([0.005, 0.005, 0.005, 1.0])
    de = np.array([0.3, 0.3, 0.3, 5.0])
    got = fz.correction(e, de)
    base = table.evaluate(0.05, 0.3)
    np.testing.assert_allclose(got[:3], [base, 2 * base, 0.0])
    np.testing.assert_allclose(got[3], -table.evaluate(0.1, 1.0))  # clipped to the universe
    assert abs(got[3]) > 1.0
    assert list(fz.enabled) == [True, True, False, True]


def test_predictor_matches_simulate_with_and_without_fuzzy() -> None:
    model = identified()
    y, u = series(80)
    for kind in MODEL_KINDS:
        pred = model.predictor(kind)
        out = [pred.reset(y[0], u[0])]
        for k in range(79):
            out.append(pred.update(y[k], u[k]))
        np.testing.assert_allclose(np.array(out), model.simulate(y, u, kind), atol=1e-12)
    plain = model.simulate(y, u, "arx_laguerre")
    fuzzy = model.simulate(y, u, "fuzzy_arx_laguerre")
    assert np.array_equal(plain[:, [0, 3]], fuzzy[:, [0, 3]])  # alpha_F = 0 there
    assert not np.allclose(plain[:, 1], fuzzy[:, 1])


def test_fuzzy_recursion_uses_its_own_corrected_error() -> None:
    fz = FuzzyCorrector([20.0] * 4, [2.0] * 4, [0.01] * 4)
    base = np.zeros((4, N))
    y = np.array([[0.0] * 4, [0.004] * 4, [0.0] * 4, [0.0] * 4])
    out = fz.correct(base, y)
    e1 = y[1] - out[1]
    np.testing.assert_allclose(out[2], fz.correction(e1, e1 - (y[0] - out[0])))
    e2 = y[2] - out[2]
    np.testing.assert_allclose(out[3], fz.correction(e2, e2 - e1))


def test_predictor_needs_no_fuzzy() -> None:
    pred = Predictor(arx_model())
    y0 = np.ones(N)
    first = pred.reset(y0, np.zeros(N))
    assert np.allclose(pred.update(y0, np.zeros(N)), first)


# --- files --------------------------------------------------------------------------------


def test_yaml_round_trip(tmp_path: Path) -> None:
    model = identified()
    path = tmp_path / "model.yaml"
    save_model(model, path)
    text = path.read_text()
    assert "!!" not in text  # plain YAML, no numpy or python tags
    assert text.startswith("# ") and "Command: python -m sinus_fdi_observer.identify" in text
    assert "zeta_a = 0.3000" in text
    back = load_model(path)
    y, u = series(50)
    for kind in MODEL_KINDS:
        np.testing.assert_array_equal(back.simulate(y, u, kind), model.simulate(y, u, kind))
    assert back.validation == model.validation and back.meta == model.meta
    assert back.dt == 0.002
    assert model_to_mapping(back) == model_to_mapping(model)


def write_broken(tmp_path: Path, edit: object) -> Path:
    path = tmp_path / "model.yaml"
    save_model(identified(), path)
    data = yaml.safe_load(path.read_text())
    edit(data)  # type: ignore[operator]
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d.pop("arx"), "arx"),
        (lambda d: d["arx"]["orders"].pop("nb"), "arx.orders.nb"),
        (lambda d: d["arx"]["joints"]["rotation"].update(a=[1.0]), "arx.joints.rotation.a"),
        (lambda d: d["arx"]["joints"]["gripper"].update(c="x"), "arx.joints.gripper.c"),
        (lambda d: d["arx"]["joints"].pop("deflection"), "arx.joints.deflection"),
        (
            lambda d: d["arx_laguerre"]["joints"]["translation"].update(zeta_a=1.2),
            "arx_laguerre.joints.translation.zeta_a",
        ),
        (
            lambda d: d["arx_laguerre"]["joints"]["rotation"]["g_b"][0].append(0.0),
            "arx_laguerre.joints.rotation.g_b",
        ),
        (lambda d: d["fuzzy_arx_laguerre"].update(e_scale=[1, 2, 3]), "fuzzy_arx_laguerre.e_scale"),
        (
            lambda d: d["fuzzy_arx_laguerre"].update(de_scale=[1, 0, 3, 4]),
            "fuzzy_arx_laguerre.de_scale",
        ),
        (lambda d: d.update(dt=-1.0), "dt"),
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(meta=[1, 2]), "meta"),
    ],
)
def test_malformed_model_files_name_the_file_and_key(
    tmp_path: Path, edit: object, key: str
) -> None:
    path = write_broken(tmp_path, edit)
    with pytest.raises(ModelError) as info:
        load_model(path)
    assert info.value.key == key
    assert str(path) in str(info.value) and key in str(info.value)
    assert isinstance(info.value, ValueError)


def test_invalid_yaml_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("arx: [1, 2\n")
    with pytest.raises(ModelError, match="not valid YAML"):
        load_model(bad)
    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "none.yaml")
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ModelError, match="<top level>"):
        load_model(bad)


# --- the shipped model --------------------------------------------------------------------


def test_shipped_model_loads_and_its_fits_hold() -> None:
    path = default_model_path()
    assert path.is_file(), path
    model = load_model(path)
    assert model.dt == pytest.approx(0.002)
    held = model.validation["held_out"]["fits"]
    for kind in MODEL_KINDS:
        for key in ("nrmse_1", "nrmse_h"):
            values = [held[kind][key][j] for j in JOINTS]
            assert all(np.isfinite(v) and 0.0 < v < 1.0 for v in values), (kind, key, values)
    for key in ("nrmse_1", "nrmse_h"):
        for j in JOINTS:
            assert held["fuzzy_arx_laguerre"][key][j] <= held["arx_laguerre"][key][j]
    assert model.meta["source_bags"] and "identify" in model.meta["command"]
    header = path.read_text().split("\n", 1)[0]
    assert header.startswith("# ")


def test_shipped_model_runs_on_its_own_output() -> None:
    """The shipped model is stable when run on its own output for the horizon."""
    model = load_model(default_model_path())
    y0 = np.array([0.02, 0.0, 2.3, 0.5])
    u0 = np.zeros(N)
    for lin in (model.arx, model.arx_laguerre):
        x = lin.initial_state(y0, u0)
        for _ in range(25):
            x = lin.step(x, lin.output(x), u0)
        assert np.all(np.isfinite(lin.output(x)))


def test_fuzzy_predict_ahead_corrects_the_first_step_only() -> None:
    model = identified()
    y, u = series(60)
    one = model.predict_ahead(y, u, 1)
    np.testing.assert_allclose(one, model.simulate(y, u), atol=1e-12)
    plain = model.predict_ahead(y, u, 6, "arx_laguerre")
    fuzzy = model.predict_ahead(y, u, 6)
    assert np.array_equal(plain[:, [0, 3]], fuzzy[:, [0, 3]], equal_nan=True)
    # the first step's correction propagates through the model, nothing else is added
    lag = model.arx_laguerre
    corr = model.simulate(y, u) - model.simulate(y, u, "arx_laguerre")
    k, horizon = 40, 6
    x = lag.states(y, u)[k - horizon + 1]
    yh = lag.output(x) + corr[k - horizon + 1]
    for i in range(horizon - 1):
        x = lag.step(x, yh, u[k - horizon + 1 + i])
        yh = lag.output(x)
    np.testing.assert_allclose(fuzzy[k], yh, atol=1e-12)
