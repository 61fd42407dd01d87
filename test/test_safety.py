"""Fail safe, through the real graph, judged from the bag: bad messages published into the
running graph, second publishers on the streams that move the slave, nodes killed mid-run,
and a degraded master link. When the system doubts, the slave holds still and says why.

Lock-step throughout; wall-clock figures (how fast an intruder is seen) are reported by
`benchmark reliability`, not asserted here.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scenario_runs import SEED, finished_run, run_fixture

from sinus_bringup.bench.reliability import (
    ERROR,
    OK,
    STALE,
    WARN,
    Recorded,
    displacement_mm,
    joint_speed,
    messages_carrying,
    read_run,
    rogue_values,
    tip_error_mm,
)
from sinus_bringup.run.injector import BAD_VARIANTS
from sinus_common import contract

NORMAL = ("--scenario", "normal", "--controller", "flc", "--seed", str(SEED))


def _stats(run: Path, node: str) -> dict[str, Any]:
    return json.loads((run / "stats" / f"{node}.json").read_text())  # type: ignore[no-any-return]


def _at_ns(summary: dict[str, Any], node: str, action: str) -> int:
    hits = [i for i in summary["interventions"] if i["node"] == node and i["action"] == action]
    assert hits, f"no {action} of {node} in {summary['interventions']}"
    return round(hits[0]["at_s"] * 1e9)


def _levels(rec: Recorded, name: str) -> list[tuple[int, int, str, dict[str, str]]]:
    return [(t, level, msg, v) for t, n, level, msg, v in rec.statuses if n == name]


def _first(rec: Recorded, name: str, levels: tuple[int, ...], after_ns: int = -1) -> int | None:
    return next((t for t, lv, _, _ in _levels(rec, name) if lv in levels and t >= after_ns), None)


# ------------------------------------------------------------------ bad input


bad_input_run = run_fixture(
    "safety", "bad_state", *NORMAL, "--duration", "2", "--inject", "bad:/slave/measured_js@0.3"
)


def test_every_kind_of_bad_message_was_published_into_the_graph(
    bad_input_run: tuple[Path, dict[str, Any]],
) -> None:
    sent = _stats(bad_input_run[0], "fuzzer")["sent"]
    assert set(sent) == set(BAD_VARIANTS), sent
    assert all(n >= 1 for n in sent.values())


def test_each_subscriber_dropped_and_counted_every_bad_message(
    bad_input_run: tuple[Path, dict[str, Any]],
) -> None:
    run = bad_input_run[0]
    sent = sum(_stats(run, "fuzzer")["sent"].values())
    for node in ("controller", "diagnosis"):
        dropped = _stats(run, node)["dropped"].get(contract.MEASURED_JS.name, 0)
        assert dropped == sent, f"{node} dropped {dropped} of {sent} bad messages"


def test_bad_messages_never_reach_a_torque(
    bad_input_run: tuple[Path, dict[str, Any]], lockstep_run: dict[str, Any]
) -> None:
    """The same seed without the bad messages (the 4 s normal run) commands exactly the
    same torques at every step: nothing of the bad input reached a command."""
    rec = read_run(bad_input_run[0] / "bag")
    ref = read_run(Path(lockstep_run["bag"]))
    assert rec.command_count == bad_input_run[1]["steps"] + 1
    common = sorted(set(rec.commands) & set(ref.commands))
    assert len(common) == len(rec.commands)
    differ = [t for t in common if not np.array_equal(rec.commands[t], ref.commands[t])]
    assert differ == []


def test_the_dropped_messages_show_on_diagnostics(
    bad_input_run: tuple[Path, dict[str, Any]],
) -> None:
    rec = read_run(bad_input_run[0] / "bag")
    for name in ("controller: input", "diagnosis: input"):
        levels = _levels(rec, name)
        assert levels and levels[0][1] == OK, name
        warned = [(msg, v) for _, lv, msg, v in levels if lv == WARN]
        assert warned, f"{name} never reported the bad messages"
        assert int(warned[-1][1]["dropped"]) > 0


# ------------------------------------------------------------------ intruders


# Each rogue publishes for 1.5 s of run time (seconds of wall time): its first
# message can only come once DDS discovery matched it, and naming it waits for
# discovery too (fractions of a second with config/fastdds_discovery.xml).
intruder_run = run_fixture(
    "safety",
    "intruders",
    *NORMAL,
    *("--duration", "9"),
    *("--inject", "rogue:/master/setpoint_js@0.5+1.5"),
    *("--inject", "rogue:/slave/servo_jf@3.0+1.5"),
)


def _intrusion(
    rec: Recorded, summary: dict[str, Any], status: str, topic: str
) -> tuple[int, int, dict[str, str]]:
    start = next(
        i for i in summary["interventions"] if i["action"] == "inject" and i["topic"] == topic
    )
    name = start["node"]
    stopped = next(
        i for i in summary["interventions"] if i["action"] == "stopped" and i["node"] == name
    )
    err = _first(rec, status, (ERROR,), round(start["at_s"] * 1e9))
    assert err is not None, f"{status} never went ERROR for the rogue on {topic}"
    assert err <= round(stopped["at_s"] * 1e9), "seen only after the rogue had gone"
    back = _first(rec, status, (OK,), err + 1)
    assert back is not None, f"{status} stayed ERROR after the rogue on {topic} left"
    episode = [(m, v) for t, lv, m, v in _levels(rec, status) if err <= t < back and lv == ERROR]
    assert all(topic in m for m, _ in episode), episode[0][0]
    # Seen from its first messages, named once discovery tells its node's name.
    named = [(m, v) for m, v in episode if name in m]
    assert named, f"the rogue {name} was never named: {episode[-1][0]}"
    values = named[0][1]
    assert 0.0 < float(values["detected_wall_time"]) <= float(values["named_wall_time"])
    return err, back, values


def _relayed(bag: Path, sent_on: str, relayed_on: str) -> None:
    """The rogue's messages were recorded where it published, and none was passed on."""
    field_name, rogue = rogue_values(sent_on)
    assert messages_carrying(bag, sent_on, field_name, rogue) > 0, f"no rogue on {sent_on}"
    relayed = messages_carrying(bag, relayed_on, field_name, rogue)
    assert relayed == 0, f"{relayed} of the rogue's messages reached {relayed_on}"


def test_a_second_master_is_named_ignored_and_the_slave_holds(
    intruder_run: tuple[Path, dict[str, Any]],
) -> None:
    rec = read_run(intruder_run[0] / "bag")
    err, back, _ = _intrusion(
        rec, intruder_run[1], "controller: intruders", contract.MASTER_SETPOINT_JS.name
    )
    # The rogue asks for +0.6 rad of deflection; the slave stays where it was, and the
    # bridge never relayed one of its setpoints to the controller.
    assert displacement_mm(rec, err, back) < 0.5
    _relayed(
        intruder_run[0] / "bag", contract.MASTER_SETPOINT_JS.name, contract.SLAVE_SETPOINT_JS.name
    )


def test_a_second_controller_is_named_ignored_and_the_plant_brakes(
    intruder_run: tuple[Path, dict[str, Any]],
) -> None:
    rec = read_run(intruder_run[0] / "bag")
    err, back, _ = _intrusion(rec, intruder_run[1], "plant: commands", contract.SERVO_JF.name)
    # The rogue commands 40 % of the torque limit on every joint: none of its commands
    # reached the plant, and from the ERROR on, braked, the slave holds still.
    assert displacement_mm(rec, err, back) < 0.5
    _relayed(intruder_run[0] / "bag", contract.SERVO_JF.name, contract.PLANT_SERVO_JF.name)


def test_after_the_intruders_left_the_slave_follows_again(
    intruder_run: tuple[Path, dict[str, Any]],
) -> None:
    """From 1 s after the last intruder's ERROR ended (the way back from the hold is
    stretched to the console's velocity limit) the tip follows as in a healthy run."""
    rec = read_run(intruder_run[0] / "bag")
    ends = [
        _intrusion(rec, intruder_run[1], status, topic)[1]
        for status, topic in (
            ("controller: intruders", contract.MASTER_SETPOINT_JS.name),
            ("plant: commands", contract.SERVO_JF.name),
        )
    ]
    late = tip_error_mm(rec, start_ns=max(ends) + 1_000_000_000)
    # at least 0.5 s of it at 500 Hz, or the run was too short to tell
    assert late.size > 250, f"only {late.size} steps after the intruders left"
    assert late.mean() < 0.5


# ------------------------------------------------------------------ crashes


def killed_run(node: str, duration_s: str) -> Any:
    """The fixture of a normal run `duration_s` long whose `node` is SIGKILLed at 1 s and
    started again 0.5 s later."""
    return run_fixture(
        "safety",
        f"{node}_killed",
        *NORMAL,
        *("--duration", duration_s),
        *("--kill", f"{node}@1.0", "--restart-after", "0.5"),
    )


def _stale_then_back(
    made: tuple[Path, dict[str, Any]], node: str, status: str
) -> tuple[Recorded, dict[str, Any], int, int | None]:
    """Of a `killed_run` of `node`: (its recording, its summary, the first STALE of
    `status` after the SIGKILL, the first OK after that or None)."""
    run, summary = made
    rec = read_run(run / "bag")
    stale = _first(rec, status, (STALE,), _at_ns(summary, node, "SIGKILL"))
    assert stale is not None, f"{status} never went stale after {node} was killed"
    return rec, summary, stale, _first(rec, status, (OK,), stale + 1)


# A restarted node takes seconds of wall time to come up, while the loop goes on
# (held): the run is long enough for it to take over again.
master_killed_run = killed_run("master", "6")


def test_without_setpoints_the_controller_holds_and_recovers_without_a_jump(
    master_killed_run: tuple[Path, dict[str, Any]],
) -> None:
    rec, summary, stale, back = _stale_then_back(
        master_killed_run, "master", "controller: setpoints"
    )
    restart = _at_ns(summary, "master", "restart")
    assert stale < restart + 1_000_000_000
    assert back is not None and back > restart
    assert displacement_mm(rec, stale, back) < 0.5
    # No jump on the way back to where the master went meanwhile: no joint moves faster
    # than the console's velocity limit (0.05 m/s, 4, 5, 3 rad/s), with the tracking
    # controller's overshoot allowed for.
    speed = joint_speed(rec, back, back + 2_000_000_000)
    assert np.all(speed <= 1.5 * np.array([0.05, 4.0, 5.0, 3.0])), speed
    assert summary["lost"] == 0


# Braking, the plant steps slower than real time (lockstep_brake_period_s): the
# restarted controller (seconds to come up) catches up and takes over.
controller_killed_run = killed_run("controller", "5")


def test_without_commands_the_plant_brakes_and_recovers(
    controller_killed_run: tuple[Path, dict[str, Any]],
) -> None:
    rec, _, stale, back = _stale_then_back(controller_killed_run, "controller", "plant: commands")
    assert back is not None, "the plant never took commands again"
    assert displacement_mm(rec, stale + 100_000_000, back) < 0.5
    message = next(m for t, lv, m, _ in _levels(rec, "plant: commands") if t == stale)
    assert "braking" in message and "no commands" in message


def test_without_the_plant_the_others_survive_and_report_stale(tmp_path: Path) -> None:
    out = tmp_path / "plant_killed"
    summary = finished_run(out, *NORMAL, "--duration", "2", "--kill", "plant@1.0")
    rec = read_run(out / "bag")
    stale = {n for _, n, level, _, _ in rec.statuses if level == STALE}
    assert "controller: state" in stale, sorted({n for _, n, *_ in rec.statuses})
    assert any(n.startswith("diagnosis") for n in stale), stale
    assert summary["lost"] == 0


def test_a_killed_recorder_leaves_a_bag_that_the_tools_read(tmp_path: Path) -> None:
    out = tmp_path / "recorder_killed"
    summary = finished_run(out, *NORMAL, "--duration", "2", "--kill", "recorder@1.0")
    recovered = summary["recorder_killed"]
    assert recovered["truncated"] is True
    assert recovered["lost_outside_last_chunk"] == 0
    assert recovered["recovered_until_s"] > 0.2
    result = subprocess.run(
        [sys.executable, "-m", "sinus_bringup.report", str(out), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "recovered" in (result.stdout + result.stderr)
    assert "Traceback" not in result.stderr


# ------------------------------------------------------------------ the master link


def test_a_lossy_master_link_stays_stable_and_is_named(tmp_path: Path) -> None:
    out = tmp_path / "link_drop"
    finished_run(
        out,
        *("--scenario", "link_drop", "--controller", "flc", "--seed", str(SEED)),
        *("--duration", "3"),
    )
    rec = read_run(out / "bag")
    warned = [m for _, lv, m, _ in _levels(rec, "controller: master link") if lv == WARN]
    assert warned and "communication fault" in warned[0]
    err = tip_error_mm(rec)
    assert err.size > 0 and err.max() < 10.0
    assert tip_error_mm(rec, start_ns=2_500_000_000).mean() < 0.5
