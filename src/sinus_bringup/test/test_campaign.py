"""Campaign files: validation (one line naming the field), reproducible sampling, the
relative magnitudes, the table's rows and round trip, the summary and the figures."""

from __future__ import annotations

import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from sinus_bringup.campaign import execute, figures, plan, spec, summary, table
from sinus_robot_sim.faults import KINDS, STUCK_KINDS

REPO = Path(__file__).resolve().parents[3]
SHIPPED = REPO / "campaigns"
REF = plan.JointReference(max_torque=(0.016, 0.008, 0.004, 0.004), travel=(0.04, 6.0, 4.5, 1.0))

BASE = """
name: t
seed: 3
samples: 20
healthy: 2
duration_s: 5.0
controller: [flc, oflc, adaptive]
observer: [ts_rflo, gmo]
seed_range: {low: 0, high: 50}
threshold_scale: {low: 0.5, high: 2.0}
faults:
  count: [1, 2]
  kind: all
  joint: all
  profile: [abrupt, incipient, intermittent]
  onset_s: {low: 0.5, high: 4.5}
  magnitude:
    actuator_loss: {low: 0.1, high: 0.9}
    actuator_bias: {low: 0.01, high: 0.5, scale: log, sign: both}
    actuator_stuck: 0.25
    actuator_drift: {low: 0.01, high: 0.1, scale: log}
    encoder_bias: [0.001, 0.01]
    encoder_drift: {low: 0.001, high: 0.01, scale: log}
    encoder_scale: {low: -0.2, high: 0.2}
    encoder_noise: {low: 0.0001, high: 0.001, scale: log}
    torque_bias: {low: 0.1, high: 1.0, scale: log, sign: negative}
    torque_noise: 0.05
"""


def parsed(text: str = BASE) -> spec.Campaign:
    return spec.parse(text, "c.yaml")


def test_shipped_campaigns_validate_and_the_broad_one_covers_everything() -> None:
    for name in ("smoke", "paper", "broad"):
        spec.load(SHIPPED / f"{name}.yaml")
    broad = plan.build(spec.load(SHIPPED / "broad.yaml"))
    assert len(broad) >= 2000
    faults = [f for p in broad for f in p.faults]
    assert {f.kind for f in faults} == set(KINDS)
    assert {f.joint for f in faults} == {"translation", "rotation", "deflection", "gripper"}
    assert {f.profile for f in faults} == {"abrupt", "incipient", "intermittent"}
    assert {p.controller for p in broad} == {"flc", "oflc", "adaptive"}
    onsets = sorted(f.onset_s for f in faults)
    assert onsets[0] < 1.0 and onsets[-1] > 19.0  # over the whole 20 s manoeuvre
    assert any(len(p.faults) == 2 for p in broad) and any(p.healthy for p in broad)


def test_same_file_and_seed_give_the_same_runs_another_seed_others() -> None:
    a = plan.build(parsed(), REF)
    b = plan.build(parsed(), REF)
    assert [p.to_dict() for p in a] == [p.to_dict() for p in b]
    assert plan.plan_hash(a) == plan.plan_hash(b)
    c = plan.build(parsed(BASE.replace("seed: 3", "seed: 4")), REF)
    assert plan.plan_hash(c) != plan.plan_hash(a)
    assert len(a) == 22 and sum(p.healthy for p in a) == 2


def test_sampled_values_stay_in_their_ranges_and_the_profiles_fit_the_kinds() -> None:
    plans = plan.build(parsed(), REF)
    for p in plans:
        assert p.controller in ("flc", "oflc", "adaptive") and p.observer in ("ts_rflo", "gmo")
        assert 0 <= p.seed <= 50 and 0.5 <= p.threshold_scale <= 2.0
        for f in p.faults:
            assert 0.5 <= f.onset_s <= 4.5
            assert not (f.profile == "incipient" and f.kind in STUCK_KINDS)
            assert (f.ramp_s is not None) == (f.profile == "incipient")
            assert (f.on_s is not None) == (f.profile == "intermittent")
    rels = {f.kind: [] for p in plans for f in p.faults}  # type: dict[str, list[float]]
    for p in plans:
        for f in p.faults:
            if f.magnitude_rel is not None:
                rels[f.kind].append(f.magnitude_rel)
    assert all(-1.0 <= v <= -0.1 for v in rels.get("torque_bias", []))
    assert all(v == 0.25 for v in rels.get("actuator_stuck", []))
    assert all(v in (0.001, 0.01) for v in rels.get("encoder_bias", []))


def test_magnitudes_are_relative_to_the_joint() -> None:
    plans = plan.build(parsed(), REF)
    joints = ["translation", "rotation", "deflection", "gripper"]
    seen = set()
    for p in plans:
        for f in p.faults:
            j = joints.index(f.joint)
            what = plan.REFERENCE[f.kind][0]
            if f.magnitude_rel is None:
                assert f.magnitude is None and what == "none"
                continue
            scale = {"max_torque": REF.max_torque[j], "travel": REF.travel[j], "one": 1.0}[what]
            assert f.magnitude == pytest.approx(f.magnitude_rel * scale, rel=1e-12)
            seen.add(what)
    assert seen == {"max_torque", "travel", "one"}


def test_log_ranges_draw_log_uniformly() -> None:
    text = BASE.replace("samples: 20", "samples: 400").replace("kind: all", "kind: [actuator_bias]")
    rels = [abs(f.magnitude_rel) for p in plan.build(parsed(text), REF) for f in p.faults]
    logs = [math.log10(v) for v in rels]
    # log10 of 0.01..0.5: uniform on [-2, -0.301]; half the draws below the middle -1.15
    below = sum(v < (-2.0 - 0.30103) / 2 for v in logs) / len(logs)
    assert 0.4 < below < 0.6
    assert min(rels) >= 0.01 and max(rels) <= 0.5


def test_grid_crosses_every_sample_with_every_combination() -> None:
    text = BASE.replace("samples: 20", "samples: 3") + "grid: [controller, kind]\n"
    plans = plan.build(parsed(text), REF)
    sampled = [p for p in plans if not p.healthy]
    # 3 samples x 3 controllers x 12 kinds (no profile clash: profile is sampled)
    assert len(sampled) == 3 * 3 * len(KINDS)
    for i in range(3):
        mine = [p for p in sampled if p.sample == i]
        assert {(p.controller, p.faults[0].kind) for p in mine} == {
            (c, k) for c in ("flc", "oflc", "adaptive") for k in KINDS
        }
        # paired: the combinations of a sample share its draws (onset, seed, scale)
        assert len({p.faults[0].onset_s for p in mine}) == 1
        assert len({p.seed for p in mine}) == 1
    # healthy samples cross the run axes only
    assert len([p for p in plans if p.healthy]) == 2 * 3
    unpaired = plan.build(parsed(text + "paired: false\n"), REF)
    assert len({p.faults[0].onset_s for p in unpaired if p.sample == 0 and p.faults}) > 1


def test_gridding_an_axis_changes_no_other_draw() -> None:
    plain = plan.build(parsed(BASE.replace("observer: [ts_rflo, gmo]", "observer: [gmo]")), REF)
    gridded = plan.build(parsed(BASE + "grid: [observer]\n"), REF)
    gmo = [p for p in gridded if p.observer == "gmo"]
    assert [(p.seed, p.faults) for p in gmo] == [(p.seed, p.faults) for p in plain]


def test_incipient_stuck_combinations_of_a_grid_are_left_out() -> None:
    text = (
        BASE.replace("samples: 20", "samples: 1").replace("healthy: 2", "healthy: 0")
        + "grid: [kind, profile]\n"
    )
    plans = plan.build(parsed(text), REF)
    assert len(plans) == 3 * len(KINDS) - len(STUCK_KINDS)


def test_scenarios_give_the_catalogue_s_faults() -> None:
    plans = plan.build(spec.load(SHIPPED / "paper.yaml"))
    assert len(plans) == 4 * 3 * 10
    sensor = next(p for p in plans if p.scenario == "sensor")
    (f,) = sensor.faults
    assert (f.kind, f.joint, f.onset_s, f.magnitude) == ("encoder_bias", "deflection", 1.0, 0.04)
    assert f.magnitude_rel == pytest.approx(0.04 / plan.default_reference().travel[2])
    assert all(p.healthy for p in plans if p.scenario == "normal")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("name: t\n", ""), r"c\.yaml: name: missing"),
        (("seed: 3", "seed: -1"), r"c\.yaml: seed: must be >= 0"),
        (("duration_s: 5.0", "duration_s: 0"), r"c\.yaml: duration_s: must be > 0"),
        (("samples: 20", "samples: 20\nsample: 3"), r"c\.yaml: sample: unknown field"),
        (("[flc, oflc, adaptive]", "[flc, pid]"), r"c\.yaml: controller\[1\]: 'pid' is not"),
        (("kind: all", "kind: [actuator_bais]"), r"faults\.kind\[0\]: 'actuator_bais'"),
        (("joint: all", "joint: elbow"), r"c\.yaml: faults\.joint: 'elbow' is not one of"),
        (("high: 4.5}", "high: 5.0}"), r"faults\.onset_s: must lie in \[0, duration_s"),
        (
            ("actuator_drift: {low: 0.01,", "actuator_drift: {low: 0.0,"),
            r"faults\.magnitude\.actuator_drift\.low: must be > 0 with scale log",
        ),
        (
            ("    torque_noise: 0.05\n", ""),
            r"faults\.magnitude\.torque_noise: missing \(kind torque_noise is sampled",
        ),
        (
            ("actuator_loss: {low: 0.1, high: 0.9}", "actuator_loss: {low: 0.1, high: 1.5}"),
            r"faults\.magnitude\.actuator_loss: 1\.5 is refused: must be in \[0, 1\]",
        ),
        (("count: [1, 2]", "count: [3]"), r"faults\.count\[0\]: one or two simultaneous"),
        (("high: 50}", "high: 50}\ngrid: [run_seed]"), r"grid\[0\]: run_seed must be a list"),
        (("high: 50}", "high: 50}\ngrid: [scenario]"), r"grid\[0\]: scenario is an axis only"),
        (("high: 2.0}", "high: 0.1}"), r"threshold_scale\.high: must be >= low"),
        (("seed: 3", "seed: 3\nparameters: {planner: {}}"), r"parameters\.planner: unknown node"),
        (("duration_s: 5.0", "duration_s: [5"), r"c\.yaml: <yaml>: not valid YAML: line"),
        (("faults:\n", "scenarios: [normal]\nfaults:\n"), r"c\.yaml: faults: give exactly one"),
    ],
)
def test_a_bad_file_is_one_line_naming_the_field(edit: tuple[str, str], message: str) -> None:
    text = BASE.replace(*edit)
    assert text != BASE
    with pytest.raises(spec.CampaignError, match=message) as info:
        plan.build(parsed(text), REF)
    assert "\n" not in str(info.value)


def test_a_node_parameter_the_nodes_refuse_is_named(tmp_path: Path) -> None:
    from sinus_bringup.campaign import runner

    path = tmp_path / "c.yaml"
    path.write_text(BASE.replace("seed: 3", "seed: 3\nparameters: {control: {kpp: [1, 1, 1, 1]}}"))
    with pytest.raises(spec.CampaignError, match=r"c\.yaml: parameters: .*kpp"):
        runner.plan_campaign(path)


def test_scaled_settings_scale_every_threshold_minimum() -> None:
    from sinus_fdi_observer.settings import default_settings_path, read_settings

    base = read_settings(default_settings_path())
    scaled = read_settings(execute.scaled_settings(1.5))
    assert scaled["torque_threshold"] == pytest.approx([1.5 * v for v in base["torque_threshold"]])
    for name, section in base["observers"].items():
        for key in execute.OBSERVER_THRESHOLDS:
            assert scaled["observers"][name][key] == pytest.approx([1.5 * v for v in section[key]])
        assert scaled["observers"][name]["encoder_std"] == section["encoder_std"]
    assert execute.scaled_settings(1.0) == ""  # the installed file, unchanged
    assert execute.scaled_settings(1.5) == execute.scaled_settings(1.5)  # one file per scale


def _summary(faults: list[dict[str, object]], false_alarms: int = 0) -> dict[str, object]:
    return {
        "faults": faults,
        "false_alarms": false_alarms,
        "tip_error_mm": {"min": 0.0, "mean": 1.0, "max": 2.0, "rms": 1.2},
    }


def _scored(i: int, delay: float | None, correct: bool) -> dict[str, object]:
    return {
        "id": i,
        "detection_delay_ms": delay,
        "identified_as": "actuator" if correct else None,
        "identified_joint": "rotation" if correct else None,
        "expected_as": "actuator",
        "identified_correctly": correct,
        "identification_delay_ms": None,
        "estimate_nrmse": 0.2,
    }


def test_rows_one_per_fault_and_one_for_a_healthy_run_and_the_table_round_trip(
    tmp_path: Path,
) -> None:
    plans = plan.build(parsed(BASE.replace("count: [1, 2]", "count: [2]")), REF)
    two, healthy = plans[0], next(p for p in plans if p.healthy)
    rows = execute.rows(
        two, _summary([_scored(0, 4.0, True), _scored(1, None, False)]), None, 1.5, engine="batch"
    )
    assert [r["fault"] for r in rows] == [0, 1]
    assert rows[0]["detected"] and rows[0]["correct"] and not rows[1]["detected"]
    assert rows[0]["kind"] == two.faults[0].kind and rows[1]["onset_s"] == two.faults[1].onset_s
    h = execute.rows(healthy, _summary([], false_alarms=2), None, 1.0, engine="batch")
    assert [(r["fault"], r["kind"], r["false_alarms"]) for r in h] == [(-1, "none", 2)]
    failed = execute.rows(two, None, "ValueError: boom", 0.1, engine="batch")
    assert all(r["error"] == "ValueError: boom" and r.get("detected") is None for r in failed)
    with table.Journal(tmp_path) as journal:
        journal.add(healthy.run_id, h)
        journal.add(two.run_id, rows)
    with (tmp_path / table.JOURNAL).open("a") as handle:
        handle.write('{"run_id": 99, "rows": [')  # a line cut by a kill
    assert set(table.done_runs(tmp_path)) == {two.run_id, healthy.run_id}
    written = table.write_results(tmp_path)
    back = pq.read_table(tmp_path / table.RESULTS)
    assert back.equals(written) and back.schema == table.SCHEMA
    assert [(r["run_id"], r["fault"]) for r in back.to_pylist()] == sorted(
        (r["run_id"], r["fault"]) for r in h + rows
    )
    with table.Journal(tmp_path) as journal:  # reopening drops the cut line
        journal.add(5, failed)
    assert set(table.done_runs(tmp_path)) == {two.run_id, healthy.run_id, 5}


def _row(run_id: int, **fields: object) -> dict[str, object]:
    base: dict[str, object] = {name: None for name in table.COLUMNS}
    base.update(
        campaign="t",
        run_id=run_id,
        fault=0,
        observer="gmo",
        controller="flc",
        threshold_scale=1.0,
        kind="actuator_bias",
        joint="rotation",
        profile="abrupt",
        fault_set="actuator",
        n_faults=1,
        false_alarms=0,
        wall_time_s=1.0,
        tip_error_mean_mm=1.0,
    )
    base.update(fields)
    return base


def test_summary_rates_by_kind_and_healthy_false_alarms() -> None:
    rows = [
        _row(0, detected=True, correct=True, detection_delay_ms=2.0),
        _row(1, detected=True, correct=False, detection_delay_ms=6.0),
        _row(2, detected=False, correct=False),
        _row(3, kind="encoder_bias", detected=False, correct=False, false_alarms=1),
        _row(4, fault=-1, kind="none", joint="none", profile="none", false_alarms=1),
        _row(5, fault=-1, kind="none", joint="none", profile="none"),
        _row(6, error="ValueError: x"),
    ]
    bias = next(g for g in summary.by(rows, "kind") if g.label == "actuator_bias")
    assert (bias.faults, bias.detected, bias.correct, bias.delay_median_ms) == (
        3,
        pytest.approx(2 / 3),
        pytest.approx(1 / 3),
        4.0,
    )
    assert summary.healthy_false_alarm_rate(rows) == (2, 0.5)
    text = "\n".join(summary.lines(rows))
    assert "7 runs, 4 scored faults, 1 runs failed" in text
    assert "failed run 6: ValueError: x" in text


def test_roc_points_move_with_the_threshold_scale() -> None:
    rows = []
    for k in range(40):
        scale = (0.5, 1.0, 2.0)[k % 3]
        # Lower thresholds: more detections and more false alarms.
        rows.append(
            _row(
                k,
                threshold_scale=scale,
                detected=k % 7 < 7 / scale,
                correct=False,
                false_alarms=int(scale < 1.0 and k % 2 == 0),
            )
        )
    points = roc_by_scale = figures.roc_points(rows)["gmo"]
    assert [p[0] for p in points] == [0.5, 1.0, 2.0]
    fa = [p[1] for p in roc_by_scale]
    det = [p[2] for p in roc_by_scale]
    assert fa[0] > fa[1] == fa[2] == 0.0 and det[0] >= det[1] >= det[2]


def test_detectability_finds_the_smallest_magnitude_reaching_90_percent() -> None:
    rows = [
        _row(k, magnitude_rel=m, detected=m >= 0.1, correct=m >= 0.1)
        for k, m in enumerate([0.01, 0.02, 0.05, 0.1, 0.2, 0.4, 0.6, 1.0] * 4)
    ]
    bins, smallest = figures.detectability(rows)[("actuator_bias", "rotation")]
    assert smallest is not None and 0.05 < smallest <= 0.1
    assert all(f == 1.0 for a, _, f, _ in bins if a >= smallest)


def test_report_writes_every_figure_and_the_index(tmp_path: Path) -> None:
    rows = [
        _row(
            k,
            magnitude_rel=0.01 * (k + 1),
            detected=k > 3,
            correct=k > 5,
            detection_delay_ms=float(k),
            threshold_scale=(1.0, 2.0)[k % 2],
            controller=("flc", "adaptive")[k % 2],
        )
        for k in range(12)
    ] + [_row(20, fault=-1, kind="none", joint="none", profile="none", fault_set="none")]
    index = figures.build_report(rows, tmp_path)
    text = index.read_text()
    for name in figures.FIGURES:
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
        assert f"{name}.png" in text
    assert "Smallest relative magnitude" in text


def test_the_command_says_a_bad_file_in_one_line_and_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sinus_bringup.campaign.__main__ import main

    bad = tmp_path / "bad.yaml"
    bad.write_text(BASE.replace("joint: all", "joint: [elbow]"))
    assert main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("campaign: error: ") and "faults.joint[0]: 'elbow'" in err
    assert "\n" not in err
    good = tmp_path / "good.yaml"
    good.write_text(BASE)
    assert main(["plan", str(good)]) == 0
    assert "22 runs:" in capsys.readouterr().out
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()  # nothing started, nothing written


def test_the_graph_gets_the_same_overrides_under_its_node_names() -> None:
    text = BASE.replace("seed: 3", "seed: 3\nparameters: {control: {kp: [1, 2, 3, 4]}}")
    p = next(p for p in plan.build(parsed(text), REF) if p.threshold_scale != 1.0)
    graph = execute.graph_overrides(p)
    assert graph["controller"] == {"kp": [1, 2, 3, 4]} and "control" not in graph
    assert graph["diagnosis"]["settings_file"] == execute.scaled_settings(p.threshold_scale)
    assert execute.diagnosis_overrides(p) == graph["diagnosis"]


def test_healthy_samples_belong_to_a_fault_sampler() -> None:
    with pytest.raises(spec.CampaignError, match=r"c\.yaml: healthy: only with faults"):
        parsed("name: s\nseed: 0\nduration_s: 2\nhealthy: 2\nscenarios: [normal]\n")
