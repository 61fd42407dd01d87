"""The batch engine: the lock-step loop in one process, its arrays, summary and helpers.

That it computes what the graph computes is test/test_batch_matches_ros.py's (a real
lock-step run); here: the loop's order and first-step rules, the fault injection, the
overrides, determinism, run_many, the CLI and the benchmarks' batch paths.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

import sinus_bringup.batch as command
import sinus_bringup.benchmark as benchmark_command
from sinus_bringup import scenario_files
from sinus_bringup.bench import benchmark, perf
from sinus_bringup.engine import batch, nodes
from sinus_bringup.engine.step import Ring, StepRecord, TimedRing
from sinus_common.joints import N_JOINTS
from sinus_fdi_observer.diagnosis import DiagnosisStep
from sinus_fdi_observer.pipeline import Measurement, replay
from sinus_robot_sim.dynamics import load_plant_params
from sinus_robot_sim.kinematics import tip_pose
from sinus_robot_sim.slave import default_plant_path, seeded_slave

DT_NS = 2_000_000
DEFLECTION = 2


def scenario_file(tmp_path: Path, faults: str, duration: float = 0.2) -> Path:
    path = tmp_path / "short.yaml"
    path.write_text(
        f"description: a short test scenario\ntrajectory: sinus_access\n"
        f"duration_s: {duration}\nfaults:\n{faults}"
    )
    return path


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory: pytest.TempPathFactory) -> batch.BatchResult:
    """0.2 s with a deflection actuator bias and encoder bias from 0.1 s, adaptive OFLC."""
    path = scenario_file(
        tmp_path_factory.mktemp("batch"),
        "  - {kind: actuator_bias, joint: deflection, onset_s: 0.1, magnitude: 0.0012}\n"
        "  - {kind: encoder_bias, joint: deflection, onset_s: 0.1, magnitude: 0.04}\n",
    )
    return batch.run(path, "adaptive", "ts_rflo", seed=7)


def test_a_run_has_one_row_per_lockstep_state_stamped_k_dt(fault_run: batch.BatchResult) -> None:
    a = fault_run.arrays
    n = 101  # 0.2 s at 500 Hz: states 0..100 (the plant publishes the state at 0.2 s too)
    assert fault_run.summary["steps"] == 100
    np.testing.assert_array_equal(a["stamps"], np.arange(n) * DT_NS)
    for name in batch.ARRAYS:
        assert a[name].shape[0] == n, name
    assert a["command"].shape == (n, N_JOINTS)
    assert a["tip_pose"].shape == a["setpoint_tip_pose"].shape == (n, 4, 4)
    assert a["tip_error"].shape == (n,)


def test_the_plant_is_the_seeded_slave_the_plant_node_builds(
    fault_run: batch.BatchResult,
) -> None:
    a = fault_run.arrays
    plant, noise = seeded_slave(load_plant_params(default_plant_path()), 7)
    applied = np.zeros(N_JOINTS)  # the torque sensor reads zero before the first command
    for k in range(5):
        q, qd, tau = noise.measure(plant.q, plant.qd, applied)
        np.testing.assert_array_equal(a["plant_position"][k], plant.q)
        np.testing.assert_array_equal(a["plant_measured_position"][k], q)
        np.testing.assert_array_equal(a["plant_measured_velocity"][k], qd)
        np.testing.assert_array_equal(a["plant_measured_effort"][k], tau)
        applied = a["applied_command"][k]
        plant.step(applied, DT_NS * 1e-9)
    np.testing.assert_array_equal(a["tip_pose"][3], tip_pose(a["plant_position"][3]))
    np.testing.assert_array_equal(a["setpoint_tip_pose"][3], tip_pose(a["setpoint_position"][3]))


def test_faults_act_on_the_bridge_sides_from_their_onset(fault_run: batch.BatchResult) -> None:
    a = fault_run.arrays
    before = a["stamps"] < 100_000_000
    bias = a["applied_command"] - a["command"]
    np.testing.assert_array_equal(bias[before], 0.0)
    np.testing.assert_allclose(bias[~before, DEFLECTION], 0.0012, rtol=1e-9)
    reading = a["measured_position"] - a["plant_measured_position"]
    np.testing.assert_array_equal(reading[before], 0.0)
    np.testing.assert_allclose(reading[~before, DEFLECTION], 0.04, rtol=1e-9)
    (truth_a, truth_e) = fault_run.truth
    assert (truth_a.kind, truth_a.onset_ns) == ("actuator_bias", 100_000_000)
    assert truth_e.intervals == [(100_000_000, None)]


def test_the_diagnosis_pairs_each_measurement_with_the_previous_command(
    fault_run: batch.BatchResult,
) -> None:
    """What the engine's diagnosis computed in the loop is a replay of the core on its
    measurements and commands (the benchmark's pairing), and the first step's command is
    the torque reading (the torque channel starts at zero)."""
    a = fault_run.arrays
    core = nodes.diagnosis_core(nodes.node_parameters(observer="ts_rflo").diagnosis)
    rec = fault_run.recording()
    steps = replay(
        core, rec.stamps, rec.measured, rec.measured_velocity, rec.measured_effort, rec.commands
    )
    np.testing.assert_array_equal(a["residual_torque"][0], 0.0)
    np.testing.assert_array_equal(a["actuator_estimate"], [s.actuator_fault for s in steps])
    np.testing.assert_array_equal(a["residual_position"], [s.residual_position for s in steps])
    np.testing.assert_array_equal(a["encoder_estimate"], [s.encoder_fault for s in steps])


def test_the_summary_is_shaped_like_a_graph_runs(fault_run: batch.BatchResult) -> None:
    s = fault_run.summary
    assert s["engine"] == "batch"
    assert (s["scenario"], s["controller"], s["observer"], s["seed"]) == (
        "short",
        "adaptive",
        "ts_rflo",
        7,
    )
    assert set(s["tip_error_mm"]) == {"min", "mean", "max", "rms"}
    assert s["tip_error_mm"]["max"] == pytest.approx(1000.0 * fault_run.arrays["tip_error"].max())
    assert set(s["joint_rms_error"]) == {"translation", "rotation", "deflection", "gripper"}
    faults = s["faults"]
    assert [f["kind"] for f in faults] == ["actuator_bias", "encoder_bias"]
    for f in faults:
        assert f["detected_s"] is not None and f["detected_s"] >= 0.1
        assert "estimate_nrmse" in f
    assert s["false_alarms"] == 0
    json.dumps(s)  # JSON as it is


def test_the_same_seed_gives_the_same_run_and_another_seed_another(tmp_path: Path) -> None:
    first = batch.run("normal", "flc", "flo", seed=3, duration_s=0.06)
    again = batch.run("normal", "flc", "flo", seed=3, duration_s=0.06)
    other = batch.run("normal", "flc", "flo", seed=4, duration_s=0.06)
    for name in batch.ARRAYS:
        np.testing.assert_array_equal(first.arrays[name], again.arrays[name], err_msg=name)
    assert not np.array_equal(first.arrays["command"], other.arrays["command"])


def test_node_parameter_overrides(tmp_path: Path) -> None:
    base = batch.run("normal", "flc", "gmo", seed=1, duration_s=0.04)
    stiffer = batch.run(
        "normal", "flc", "gmo", seed=1, duration_s=0.04, control={"kp": [6000.0] * 4}
    )
    assert not np.array_equal(base.arrays["command"], stiffer.arrays["command"])
    np.testing.assert_array_equal(  # the plant and the first state are the same
        base.arrays["plant_measured_position"][0], stiffer.arrays["plant_measured_position"][0]
    )
    assert stiffer.summary["parameters"]["control"]["kp"] == [6000.0] * 4
    dithered = batch.run(
        "normal", "flc", "gmo", seed=1, duration_s=0.04, control={"dither_nm": [1e-4] * 4}
    )
    assert not np.array_equal(base.arrays["command"], dithered.arrays["command"])
    with pytest.raises(ValueError, match="plant: no parameter sed"):
        batch.run("normal", "flc", "gmo", duration_s=0.02, plant={"sed": 3})
    with pytest.raises(ValueError, match="controller"):
        batch.run("normal", "pid", "gmo", duration_s=0.02)


def test_the_scenario_dither_reaches_the_commands() -> None:
    """multisine: the identification dither (PRBS from the seed, clipped at max_torque)."""
    dithered = batch.run("multisine", "flc", "gmo", seed=0, duration_s=0.04)
    plain = batch.run(
        "multisine", "flc", "gmo", seed=0, duration_s=0.04, control={"dither_nm": [0.0] * 4}
    )
    step = dithered.arrays["command"][0] - plain.arrays["command"][0]
    np.testing.assert_allclose(np.abs(step), [1.6e-4, 8.0e-5, 4.0e-5, 4.0e-5], rtol=1e-9)


def test_run_many_returns_the_runs_in_order_on_two_processes(tmp_path: Path) -> None:
    specs = [
        batch.RunSpec("normal", "oflc", "flo", seed, 0.04, out=tmp_path / f"s{seed}")
        for seed in (5, 6, 7)
    ]
    done: list[int] = []
    results = batch.run_many(
        specs, 2, analyse=_mean_command, on_done=lambda i, s, r: done.append(i)
    )
    assert sorted(done) == [0, 1, 2]
    assert [r.summary["seed"] for r in results] == [5, 6, 7]
    assert all(r.arrays == {} for r in results)  # dropped unless kept
    alone = batch.run("normal", "oflc", "flo", seed=6, duration_s=0.04)
    assert results[1].summary["tip_error_mm"] == alone.summary["tip_error_mm"]
    assert results[1].extra == pytest.approx(float(np.mean(alone.arrays["command"])))
    saved = np.load(tmp_path / "s6" / "arrays.npz")
    np.testing.assert_array_equal(saved["command"], alone.arrays["command"])
    assert json.loads((tmp_path / "s6" / "summary.json").read_text())["seed"] == 6


def _mean_command(result: batch.BatchResult) -> float:
    return float(np.mean(result.arrays["command"]))


def test_cli_writes_the_summary_and_the_arrays(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = command.main(
        ["--scenario", "actuator", "--controller", "flc", "--duration", "0.04", "--out", str(out)]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "batch" and summary["steps"] == 20
    assert np.load(out / "arrays.npz")["stamps"].size == 21
    many = tmp_path / "mc"
    code = command.main(
        [
            *("--scenario", "normal", "--seeds", "2", "--seed", "3", "--jobs", "1"),
            *("--duration", "0.02", "--out", str(many)),
        ]
    )
    assert code == 0
    report = json.loads((many / "runs.json").read_text())
    assert report["seeds"] == [3, 4] and len(report["runs"]) == 2
    assert (many / "seed4" / "summary.json").is_file()
    assert command.main(["--scenario", "no_such", "--out", str(tmp_path / "x")]) == 2


def _args(tmp_path: Path, **values: Any) -> argparse.Namespace:
    return argparse.Namespace(out=tmp_path, jobs=1, **values)


def test_benchmark_fdi_on_the_batch_engine_scores_every_observer(tmp_path: Path) -> None:
    code = benchmark_command.main(
        [
            *("fdi", "--engine", "batch", "--out", str(tmp_path), "--seeds", "1"),
            *("--jobs", "1", "--scenarios", "normal", "--normal-duration", "0.06"),
            *("--observers", "flo", "gmo"),
        ]
    )
    assert code == 0
    report = json.loads((tmp_path / "fdi.json").read_text())
    assert report["engine"] == "batch"
    assert set(report["observers"]) == {"flo", "gmo"}
    assert report["per_run"][0]["observers"]["flo"]["false_alarms"] == 0
    assert (tmp_path / "batch_runs" / "normal_seed0" / "summary.json").is_file()
    assert "batch engine" in (tmp_path / "fdi.md").read_text()


def test_benchmark_ftc_batch_runs_give_the_tip_error_of_each_run(tmp_path: Path) -> None:
    args = _args(tmp_path, observer="ts_rflo", normal_duration=0.04)
    errors = benchmark.ftc_batch_runs(args, [("normal", "adaptive", 0), ("normal", "flc", 1)])
    alone = batch.run("normal", "adaptive", "ts_rflo", seed=0, duration_s=0.04)
    np.testing.assert_array_equal(errors[("normal", "adaptive", 0)], alone.arrays["tip_error"])
    assert errors[("normal", "flc", 1)].shape == (21,)


@dataclass
class SpyRing(Ring):
    """A Ring noting the command each diagnosis step is given."""

    given: list[npt.NDArray[np.float64]] = field(default_factory=list)

    def diagnose(self, m: Measurement, command: npt.NDArray[np.float64]) -> DiagnosisStep:
        self.given.append(command)
        return super().diagnose(m, command)


def short_ring(kind: type[Ring], controller: str, seed: int, duration_s: float) -> Ring:
    sc = scenario_files.load("normal")
    params = nodes.node_parameters(sc=sc, controller=controller, observer="flo", seed=seed)
    return nodes.build_ring(sc, params, duration_s, ring=kind)


def test_a_run_is_the_ring_stepped_state_by_state() -> None:
    """batch.run stores what Ring.step returns; the diagnosis of state k is given the
    command of state k-1 (the first: its own torque reading), the plant steps n_steps."""
    run = batch.run("normal", "oflc", "flo", seed=2, duration_s=0.02)
    ring = short_ring(SpyRing, "oflc", 2, 0.02)
    assert isinstance(ring, SpyRing)
    assert (ring.n_steps, ring.n_states, ring.dt_ns) == (10, 11, DT_NS)
    records: list[StepRecord] = [ring.step(k) for k in range(ring.n_states)]
    a = run.arrays
    for k, r in enumerate(records):
        assert r.t_ns == a["stamps"][k] == k * DT_NS
        np.testing.assert_array_equal(r.plant_position, a["plant_position"][k])
        np.testing.assert_array_equal(r.measured.position, a["measured_position"][k])
        np.testing.assert_array_equal(r.setpoint.q, a["setpoint_position"][k])
        np.testing.assert_array_equal(r.diagnosis.actuator_fault, a["actuator_estimate"][k])
        np.testing.assert_array_equal(r.command, a["command"][k])
        np.testing.assert_array_equal(r.applied_command, a["applied_command"][k])
    assert ring.given[0] is records[0].measured.effort
    for k in range(1, ring.n_states):
        assert ring.given[k] is records[k - 1].command
    assert ring.slave.t == pytest.approx(10 * DT_NS * 1e-9)  # no period after the last


def test_a_timed_ring_times_the_diagnosis_and_the_controller_of_every_step() -> None:
    ring = short_ring(TimedRing, "adaptive", 0, 0.01)
    assert isinstance(ring, TimedRing)
    for k in range(4):
        ring.step(k)
    assert len(ring.observer_ns) == len(ring.controller_ns) == len(ring.cpu_ns) == 4
    assert all(t > 0 for t in ring.observer_ns + ring.controller_ns)
    report = perf.measure_core(6)
    assert report["steps"] == 6
    assert report["core_step_us"] > report["observer_step_us"] > 0.0


def test_the_fdi_benchmark_runs_the_diagnosis_scenarios_the_engine_models() -> None:
    """The FDI matrix: every fault scenario and the normal run, not the identification
    runs and not the master-link cases (the batch engine refuses those)."""
    from sinus_bringup.bench.benchmark import NOT_FDI, fdi_scenarios

    chosen = fdi_scenarios()
    assert "normal" in chosen and "actuator_sensor" in chosen
    assert not set(chosen) & set(NOT_FDI)
    assert not [s for s in chosen if s.startswith("link_")]
    assert len(chosen) == 16
    for name in chosen:
        batch.refuse_link(scenario_files.load(name))  # none is refused


def test_the_master_stepped_ahead_is_the_master_stepped_state_by_state() -> None:
    """The setpoints of `nodes.master_stream` are what a ring's own teleoperation chain
    gives state by state (q, qd and the state, bit for bit), runs with the same master
    parameters share one stream, and a run built with it records the same setpoints and
    setpoint tip poses as one whose ring stepped the master itself."""
    live = short_ring(Ring, "flc", 3, 0.05)
    assert live.setpoints is None
    records = [live.step(k) for k in range(live.n_states)]
    sc = scenario_files.load("normal")
    params = nodes.node_parameters(sc=sc, controller="adaptive", observer="flo", seed=3)
    stream = nodes.master_stream(params.master, DT_NS, live.n_states)
    assert len(stream.outputs) == live.n_states
    for k, r in enumerate(records):
        ahead = stream.outputs[k]
        np.testing.assert_array_equal(ahead.q, r.setpoint.q)
        np.testing.assert_array_equal(ahead.qd, r.setpoint.qd)
        assert ahead.state == r.setpoint.state
        np.testing.assert_array_equal(stream.position[k], r.setpoint.q)
    # another controller, the same master: the same stream, not a second one
    ahead_ring = nodes.build_ring(sc, params, 0.05, master_ahead=True)
    assert ahead_ring.setpoints is stream
    assert nodes.master_stream(params.master, DT_NS, live.n_states) is stream
    # another seed is another master (its seed is a master parameter)
    other = nodes.node_parameters(sc=sc, controller="flc", observer="flo", seed=4)
    assert nodes.master_stream(other.master, DT_NS, live.n_states) is not stream
    run = batch.run("normal", "flc", "flo", seed=3, duration_s=0.05)
    want = np.array([r.setpoint.q for r in records])
    np.testing.assert_array_equal(run.arrays["setpoint_position"], want)
    np.testing.assert_array_equal(
        run.arrays["setpoint_tip_pose"], np.array([tip_pose(q) for q in want])
    )


def test_a_process_keeps_a_bounded_number_of_master_streams() -> None:
    sc = scenario_files.load("normal")
    kept = nodes.MASTER_STREAMS_KEPT
    first = nodes.node_parameters(sc=sc, seed=1000).master
    stream = nodes.master_stream(first, DT_NS, 3)
    for seed in range(1001, 1001 + kept):
        nodes.master_stream(nodes.node_parameters(sc=sc, seed=seed).master, DT_NS, 3)
    assert len(nodes._STREAMS) <= kept
    assert nodes.master_stream(first, DT_NS, 3) is not stream  # the oldest went first
