"""The report's and the re-analysis' pieces on small synthetic runs (no ROS graph).

Figures are judged as files: valid PNGs that decode to an image of a sensible size; the
index by the links and the summary figures it holds; the commands by exit status and
their one-line messages.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sinus_bringup import reanalyze as reanalyze_command
from sinus_bringup import report as report_command
from sinus_bringup.analysis import reanalyze
from sinus_bringup.analysis.fdi_score import JointEvents, Recording, TruthFault
from sinus_bringup.record.bag_io import TYPESTORE, BagInfo, BagWriter
from sinus_bringup.reports import report
from sinus_common import contract
from sinus_fdi_observer.settings import default_settings_path

MS = 1_000_000
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ALL_TOPICS = [t.name for t in contract.ALL_TOPICS]


def assert_png(path: Path, min_bytes: int = 10_000) -> None:
    import matplotlib.image

    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    assert len(data) > min_bytes, (path, len(data))
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 200 and image.shape[1] > 300, image.shape


def stamps(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.int64) * 2 * MS


# --- planning, naming, small computations ---------------------------------------------------


def test_every_figure_is_planned_for_a_full_bag() -> None:
    possible, skipped = report.plan_figures(ALL_TOPICS)
    assert possible == list(report.FIGURES)
    assert skipped == {}


def test_a_figure_without_its_topics_is_skipped_naming_them() -> None:
    possible, skipped = report.plan_figures([contract.MEASURED_JS.name, contract.SERVO_JF.name])
    assert possible == ["model_fit"]
    assert "/fdi/residuals" in skipped["residuals"]
    assert "/fdi/thresholds" in skipped["residuals"]
    assert "/slave/plant/measured_cp" in skipped["tip_path"]
    assert set(skipped) == set(report.FIGURES) - {"model_fit"}


def test_the_condition_picks_the_papers_figure() -> None:
    rec = Recording(
        stamps=stamps(3),
        measured=np.zeros((3, 4)),
        measured_velocity=np.zeros((3, 4)),
        measured_effort=np.zeros((3, 4)),
        plant_position=np.zeros((3, 4)),
        plant_effort=np.zeros((3, 4)),
        commands={},
        plant_commands={},
        truth=[TruthFault(0, "actuator_bias", 2, 2 * MS), TruthFault(1, "encoder_bias", 2, 2 * MS)],
        end_ns=4 * MS,
    )
    assert report.condition_of(rec) == "actuator_sensor"
    assert report.condition_of(None) == "normal"
    assert report.paper_figure("residuals", "actuator_sensor", "flc") == "Figs. 11, 17"
    assert report.paper_figure("residuals", "normal", "flc") == "Fig. 14"
    assert report.paper_figure("model_fit", "sensor", "flc") == "Fig. 9"
    assert report.paper_figure("tip_error", "actuator", "flc") == "Fig. 19"
    assert report.paper_figure("tip_error", "actuator", "adaptive") == "Figs. 22-23"
    assert report.paper_figure("tip_path", "normal", "adaptive") == "Fig. 18"


def test_moving_and_cumulative_rms() -> None:
    values = np.array([3.0, 4.0, 0.0, 0.0])
    np.testing.assert_allclose(report.moving_rms(values, 2), [3.0, np.sqrt(12.5), 2.0 * 2**0.5, 0])
    np.testing.assert_allclose(
        report.cumulative_rms(values), [3.0, np.sqrt(12.5), np.sqrt(25 / 3), np.sqrt(25 / 4)]
    )
    assert report.moving_rms(np.zeros(0), 5).size == 0


def test_contiguous_pieces_cut_where_a_command_is_missing() -> None:
    t = stamps(10)
    commands = {int(s): np.zeros(4) for k, s in enumerate(t) if k != 4}
    pieces = report.contiguous_pieces(t, commands)
    assert [list(p) for p in pieces] == [[0, 1, 2, 3], [5, 6, 7, 8, 9]]


# --- figures --------------------------------------------------------------------------------


def test_model_fit_figure(tmp_path: Path) -> None:
    n = 400
    t = stamps(n)
    y = np.column_stack([np.sin(np.arange(n) / 40.0 + j) for j in range(4)])
    predictions = {kind: y + 0.01 * (k + 1) for k, kind in enumerate(report.MODEL_KINDS)}
    predictions["arx"][:25] = np.nan  # H-step predictions start after H steps
    fits = {kind: (np.full(4, 0.2), np.full(4, 0.3)) for kind in report.MODEL_KINDS}
    path = tmp_path / "model_fit.png"
    report.figure_model_fit(path, t, y, predictions, fits, 25, "synthetic, cf. Fig. 8")
    assert_png(path)


def overlay(n: int, label: str, offset: float) -> report.Overlay:
    arrays = {
        name: np.full((n, 4), offset)
        for name in (
            "actuator_fault",
            "encoder_fault",
            "torque_sensor_fault",
            "residual_position",
            "residual_sensor",
            "residual_torque",
        )
    }
    for name in ("threshold_position", "threshold_sensor", "threshold_torque"):
        arrays[name] = np.full((n, 4), 2.0 * abs(offset) + 0.1)
    return report.Overlay(label, stamps(n), arrays)


def test_fault_estimate_and_residual_figures(tmp_path: Path) -> None:
    n = 300
    truth = {c: np.zeros((n, 4)) for c in ("actuator", "encoder", "torque_sensor")}
    truth["actuator"][150:, 2] = 0.0012
    overlays = [overlay(n, "T-S fuzzy RFLO (recorded)", 0.001), overlay(n, "FLO (replayed)", 0.002)]
    path = tmp_path / "fault_estimates.png"
    report.figure_fault_estimates(path, stamps(n), truth, overlays, [2], {2: [0.3]}, "synthetic")
    assert_png(path)
    events = [JointEvents() for _ in range(4)]
    events[2] = JointEvents([301 * MS], 305 * MS, "actuator")
    path = tmp_path / "residuals.png"
    report.figure_residuals(path, overlays, events, {2: [0.3]}, "synthetic")
    assert_png(path)
    path = tmp_path / "residuals_unmarked.png"
    report.figure_residuals(path, overlays, None, {}, "synthetic, no /diagnostics")
    assert_png(path)


def test_tip_figures(tmp_path: Path) -> None:
    n = 500
    s = np.linspace(0.0, 1.0, n)
    desired = np.column_stack([0.04 + 0.02 * s, 0.001 * np.sin(6 * s), 0.001 * np.cos(6 * s)])
    actual = desired + 1e-4 * np.sin(np.arange(n) / 10.0)[:, None]
    report.figure_tip_path(tmp_path / "tip_path.png", stamps(n), actual, desired, "synthetic")
    assert_png(tmp_path / "tip_path.png")
    error = np.linalg.norm(actual - desired, axis=1)
    report.figure_tip_error(tmp_path / "tip_error.png", stamps(n), error, [0.5], "synthetic")
    assert_png(tmp_path / "tip_error.png")
    rows = [
        ("normal / adaptive, seed 0", "adaptive", {"min": 0.0, "mean": 0.05, "max": 0.14}),
        ("actuator / flc, seed 0", "flc", {"min": 0.0, "mean": 5.0, "max": 8.0}),
        ("actuator / oflc, seed 0", "oflc", {"min": 0.0, "mean": 0.07, "max": 0.8}),
    ]
    report.figure_tip_error_bars(tmp_path / "bars.png", rows)
    assert_png(tmp_path / "bars.png")


# --- the index ------------------------------------------------------------------------------


def test_index_links_every_figure_and_shows_the_summary(tmp_path: Path) -> None:
    info = BagInfo(path=tmp_path / "run" / "bag", mcap_path=tmp_path / "run" / "bag" / "b.mcap")
    summary = {
        "scenario": "actuator",
        "controller": "oflc",
        "observer": "ts_rflo",
        "mode": "lockstep",
        "seed": 3,
        "duration_s": 3.0,
        "steps": 1500,
        "rate_hz": 500.0,
        "tip_error_mm": {"min": 0.0, "mean": 0.0691, "max": 0.8, "rms": 0.12},
        "messages": {"/clock": 1501},
        "lost": 0,
        "false_alarms": 0,
        "faults": [
            {
                "kind": "actuator_bias",
                "joint": "deflection",
                "onset_s": 1.0,
                "detected_s": 1.002,
                "detection_delay_ms": 2.0,
                "identified_as": "actuator",
                "identified_joint": "deflection",
                "identified_correctly": True,
            }
        ],
    }
    data = report.RunData(tmp_path / "run", info.path, info, summary)
    rep = report.RunReport(
        data,
        "run01_run",
        figures={"residuals": "run01_run/residuals.png", "tip_error": "run01_run/tip_error.png"},
        papers={"residuals": "Figs. 12, 15"},
        skipped={"model_fit": "the bag has no /slave/servo_jf"},
    )
    text = report.index_html(
        [rep], {"tip_error_bars": "tip_error_bars.png"}, {"runs in tip_error_bars": "none"}
    )
    for rel in ("tip_error_bars.png", "run01_run/residuals.png", "run01_run/tip_error.png"):
        assert f"src='{rel}'" in text
    assert "actuator / oflc / ts_rflo, seed 3" in text
    assert "0.000 / 0.069 / 0.800" in text
    assert "actuator_bias" in text and "deflection" in text
    assert "Skipped model_fit: the bag has no /slave/servo_jf" in text
    assert "Figs. 12, 15" in text
    assert "http" not in text  # self-contained: nothing fetched from elsewhere


# --- small bags through the commands ----------------------------------------------------------


def pose_cdr(t_ns: int, x: float) -> bytes:
    header = TYPESTORE.types["std_msgs/msg/Header"]
    stamp = TYPESTORE.types["builtin_interfaces/msg/Time"]
    pose_stamped = TYPESTORE.types["geometry_msgs/msg/PoseStamped"]
    pose = TYPESTORE.types["geometry_msgs/msg/Pose"]
    point = TYPESTORE.types["geometry_msgs/msg/Point"]
    quat = TYPESTORE.types["geometry_msgs/msg/Quaternion"]
    msg = pose_stamped(
        header=header(stamp=stamp(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="slave_base"),
        pose=pose(position=point(x=x, y=0.0, z=0.0), orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)),
    )
    return bytes(TYPESTORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def tip_only_run(root: Path, n: int = 200) -> Path:
    """A run directory whose bag holds only the tip and its setpoint (and a summary)."""
    run = root / "tip_only"
    run.mkdir(parents=True)
    with BagWriter(run / "bag") as writer:
        for topic in (contract.PLANT_MEASURED_CP, contract.MASTER_SETPOINT_CP):
            writer.add_topic(topic.name, topic.msgtype, [topic.qos])
        for k in range(n):
            t = k * 2 * MS
            writer.write(contract.MASTER_SETPOINT_CP.name, t, pose_cdr(t, 0.04 + 1e-5 * k))
            writer.write(contract.PLANT_MEASURED_CP.name, t, pose_cdr(t, 0.04 + 1e-5 * k + 1e-4))
    (run / "summary.json").write_text(json.dumps({"scenario": "normal", "controller": "flc"}))
    return run


def test_a_tip_only_bag_gives_the_tip_figures_and_says_what_was_skipped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tip_only_run(tmp_path)
    out = tmp_path / "report"
    assert report_command.main([str(run), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "skipped model_fit (the bag has no /slave/measured_js, /slave/servo_jf)" in stdout
    assert f"index: {out / 'index.html'}" in stdout
    for rel in (
        "run01_tip_only/tip_path.png",
        "run01_tip_only/tip_error.png",
        "tip_error_bars.png",
    ):
        assert_png(out / rel)
    assert not (out / "run01_tip_only" / "model_fit.png").exists()
    text = (out / "index.html").read_text()
    assert "Skipped residuals: the bag has no /fdi/residuals, /fdi/thresholds." in text
    assert "0.100 / 0.100 / 0.100" in text  # the tip is 0.1 mm off all along (from the bag)


def test_the_commands_refuse_a_bag_without_their_topics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tip_only_run(tmp_path)
    assert reanalyze_command.main([str(run), "--out", str(tmp_path / "re")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "lacks topics /slave/measured_js, /slave/servo_jf" in err
    assert not (tmp_path / "re").exists()
    empty = tmp_path / "clock_only"
    with BagWriter(empty / "bag") as writer:
        writer.add_topic(contract.CLOCK.name, contract.CLOCK.msgtype, [contract.CLOCK.qos])
    assert report_command.main([str(empty), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "none of the figures can be drawn" in err


def test_the_commands_refuse_what_is_not_a_bag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "notes.txt").write_text("not a bag\n")
    for main in (reanalyze_command.main, report_command.main):
        assert main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(tmp_path) in err and "not a bag" in err


# --- the re-analysis' parameters ----------------------------------------------------------------


def write_params(run: Path, **diagnosis: str) -> None:
    run.mkdir(parents=True, exist_ok=True)
    params = {
        "diagnosis": {"ros__parameters": {"use_sim_time": True, **diagnosis}},
        "plant": {"ros__parameters": {"seed": 7}},
    }
    import yaml

    (run / "params.yaml").write_text(yaml.safe_dump(params))


def test_recorded_parameters_are_the_default_and_options_override_them(tmp_path: Path) -> None:
    run = tmp_path / "run"
    write_params(run, observer="rflo")
    setup, recorded = reanalyze.resolve_setup(run, None, None)
    assert (setup.observer, recorded) == ("rflo", "rflo")
    assert setup.settings_file == default_settings_path()
    assert "params.yaml" in setup.source
    setup, recorded = reanalyze.resolve_setup(run, "gmo", default_settings_path())
    assert (setup.observer, recorded) == ("gmo", "rflo")
    assert "diagnosis settings file" in setup.source
    other = tmp_path / "other.yaml"
    other.write_text(
        "/**:\n  ros__parameters:\n    observer: flo\n"
        f"    settings_file: {default_settings_path()}\n"
    )
    setup, _ = reanalyze.resolve_setup(run, None, other)
    assert setup.observer == "flo"
    assert "ROS parameter file" in setup.source


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a: [1,\n", "not valid YAML"),
        ("diagnosis:\n  ros__parameters:\n    observer: kalman\n", "diagnosis.observer"),
        ("dt: 0.002\nnot_a_setting: 1\n", "unknown key 'not_a_setting'"),
        ("- 1\n- 2\n", "expected a mapping"),
    ],
)
def test_a_bad_parameter_file_is_named_in_one_line(tmp_path: Path, text: str, message: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ValueError) as info:
        reanalyze.resolve_setup(tmp_path, None, bad)
    line = reanalyze.error_line(info.value)
    assert str(bad) in line and message in line and "\n" not in line


def test_the_comparison_with_the_recorded_streams() -> None:
    t = stamps(4)
    arrays = {"stamps": t, "residual_position": np.ones((4, 4))}
    recorded = {
        "residual_position": {int(s): np.ones(4) for s in t[1:]},
        "position": {},
    }
    same = reanalyze.compare_with_recorded(arrays | {"position": np.zeros((4, 4))}, recorded)
    assert same["reproduced"] is True
    assert same["compared_steps"] == {"residual_position": 3, "position": 0}
    recorded["residual_position"][int(t[2])] = np.full(4, 1.0 + 1e-6)
    differs = reanalyze.compare_with_recorded(arrays | {"position": np.zeros((4, 4))}, recorded)
    assert differs["reproduced"] is False
    assert differs["max_abs_difference"]["residual_position"] == pytest.approx(1e-6)
