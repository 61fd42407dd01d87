"""Identification core (least squares, Laguerre banks, pole search, fuzzy corrector) and
the identify command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from sinus_common.testing import joint_state_cdr
from sinus_fdi_observer import identification as idn
from sinus_fdi_observer import identify as cmd
from sinus_fdi_observer.model import (
    ArxParams,
    LaguerreParams,
    StateSpaceModel,
    laguerre_state_matrices,
    load_model,
)

N = 4

# A known, stable MISO ARX per joint (na = 2, nb = 2): poles 0.75 +- 0.37i.
A_TRUE = np.array([[1.5, -0.7], [1.4, -0.6], [1.2, -0.5], [1.6, -0.8]])
C_TRUE = np.array([0.01, -0.02, 0.03, 0.0])


def b_true() -> np.ndarray:
    rng = np.random.default_rng(5)
    b = rng.uniform(-0.05, 0.05, (N, N, 2))
    for j in range(N):
        b[j, j] = [0.2, 0.1]  # each joint mostly driven by its own motor
    return b


def simulate_arx(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    noise: np.ndarray | None = None,
) -> np.ndarray:
    """y(k+1) = sum a y(k-i) + sum b u(k-i) + c (+ noise(k+1)), history = 0 before k = 0."""
    t_len = u.shape[0]
    na, nb = a.shape[1], b.shape[2]
    y = np.zeros((t_len, N))
    for k in range(t_len - 1):
        acc = c.copy()
        for i in range(na):
            if k - i >= 0:
                acc += a[:, i] * y[k - i]
        for i in range(nb):
            if k - i >= 0:
                acc += b[:, :, i] @ u[k - i]
        y[k + 1] = acc + (0.0 if noise is None else noise[k + 1])
    return y


def arx_data(t_len: int = 6000, noise_std: float = 0.0, seed: int = 1) -> idn.Segment:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((t_len, N))
    noise = noise_std * rng.standard_normal((t_len, N)) if noise_std else None
    return idn.Segment(simulate_arx(A_TRUE, b_true(), C_TRUE, u, noise), u, "synthetic")


def splits_of(seg: idn.Segment, fraction: float = 0.3) -> list[idn.SplitSegment]:
    return idn.split_segments([seg], fraction, skip=50, warmup=50)


# --- data handling ------------------------------------------------------------------------


def test_streams_pair_by_stamp_and_split_at_gaps() -> None:
    dt = 2_000_000
    ts = np.arange(10) * dt
    y = np.arange(40.0).reshape(10, 4)
    tc = np.delete(ts, 6)  # command of step 6 missing -> two segments
    u = -np.delete(y, 6, axis=0)
    segs = idn.segments_from_streams(ts, y, tc, u, dt, "x")
    assert [len(s) for s in segs] == [6, 3]
    assert np.array_equal(segs[1].y[0], y[7]) and np.array_equal(segs[1].u[0], -y[7])


def test_split_keeps_training_before_validation() -> None:
    seg = idn.Segment(np.zeros((1000, 4)), np.zeros((1000, 4)))
    (sp,) = idn.split_segments([seg], 0.25, skip=100, warmup=20)
    assert len(sp.segment) == 900
    assert (sp.start, sp.split) == (20, 20 + 660)
    assert sp.val_rows() == slice(680, 900)


# --- least squares ------------------------------------------------------------------------


def test_least_squares_recovers_arx_exactly_without_noise() -> None:
    params, fit = idn.fit_arx(splits_of(arx_data()), 2, 2)
    np.testing.assert_allclose(params.a, A_TRUE, atol=1e-9)
    np.testing.assert_allclose(params.b, b_true(), atol=1e-9)
    np.testing.assert_allclose(params.c, C_TRUE, atol=1e-9)
    assert np.all(fit.nrmse_1 < 1e-6) and np.all(fit.nrmse_h < 1e-6)


def test_least_squares_recovers_arx_closely_with_noise() -> None:
    params, fit = idn.fit_arx(splits_of(arx_data(40000, noise_std=0.05)), 2, 2)
    np.testing.assert_allclose(params.a, A_TRUE, atol=0.01)
    np.testing.assert_allclose(params.b, b_true(), atol=0.005)
    np.testing.assert_allclose(params.c, C_TRUE, atol=0.005)
    assert np.all(fit.nrmse_1 > 0.01)  # the noise is there, and seen


def test_least_squares_is_scale_invariant() -> None:
    """Torques in N*m (1e-3) or in units of 1: the same model, scaled."""
    seg = arx_data(3000)
    small = idn.Segment(seg.y, seg.u * 1e-3)
    p1, _ = idn.fit_arx(splits_of(seg), 2, 2)
    p2, _ = idn.fit_arx(splits_of(small), 2, 2)
    np.testing.assert_allclose(p2.b * 1e-3, p1.b, rtol=1e-7, atol=1e-12)


def test_order_selection_prefers_the_true_orders() -> None:
    seg = arx_data(6000, noise_std=0.01)
    best, scores = idn.select_arx_orders(splits_of(seg), [(1, 1), (1, 2), (2, 1), (2, 2), (3, 3)])
    assert best == (2, 2)
    assert scores[(1, 1)] > scores[(2, 2)]


# --- Laguerre banks -----------------------------------------------------------------------


def laguerre_tf(zeta: float, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) in powers of z^-1 of L_i(z) = sqrt(1-z^2)/(z-zeta) ((1-zeta z)/(z-zeta))^i."""
    b = np.array([0.0, np.sqrt(1.0 - zeta**2)])
    a = np.array([1.0, -zeta])
    for _ in range(i):
        b = np.convolve(b, [-zeta, 1.0])
        a = np.convolve(a, [1.0, -zeta])
    return b, a


@pytest.mark.parametrize("zeta", [0.0, 0.3, 0.85])
def test_laguerre_bank_matches_lfilter_of_the_transfer_functions(zeta: float) -> None:
    rng = np.random.default_rng(2)
    v = rng.standard_normal(400)
    v[0] = 0.0  # steady state of 0 = zero initial conditions
    bank = idn.laguerre_bank(v, zeta, 5)
    for i in range(5):
        b, a = laguerre_tf(zeta, i)
        np.testing.assert_allclose(bank[:, i], signal.lfilter(b, a, v), atol=1e-12)


def test_laguerre_bank_matches_the_state_recursion_and_starts_steady() -> None:
    zeta, n = 0.7, 4
    rng = np.random.default_rng(3)
    v = 2.0 + rng.standard_normal(300)
    a_l, b_l = laguerre_state_matrices(zeta, n)
    x = np.linalg.solve(np.eye(n) - a_l, b_l * v[0])  # steady state of v[0]
    rows = []
    for k in range(v.size):
        rows.append(x)
        x = a_l @ x + b_l * v[k]
    np.testing.assert_allclose(idn.laguerre_bank(v, zeta, n), np.array(rows), atol=1e-12)
    const = idn.laguerre_bank(np.full(50, 2.0), zeta, n)
    np.testing.assert_allclose(const, np.sqrt((1 + zeta) / (1 - zeta)) * 2.0, atol=1e-12)


def test_laguerre_bank_of_several_inputs_filters_each_column() -> None:
    rng = np.random.default_rng(4)
    v = rng.standard_normal((200, 3))
    bank = idn.laguerre_bank(v, 0.5, 3)
    assert bank.shape == (200, 3, 3)
    for m in range(3):
        np.testing.assert_allclose(bank[:, m, :], idn.laguerre_bank(v[:, m], 0.5, 3))


# --- regression == runtime form -----------------------------------------------------------


def random_series(t_len: int = 500, seed: int = 8) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal((t_len, N)).cumsum(axis=0) * 0.01, rng.standard_normal((t_len, N))


def test_runtime_form_reproduces_the_arx_regression() -> None:
    rng = np.random.default_rng(9)
    p = ArxParams(rng.normal(size=(N, 3)), rng.normal(size=(N, N, 2)), rng.normal(size=N))
    y, u = random_series()
    model = StateSpaceModel(p)
    predicted = model.simulate(y, u)
    for j in range(N):
        phi = idn.arx_regressors(y[:, j], u, 3, 2)
        theta = np.concatenate([p.a[j], p.b[j].reshape(-1)])
        np.testing.assert_allclose(predicted[:, j], phi @ theta + p.c[j], atol=1e-10)


def test_runtime_form_reproduces_the_laguerre_regression() -> None:
    rng = np.random.default_rng(10)
    p = LaguerreParams(
        np.array([0.2, 0.5, 0.8, 0.95]),
        np.array([0.9, 0.1, 0.6, 0.0]),
        rng.normal(size=(N, 3)),
        rng.normal(size=(N, N, 2)),
        rng.normal(size=N),
    )
    y, u = random_series()
    model = StateSpaceModel(p)
    predicted = model.simulate(y, u)
    for j in range(N):
        phi = idn.laguerre_regressors(y[:, j], u, p.zeta_a[j], p.zeta_b[j], 3, 2)
        theta = np.concatenate([p.g_a[j], p.g_b[j].reshape(-1)])
        np.testing.assert_allclose(predicted[:, j], phi @ theta + p.c[j], atol=1e-9)


def test_fast_held_out_fit_equals_the_runtime_evaluation() -> None:
    seg = arx_data(3000, noise_std=0.05)
    splits = splits_of(seg)
    params, fast = idn.fit_laguerre(splits, 2, 2, poles=(np.full(N, 0.4), np.full(N, 0.6)))
    slow = idn.evaluate(StateSpaceModel(params), splits)
    np.testing.assert_allclose(fast.nrmse_1, slow.nrmse_1, rtol=1e-9)
    np.testing.assert_allclose(fast.nrmse_h, slow.nrmse_h, rtol=1e-9)


# --- pole optimisation --------------------------------------------------------------------


def laguerre_system_data(zeta_a: float, zeta_b: float, t_len: int = 4000) -> idn.Segment:
    """Data of an ARX-Laguerre system with known poles, run on its own output."""
    rng = np.random.default_rng(11)
    g_a = np.tile([0.5, -0.2], (N, 1))
    g_b = rng.uniform(-0.1, 0.1, (N, N, 2))
    for j in range(N):
        g_b[j, j] = [0.8, 0.3]
    model = StateSpaceModel(
        LaguerreParams(np.full(N, zeta_a), np.full(N, zeta_b), g_a, g_b, np.zeros(N))
    )
    closed = model.A + model.B_y[:, :, None] * model.C[:, None, :]
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 0.99  # the system is stable
    u = rng.standard_normal((t_len, N))
    y = np.zeros((t_len, N))
    x = model.initial_state(y[0], u[0])
    for k in range(t_len):
        y[k] = model.output(x)
        x = model.step(x, y[k], u[k])
    return idn.Segment(y, u, "laguerre system")


def test_pole_optimisation_finds_the_known_poles() -> None:
    zeta_a, zeta_b = 0.62, 0.77  # on no grid point: the bounded refinement must find them
    splits = splits_of(laguerre_system_data(zeta_a, zeta_b))
    for j in (0, 2):
        za, zb, crit = idn.optimise_poles(splits, j, 2, 2)
        assert za == pytest.approx(zeta_a, abs=2e-3)
        assert zb == pytest.approx(zeta_b, abs=2e-3)
        assert crit < 1e-4


def test_pole_optimisation_stays_inside_the_bounds() -> None:
    splits = splits_of(arx_data(2000, noise_std=0.1))
    search = idn.PoleSearch(pole_min=0.2, pole_max=0.6, grid=(0.0, 0.5, 0.99))
    za, zb, _ = idn.optimise_poles(splits, 1, 2, 1, search=search)
    assert 0.2 <= za <= 0.6 and 0.2 <= zb <= 0.6


# --- fuzzy corrector ----------------------------------------------------------------------


def ma_noise_data(t_len: int, ma: float, seed: int = 12) -> tuple[StateSpaceModel, idn.Segment]:
    """A known ARX base model and data whose one-step error is MA(1): predictable."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((t_len, N))
    w = 0.05 * rng.standard_normal((t_len, N))
    noise = w.copy()
    noise[1:] += ma * w[:-1]
    y = simulate_arx(A_TRUE, b_true(), C_TRUE, u, noise)
    return StateSpaceModel(ArxParams(A_TRUE, b_true(), C_TRUE)), idn.Segment(y, u)


def test_fuzzy_corrector_improves_a_predictable_error() -> None:
    base, seg = ma_noise_data(8000, 0.9)
    splits = splits_of(seg)
    fit = idn.fit_fuzzy(base, splits)
    assert np.all(fit.corrector.alpha_f != 0.0)
    before = idn.evaluate(base, splits)
    after = idn.evaluate(base, splits, fuzzy=fit.corrector)
    assert np.all(after.nrmse_1 < 0.97 * before.nrmse_1)


def test_fuzzy_corrector_never_makes_the_held_out_fit_worse() -> None:
    base, seg = ma_noise_data(4000, 0.0)  # white error: nothing to gain
    splits = splits_of(seg)
    fit = idn.fit_fuzzy(base, splits)
    before = idn.evaluate(base, splits)
    after = idn.evaluate(base, splits, fuzzy=fit.corrector)
    assert np.all(after.nrmse_1 <= before.nrmse_1)
    assert np.all(after.nrmse_h <= before.nrmse_h)
    off = [j for j in range(N) if fit.corrector.alpha_f[j] == 0.0]
    assert set(fit.disabled_reason) == {
        ("translation", "rotation", "deflection", "gripper")[j] for j in off
    }


def test_fuzzy_surface_matches_the_engine() -> None:
    surface = idn.FuzzySurface()
    rng = np.random.default_rng(13)
    e = rng.uniform(-0.12, 0.12, 200)
    de = rng.uniform(-1.2, 1.2, 200)
    from sinus_fdi_observer.fuzzy import table3_system

    exact = table3_system().evaluate(np.clip(e, -0.1, 0.1), np.clip(de, -1.0, 1.0))
    np.testing.assert_allclose(surface(e, de), exact, atol=0.05)


# --- the whole identification -------------------------------------------------------------

SMALL = idn.IdentifyOptions(
    dt=0.002,
    skip_s=0.1,
    warmup_s=0.1,
    arx_candidates=((1, 1), (2, 2)),
    laguerre_candidates=((2, 2),),
    search=idn.PoleSearch(grid=(0.2, 0.6), max_evaluations=10),
)


def test_identify_end_to_end_on_synthetic_data() -> None:
    messages: list[str] = []
    result = idn.identify([arx_data(3000, noise_std=0.01)], SMALL, messages.append)
    model = result.model
    assert model.arx.orders == (2, 2)
    held = model.validation["held_out"]["fits"]
    for kind in ("arx", "arx_laguerre", "fuzzy_arx_laguerre"):
        for key in ("nrmse_1", "nrmse_h"):
            assert all(np.isfinite(v) and v < 1.0 for v in held[kind][key].values())
    assert any("ARX-Laguerre poles" in m for m in messages)


def test_identify_rejects_too_few_samples() -> None:
    with pytest.raises(idn.IdentificationError, match="too few samples"):
        idn.identify([arx_data(300)], SMALL)


def test_identify_rejects_a_constant_torque() -> None:
    seg = arx_data(3000)
    u = seg.u.copy()
    u[:, 2] = 0.5
    with pytest.raises(idn.IdentificationError, match="deflection"):
        idn.identify([idn.Segment(seg.y, u)], SMALL)


# --- the command --------------------------------------------------------------------------


def write_bag(
    path: Path, seg: idn.Segment, topics: tuple[str, ...] = (cmd.MEASURED_JS, cmd.SERVO_JF)
) -> None:
    """A rosbag2 (MCAP) of the segment at 500 Hz: encoder readings and commands."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {
            topic: writer.add_connection(topic, "sensor_msgs/msg/JointState", typestore=typestore)
            for topic in topics
        }
        for k in range(len(seg)):
            t_ns = k * 2_000_000
            if cmd.MEASURED_JS in topics:
                cdr = joint_state_cdr(t_ns, seg.y[k], effort=seg.u[k] * 0)
                writer.write(connections[cmd.MEASURED_JS], t_ns, cdr)
            if cmd.SERVO_JF in topics:
                cdr = joint_state_cdr(t_ns, np.zeros(0), effort=seg.u[k])
                writer.write(connections[cmd.SERVO_JF], t_ns, cdr)


def test_identify_command_writes_a_loadable_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seg = arx_data(2500, noise_std=0.01)
    write_bag(tmp_path / "train", seg)
    write_bag(tmp_path / "other", arx_data(1500, noise_std=0.01, seed=4))
    out = tmp_path / "model.yaml"
    status = cmd.main(
        [
            str(tmp_path / "train"),
            "--out",
            str(out),
            "--orders",
            "arx=2,2",
            "laguerre=2,2",
            "--skip",
            "0.1",
            "--evaluate",
            str(tmp_path / "other"),
            "--quiet",
        ]
    )
    assert status == 0
    model = load_model(out)
    assert model.arx.orders == (2, 2) and model.arx_laguerre.orders == (2, 2)
    np.testing.assert_allclose(model.arx.params.a, A_TRUE, atol=0.02)
    assert model.meta["source_bags"] == [str(tmp_path / "train")]
    assert len(model.validation["transfer"]) == 1
    text = out.read_text()
    assert text.startswith("# ") and "Command: python -m sinus_fdi_observer.identify" in text
    printed = capsys.readouterr().out
    assert "nrmse_h" in printed and "zeta_a" in printed


def test_identify_command_missing_bag_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = cmd.main([str(tmp_path / "nope"), "--out", str(tmp_path / "m.yaml")])
    assert status == 2
    err = capsys.readouterr().err
    assert "no such bag" in err and "nope" in err and "Traceback" not in err
    assert not (tmp_path / "m.yaml").exists()


def test_identify_command_bag_without_commands_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_bag(tmp_path / "bag", arx_data(300), topics=(cmd.MEASURED_JS,))
    assert cmd.main([str(tmp_path / "bag"), "--out", str(tmp_path / "m.yaml")]) == 2
    assert "/slave/servo_jf" in capsys.readouterr().err


def test_identify_command_too_few_samples_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_bag(tmp_path / "bag", arx_data(200))
    assert cmd.main([str(tmp_path / "bag"), "--out", str(tmp_path / "m.yaml"), "--quiet"]) == 2
    assert "too few samples" in capsys.readouterr().err


def test_identify_module_reports_one_line_without_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sinus_fdi_observer.identify",
            str(tmp_path / "missing"),
            "--out",
            str(tmp_path / "m.yaml"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no such bag" in proc.stderr
