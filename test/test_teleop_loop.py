"""The teleoperation loop end to end, judged from the recorded bag."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2.reader import read_ros2_messages
from scenario_runs import LOCKSTEP_SECONDS, SEED, finished_run, run_scenario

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


REALTIME_HZ = 200.0


def test_realtime_the_slave_follows_and_the_loop_says_how_it_keeps_time(
    tmp_path: Path,
) -> None:
    """Real time at 200 Hz against lock-step, same scenario and seed: the slave follows
    the master (tip error within a few millimetres, where a loop that does not close
    or holds most of the time is centimetres off), most states are answered within a
    period, and the plant and the controller publish how they keep time.

    Not 500 Hz: on two shared cores the graph does not hold 500 Hz yet (benchmark perf
    measures it per layout; issue 14)."""
    args = ("--scenario", "normal", "--duration", "4", "--seed", str(SEED))
    rate = ("--rate", f"{REALTIME_HZ:g}")
    lock = finished_run(tmp_path / "lock", *args, *rate)
    summary = finished_run(tmp_path / "rt", *args, *rate, "--mode", "realtime")
    messages = summary["messages"]
    assert summary["mode"] == "realtime"
    assert contract.CLOCK.name not in messages  # real time runs on the system clock
    assert summary["lost"] <= 0.01 * sum(messages.values())
    rt = summary["realtime"]
    assert rt["rate_hz"] == REALTIME_HZ
    assert rt["plant"]["steps_per_s"] >= 0.8 * REALTIME_HZ
    assert rt["answered_fraction"] >= 0.8
    assert rt["on_time_fraction"] >= 0.5
    tip, lock_tip = summary["tip_error_mm"], lock["tip_error_mm"]
    assert lock_tip["max"] < 0.1
    assert tip["mean"] < 2.0 and tip["max"] < 10.0, tip
    # the timing statuses, which lock-step has none of
    statuses = {s.name for a in status_arrays_of(Path(summary["bag"])) for s in a.status}
    assert {"plant: timing", "controller: timing"} <= statuses
    lock_statuses = {s.name for a in status_arrays_of(Path(lock["bag"])) for s in a.status}
    assert not {"plant: timing", "controller: timing"} & lock_statuses


def test_realtime_at_500_hz_with_the_loop_in_one_process(tmp_path: Path) -> None:
    """Real time at 500 Hz in `--layout loop` (plant, bridge, diagnosis and controller
    in one process, their messages handed over in-process; SCHED_FIFO where allowed):
    the slave follows as in lock-step (tip error against the same seed), nearly every
    state is answered within its period, and nothing is lost. The benchmark's figures
    (benchmark perf) are stricter; these bounds hold on a loaded machine too."""
    args = ("--scenario", "normal", "--duration", "4", "--seed", str(SEED), "--layout", "loop")
    lock = finished_run(tmp_path / "lock", *args)
    summary = finished_run(tmp_path / "rt", *args, "--mode", "realtime")
    assert summary["lost"] == 0
    rt = summary["realtime"]
    assert rt["rate_hz"] == 500.0
    assert rt["plant"]["steps_per_s"] >= 0.8 * 500.0
    assert rt["on_time_fraction"] >= 0.9, rt
    tip, lock_tip = summary["tip_error_mm"], lock["tip_error_mm"]
    assert tip["mean"] < max(10 * lock_tip["mean"], 1.0) and tip["max"] < 10.0, (tip, lock_tip)
    log = (tmp_path / "rt" / "logs" / "loop.log").read_text()
    assert "in-process: /slave/measured_js -> diagnosis, controller" in log
    assert "scheduling: SCHED_FIFO" in log  # taken or refused, the log says which


def status_arrays_of(bag: Path) -> list[Any]:
    return [msg for _t, _ts, msg in read_messages(bag, [contract.DIAGNOSTICS.name])]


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
