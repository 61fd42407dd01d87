"""The teleoperation loop end to end, judged from the recorded bag."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2.reader import read_ros2_messages
from scenario_runs import LOCKSTEP_SECONDS, finished_run, run_scenario

from sinus_bringup.record.bag_io import read_messages, read_raw
from sinus_common import contract

RATE_HZ = 500.0
STEPS = round(LOCKSTEP_SECONDS * RATE_HZ)

# One message per step, t = 0 .. duration inclusive.
PER_STEP = (
    contract.CLOCK.name,
    contract.PLANT_MEASURED_JS.name,
    contract.MEASURED_JS.name,
    contract.MASTER_SETPOINT_JS.name,
    contract.MASTER_SETPOINT_CP.name,
    contract.SERVO_JF.name,
    contract.PLANT_SERVO_JF.name,
    contract.PLANT_MEASURED_CP.name,
)


def test_every_topic_is_recorded_at_its_expected_count(lockstep_run: dict[str, Any]) -> None:
    messages = lockstep_run["messages"]
    assert set(messages) == {t.name for t in contract.ALL_TOPICS}
    for topic in PER_STEP:
        assert messages[topic] == STEPS + 1, topic
    assert messages[contract.PLANT_BACKBONE.name] == STEPS // 10 + 1  # every 10th step
    # master and controller: once at the start, then every 500 commands or on a change
    assert messages[contract.DIAGNOSTICS.name] >= 2 * (STEPS // 500)


def test_nothing_is_lost(lockstep_run: dict[str, Any]) -> None:
    assert lockstep_run["lost"] == 0
    assert lockstep_run["published"][contract.SERVO_JF.name] == STEPS + 1


def test_stamps_are_monotonic_on_every_topic(lockstep_run: dict[str, Any]) -> None:
    stamps: dict[str, list[int]] = {}
    for topic, _t, msg in read_messages(Path(lockstep_run["bag"])):
        if topic == contract.CLOCK.name:
            stamp = msg.clock
        elif topic == contract.PLANT_BACKBONE.name:
            stamp = msg.markers[0].header.stamp
        else:
            stamp = msg.header.stamp
        stamps.setdefault(topic, []).append(stamp.sec * 1_000_000_000 + stamp.nanosec)
    for topic, series in stamps.items():
        steps = np.diff(series)
        if topic in PER_STEP:
            assert np.all(steps == 2_000_000), topic  # exactly one 2 ms period apart
        else:
            assert np.all(steps >= 0), topic
    assert stamps[contract.CLOCK.name][-1] == STEPS * 2_000_000


def test_tip_tracks_the_setpoint(lockstep_run: dict[str, Any]) -> None:
    # Sub-millimetre is the aim (the paper's proposed controller: 2.3 mm mean in the
    # normal case); 1 mm RMS over the insertion phase leaves room for the seeded
    # 15 % model error without letting a broken loop (errors of centimetres) pass.
    tip = lockstep_run["tip_error_mm"]
    assert lockstep_run["tip_error_samples"] == STEPS + 1
    assert tip["rms"] < 1.0
    assert tip["max"] < 3.0


def test_same_seed_gives_byte_identical_payloads(
    lockstep_run: dict[str, Any], lockstep_rerun: dict[str, Any]
) -> None:
    first = read_raw(Path(lockstep_run["bag"]))
    second = read_raw(Path(lockstep_rerun["bag"]))
    assert first.keys() == second.keys()
    for topic in first:
        if topic == contract.DIAGNOSTICS.name:
            # two publishers (master, controller): each one's messages are identical, but
            # how the two streams interleave on arrival is not a property of the run
            assert sorted(first[topic]) == sorted(second[topic]), topic
        else:
            assert first[topic] == second[topic], topic


def test_bag_opens_with_mcap_ros2_support(lockstep_run: dict[str, Any]) -> None:
    mcap_file = next(Path(lockstep_run["bag"]).glob("*.mcap"))
    topics = {m.channel.topic for m in read_ros2_messages(str(mcap_file))}
    assert topics == {t.name for t in contract.ALL_TOPICS}


def test_summary_holds_the_fields_a_researcher_needs(lockstep_run: dict[str, Any]) -> None:
    for key in (
        "scenario",
        "controller",
        "mode",
        "seed",
        "rate_hz",
        "duration_s",
        "tip_error_mm",
        "joint_rms_error",
        "messages",
        "lost",
        "observer",
        "faults",
        "false_alarms",
    ):
        assert key in lockstep_run, key
    assert lockstep_run["faults"] == []  # the normal scenario injects none
    assert lockstep_run["false_alarms"] == 0
    assert (lockstep_run["scenario"], lockstep_run["controller"], lockstep_run["mode"]) == (
        "normal",
        "flc",
        "lockstep",
    )
    assert set(lockstep_run["joint_rms_error"]) == {
        "translation",
        "rotation",
        "deflection",
        "gripper",
    }


def test_realtime_mode_runs_the_loop(tmp_path: Path) -> None:
    # At 200 Hz: at 500 Hz seven Python processes on two shared cores fall up to 2 s
    # behind (benchmark perf measures real time at 1 kHz); the input gates then drop the
    # stale states and commands and the plant brakes (fail safe), so the loop does not
    # close, which is not what this test is about.
    summary = finished_run(
        tmp_path / "rt",
        *("--scenario", "normal", "--duration", "2", "--mode", "realtime", "--rate", "200"),
    )
    messages = summary["messages"]
    assert summary["mode"] == "realtime"
    assert contract.CLOCK.name not in messages  # real time runs on the system clock
    # Real time on two shared cores does not hold 500 Hz with the diagnosis node in the
    # graph (the speed issue measures and fixes it): the recorder can fall a little
    # behind at the stop, and a part of the states get no command. What must hold is
    # that the loop closes and the plant never runs away (braking covers the periods
    # without a command), and that the recording is all but complete.
    assert summary["lost"] <= 0.01 * sum(messages.values())
    assert messages[contract.SERVO_JF.name] >= 0.25 * messages[contract.MEASURED_JS.name]
    assert summary["tip_error_mm"]["max"] < 50.0


def test_unknown_scenario_is_one_clear_line_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "never"
    result = run_scenario(out, "--scenario", "spiral", "--duration", "1")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "unknown scenario 'spiral'" in result.stderr
    assert not out.exists()


def test_existing_run_directory_is_not_overwritten(tmp_path: Path) -> None:
    out = tmp_path / "kept"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"keep": True}))
    result = run_scenario(out, "--scenario", "normal", "--duration", "1")
    assert result.returncode == 2
    assert "not empty" in result.stderr
    assert json.loads((out / "summary.json").read_text()) == {"keep": True}
