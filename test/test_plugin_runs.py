"""Plug-ins end to end: the example package (examples/sinus_example_plugins: a
Luenberger observer and a PD law with gravity compensation), installed into the venv as
a user installs it, runs through the graph, the batch engine (bit for bit the graph),
reanalyze and the benchmarks by name; a bad plug-in stops a run before it starts with
one line, and one that fails while running is reported and never commands a torque."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.typesys import Stores, get_typestore
from scenario_runs import finished_run, run_scenario

from sinus_bringup.engine import batch
from sinus_bringup.engine.compare import compare_with_bag
from sinus_bringup.record.bag_io import read_raw_messages
from sinus_common import contract
from sinus_common.testing_plugins import install_fake_plugins

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sinus_example_plugins"
DIST = "sinus-example-plugins"
OBSERVER, LAW = "luenberger", "pd_gravity"
SEED, DURATION_S = 3, 2.0
PLUGIN_PARAMS = {"diagnosis": {"luenberger.bandwidth_hz": 6.0}, "controller": {}}
_TYPES = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope="module")
def example_installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """pip-install the example (a copy: setuptools builds in the source tree) into the
    venv the tests and the nodes run in, without the network or build isolation; and
    uninstall it afterwards unless it was installed before (an installed plug-in is in
    every benchmark's default rows)."""
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    was_there = subprocess.run([*pip, "show", "-q", DIST], capture_output=True).returncode == 0
    source = tmp_path_factory.mktemp("example") / EXAMPLE.name
    shutil.copytree(EXAMPLE, source)
    command = [*pip, "install", "-q", "--no-deps", "--no-build-isolation", "--no-index"]
    result = subprocess.run([*command, str(source)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    importlib.invalidate_caches()
    yield
    if not was_there:
        subprocess.run([*pip, "uninstall", "-y", "-q", DIST], capture_output=True)
        importlib.invalidate_caches()


@pytest.fixture(scope="module")
def graph_run(
    example_installed: None, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, dict[str, Any]]:
    base = tmp_path_factory.mktemp("plugins")
    params = base / "params.yaml"
    params.write_text(yaml.safe_dump({"diagnosis": PLUGIN_PARAMS["diagnosis"]}))
    out = base / "run"
    summary = finished_run(
        out,
        *("--scenario", "actuator", "--controller", LAW, "--observer", OBSERVER),
        *("--duration", str(DURATION_S), "--seed", str(SEED), "--params", str(params)),
    )
    return out, summary


def diagnostics(bag: Path) -> list[Any]:
    return [
        s
        for m in read_raw_messages(bag)
        if m.topic == contract.DIAGNOSTICS.name
        for s in _TYPES.deserialize_cdr(m.data, contract.DIAGNOSTICS.msgtype).status
    ]


def test_the_example_runs_through_the_graph(graph_run: tuple[Path, dict[str, Any]]) -> None:
    out, summary = graph_run
    assert summary["lost"] == 0
    assert summary["controller"] == LAW and summary["observer"] == OBSERVER
    written = yaml.safe_load((out / "params.yaml").read_text())
    assert written["diagnosis"]["ros__parameters"]["luenberger.bandwidth_hz"] == 6.0
    statuses = diagnostics(out / "bag")
    law = [s for s in statuses if s.name == "controller: law"]
    assert law and all(s.level == 0 for s in law), law[:1]
    joints = [s for s in statuses if s.name == "diagnosis: deflection"]
    assert joints and {kv.value for s in joints for kv in s.values if kv.key == "observer"} == {
        OBSERVER
    }
    # the deflection actuator bias (1 s) is seen by the plug-in observer's bank
    fault = summary["faults"][0]
    assert fault["joint"] == "deflection" and fault["detected_s"] is not None, fault


def test_the_batch_engine_computes_what_the_graph_computed(
    graph_run: tuple[Path, dict[str, Any]],
) -> None:
    out, _ = graph_run
    result = batch.run(
        "actuator",
        LAW,
        OBSERVER,
        SEED,
        DURATION_S,
        diagnosis={"luenberger.bandwidth_hz": 6.0},
    )
    assert result.summary["controller"] == LAW
    report = compare_with_bag(result, out / "bag")
    assert report["all_bit_identical"], [k for k, v in report["bit_identical"].items() if not v]
    assert report["diagnosis"]["equal"], report["diagnosis"]


def test_reanalyze_replays_the_plugin_with_its_recorded_parameters(
    graph_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    out, _ = graph_run
    command = [sys.executable, "-m", "sinus_bringup.reanalyze", str(out), "--out", str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["observer"] == OBSERVER
    assert summary["parameters"]["observer_parameters"] == {"bandwidth_hz": 6.0}
    assert summary["recorded_comparison"]["reproduced"], summary["recorded_comparison"]


def test_the_benchmarks_score_the_example_beside_the_builtins(
    example_installed: None, tmp_path: Path
) -> None:
    def bench(*args: str) -> None:
        command = [sys.executable, "-m", "sinus_bringup.benchmark", *args, "--engine", "batch"]
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]

    bench("fdi", "--out", str(tmp_path / "fdi"), "--seeds", "1", "--scenarios", "actuator")
    fdi = json.loads((tmp_path / "fdi" / "fdi.json").read_text())
    assert list(fdi["observers"]) == ["flo", "rflo", "ts_rflo", "gmo", OBSERVER]
    assert fdi["observers"][OBSERVER]["faults"] == fdi["observers"]["ts_rflo"]["faults"] == 1
    bench("ftc", "--out", str(tmp_path / "ftc"), "--seeds", "1", "--normal-duration", "1")
    ftc = json.loads((tmp_path / "ftc" / "ftc.json").read_text())
    rows = {(r["scenario"], r["controller"]): r for r in ftc["rows"]}
    for scenario in ("actuator", "sensor", "actuator_sensor"):
        assert {(scenario, c) for c in ("flc", "oflc", "adaptive", LAW)} <= set(rows)
        assert np.isfinite(rows[(scenario, LAW)]["tip_error_mm"]["mean"])
    assert ftc["controllers"] == ["flc", "oflc", "adaptive", LAW]


# --- bad plug-ins: fake ones, registered by a dist-info on PYTHONPATH -------------------


@pytest.fixture
def fake_plugins_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = install_fake_plugins(tmp_path / "site")
    monkeypatch.setenv("PYTHONPATH", f"{path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    return tmp_path


@pytest.mark.parametrize(
    ("option", "name", "says"),
    [
        ("--observer", "test_missing", "cannot load: ModuleNotFoundError"),
        ("--observer", "test_nan", "step's fault is not finite"),
        ("--controller", "test_law_raises", "cannot build: ValueError: no gains"),
        ("--controller", "test_law_shape", "torques of shape (1, 4)"),
    ],
)
def test_a_bad_plugin_stops_the_run_before_it_starts_with_one_line(
    fake_plugins_env: Path, option: str, name: str, says: str
) -> None:
    out = fake_plugins_env / "run"
    result = run_scenario(out, "--scenario", "normal", option, name, "--duration", "0.5")
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert f"plug-in '{name}'" in lines[0] and says in lines[0], lines[0]
    assert not out.exists()
    command = [sys.executable, "-m", "sinus_bringup.batch", "--scenario", "normal"]
    command += [option, name, "--duration", "0.5", "--out", str(fake_plugins_env / "batch")]
    batch_run = subprocess.run(
        command,
        capture_output=True,
        text=True,
        check=False,
    )
    assert batch_run.returncode == 2, batch_run.stdout + batch_run.stderr
    batch_lines = batch_run.stderr.strip().splitlines()
    assert len(batch_lines) == 1 and f"plug-in '{name}'" in batch_lines[0], batch_run.stderr


def test_plugins_failing_while_running_are_reported_and_never_command(
    fake_plugins_env: Path,
) -> None:
    """The observer gives NaN after 0.5 s under the OFLC: the diagnosis node says so
    (every joint STALE with the plug-in's line) and the controller falls back to the
    FLC as for an observer that stopped. The law raises after 0.5 s: the FLC takes over
    (`controller: law` ERROR). Every command sent is finite, nothing is lost."""
    for option, name, node in (
        ("--observer", "test_late_nan", "diagnosis"),
        ("--controller", "test_law_late", "controller"),
    ):
        out = fake_plugins_env / name
        params = fake_plugins_env / f"{name}.yaml"  # each node refuses the other's
        params.write_text(yaml.safe_dump({node: {f"{name}.fail_after_steps": 250}}))
        other = ("--controller", "oflc") if option == "--observer" else ()
        summary = finished_run(
            out,
            *("--scenario", "normal", option, name, *other),
            *("--duration", "1.0", "--seed", "2", "--params", str(params)),
        )
        assert summary["lost"] == 0
        commands = [
            _TYPES.deserialize_cdr(m.data, contract.SERVO_JF.msgtype).effort
            for m in read_raw_messages(out / "bag")
            if m.topic == contract.SERVO_JF.name
        ]
        assert len(commands) == summary["steps"] + 1
        assert np.all(np.isfinite(np.array(commands)))
        statuses = diagnostics(out / "bag")
        if option == "--observer":
            stale = [s for s in statuses if s.name == "diagnosis: deflection" and s.level == 3]
            assert stale and "plug-in 'test_late_nan'" in stale[0].message
            assert "\n" not in stale[0].message
            fell_back = [s for s in statuses if s.name == "controller: estimates" and s.level]
            assert fell_back, "the controller did not report the missing estimates"
        else:
            law = [s for s in statuses if s.name == "controller: law" and s.level == 2]
            assert law and "plug-in 'test_law_late'" in law[0].message
            assert "ZeroDivisionError" in law[0].message
