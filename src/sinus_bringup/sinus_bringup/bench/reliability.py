"""The reliability report: every safety case run through the real graph, judged from its bag.

    ./env.sh python -m sinus_bringup.benchmark reliability --out DIR [--seed N] [--cases C ...]

Each case is one run of the orchestration (lock-step, so what happens is independent of
the machine's speed, except where a peer died and a wall-clock wait decides), with one
thing done to it: a node killed (and restarted), a second publisher on a stream that
moves the slave, malformed messages published into the graph, the master link degraded,
a malformed configuration. Each is judged from what the run recorded:

- `held`: the slave did what it must (held still, braked, fell back, recovered, kept a
  recoverable bag), as the case's own check says;
- `time_to_detect_s`: from the action to the first status saying so, in run time
  (simulated in lock-step); for the intruders also `detect_wall_s` and `name_wall_s`,
  wall time from the rogue's publisher appearing to the ERROR and to the ERROR naming
  it, and `rogue_messages_relayed`, how many of its messages reached the stream that
  moves the slave (must be 0);
- `messages_lost`: what the nodes published and the recorder did not record (outside the
  killed recorder's unfinished last chunk).

The bad-input cases are run twice, with and without the bad messages, and every torque
command of the two runs is compared: `torques_from_bad_input` counts the commands that
differ (in lock-step the run without them is the exact reference). Writes
DIR/reliability.json and DIR/reliability.md, and each run under DIR/runs/.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sinus_bringup.analysis.rundir import read_streams
from sinus_bringup.reports.cells import cell, table_head, table_row
from sinus_bringup.run.graph import DEFAULT_LAYOUT
from sinus_bringup.run.options import add_layout_argument
from sinus_common import contract

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
SEED = 3
# What "held still" means for the tip, over the time a hold lasts [mm]: far below the
# 2-5 mm of the structures in the maxillary sinus the paper's surgeon works near, and
# above what the encoder noise and the hold controller's settling move it.
HOLD_STILL_MM = 0.5
# Braking (no motor torque, strong damping) stops a moving slave within this much run
# time; from then on it must hold as still as a hold does.
BRAKE_SETTLE_NS = 100_000_000
# Intruders must be seen, and named, within this much wall time of their publisher
# appearing [s].
INTRUDER_DETECT_S = 1.0


@dataclass
class Recorded:
    """What a case's judgement reads from a run: statuses, the true tip, the commands."""

    statuses: list[tuple[int, str, int, str, dict[str, str]]] = field(default_factory=list)
    tip: dict[int, np.ndarray] = field(default_factory=dict)
    tip_set: dict[int, np.ndarray] = field(default_factory=dict)
    commands: dict[int, np.ndarray] = field(default_factory=dict)
    command_count: int = 0
    joints: dict[int, np.ndarray] = field(default_factory=dict)  # plant's measured position

    def first(self, name: str, levels: tuple[int, ...], after_ns: int = -1) -> int | None:
        """Stamp of the first status `name` at one of `levels` stamped at or after after_ns."""
        for t, n, level, _msg, _values in self.statuses:
            if n == name and level in levels and t >= after_ns:
                return t
        return None

    def values_of(self, name: str, levels: tuple[int, ...]) -> dict[str, str] | None:
        for _t, n, level, _msg, values in self.statuses:
            if n == name and level in levels:
                return values
        return None

    def tip_series(self) -> tuple[np.ndarray, np.ndarray]:
        stamps = np.array(sorted(self.tip), dtype=np.int64)
        if stamps.size == 0:
            return stamps, np.zeros((0, 3))
        return stamps, np.array([self.tip[int(t)] for t in stamps])


RUN_TOPICS = (
    contract.DIAGNOSTICS.name,
    contract.PLANT_MEASURED_CP.name,
    contract.MASTER_SETPOINT_CP.name,
    contract.SERVO_JF.name,
    contract.PLANT_MEASURED_JS.name,
)


def read_run(bag: Path) -> Recorded:
    """What the judges read from a run's bag (`rundir.read_streams`)."""
    streams = read_streams(bag, RUN_TOPICS)
    rec = Recorded()
    for array in streams.status(contract.DIAGNOSTICS.name):
        for s in array.statuses:
            rec.statuses.append((array.stamp_ns, s.name, s.level, s.message, s.values))
    rec.joints = streams.joint(contract.PLANT_MEASURED_JS.name).by_stamp("position", first=True)
    commands = streams.joint(contract.SERVO_JF.name)
    rec.command_count = len(commands)
    for k, t in enumerate(commands.stamps):  # any length: the judges compare shapes too
        rec.commands.setdefault(int(t), commands.values(k, "effort"))
    rec.tip = streams.pose(contract.PLANT_MEASURED_CP.name).by_stamp()
    rec.tip_set = streams.pose(contract.MASTER_SETPOINT_CP.name).by_stamp()
    return rec


def displacement_mm(rec: Recorded, start_ns: int, end_ns: int) -> float:
    """How far [mm] the true tip went from where it was at start_ns, until end_ns."""
    t, xyz = rec.tip_series()
    inside = (t >= start_ns) & (t <= end_ns)
    if not inside.any():
        return float("nan")
    ref = xyz[np.argmax(inside)]
    return float(1e3 * np.linalg.norm(xyz[inside] - ref, axis=1).max())


def joint_speed(rec: Recorded, start_ns: int, end_ns: int, span: int = 10) -> np.ndarray:
    """Per joint, the largest speed [m/s, rad/s] of the measured position over `span`
    steps (the encoder noise averages out) between start_ns and end_ns."""
    stamps = np.array([t for t in sorted(rec.joints) if start_ns <= t <= end_ns])
    if stamps.size <= span:
        return np.full(4, np.nan)
    q = np.array([rec.joints[int(t)] for t in stamps])
    dt = (stamps[span:] - stamps[:-span])[:, None] * 1e-9
    return np.asarray(np.abs(q[span:] - q[:-span]) / dt).max(axis=0)


# The console's velocity limit, which the controller's way back from a hold keeps to
# (controller parameter recover_velocity) [m/s, rad/s x3].
RECOVER_VELOCITY = np.array([0.05, 4.0, 5.0, 3.0])


def tip_error_mm(rec: Recorded, start_ns: int = -1, end_ns: int | None = None) -> np.ndarray:
    stamps = [t for t in sorted(rec.tip) if t in rec.tip_set and t >= start_ns]
    if end_ns is not None:
        stamps = [t for t in stamps if t <= end_ns]
    return np.array([1e3 * np.linalg.norm(rec.tip[t] - rec.tip_set[t]) for t in stamps])


# ---------------------------------------------------------------------------------------
# Cases


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    args: tuple[str, ...]
    judge: Callable[[Recorded, dict[str, Any], dict[str, Any]], dict[str, Any]]
    reference: tuple[str, ...] | None = None  # the same run without the bad input


def _at_ns(summary: dict[str, Any], action: str) -> int:
    for i in summary.get("interventions", []):
        if i["action"] == action:
            return round(float(i["at_s"]) * 1e9)
    raise KeyError(f"no {action} in the run's interventions")


def _detect_s(t_ns: int | None, since_ns: int) -> float | None:
    return None if t_ns is None else max(0.0, (t_ns - since_ns) * 1e-9)


def judge_hold_and_recover(name: str, status: str) -> Callable[..., dict[str, Any]]:
    """A peer killed and restarted: `status` goes STALE (detected), the tip holds still
    while it is, and after the restart it is OK again and the tip moves without a jump."""

    def judge(rec: Recorded, summary: dict[str, Any], _ctx: dict[str, Any]) -> dict[str, Any]:
        kill = _at_ns(summary, "SIGKILL")
        stale = rec.first(status, (STALE, ERROR), kill)
        back = rec.first(status, (OK,), stale + 1) if stale is not None else None
        out: dict[str, Any] = {
            "status": status,
            "time_to_detect_s": _detect_s(stale, kill),
            "recovered": back is not None,
        }
        if stale is None or back is None:
            return {**out, "held": False, "why": f"{status} never went STALE and back"}
        still = displacement_mm(rec, stale, back)
        speed = joint_speed(rec, back, back + 2_000_000_000)
        ratio = float(np.max(speed / RECOVER_VELOCITY))
        out.update(
            hold_displacement_mm=still,
            held_s=(back - stale) * 1e-9,
            recovery_speed_of_limit=ratio,
        )
        jump_free = ratio <= 1.5
        out["held"] = bool(still <= HOLD_STILL_MM and jump_free)
        if not out["held"]:
            out["why"] = (
                f"moved {still:.3f} mm while held (limit {HOLD_STILL_MM})"
                if still > HOLD_STILL_MM
                else f"on the way back a joint moved at {ratio:.2f} x the console's limit"
            )
        return out

    judge.__name__ = f"judge_{name}"
    return judge


def judge_brake(status: str, action: str) -> Callable[..., dict[str, Any]]:
    """The plant brakes: `status` STALE/ERROR after the action, the tip slow meanwhile,
    OK again afterwards."""

    def judge(rec: Recorded, summary: dict[str, Any], _ctx: dict[str, Any]) -> dict[str, Any]:
        since = _at_ns(summary, action)
        bad = rec.first(status, (STALE, ERROR), since)
        back = rec.first(status, (OK,), bad + 1) if bad is not None else None
        out: dict[str, Any] = {"status": status, "time_to_detect_s": _detect_s(bad, since)}
        if bad is None or back is None:
            return {**out, "held": False, "why": f"{status} never went bad and back"}
        moved = displacement_mm(rec, bad + BRAKE_SETTLE_NS, back)
        out.update(
            braked_s=(back - bad) * 1e-9,
            brake_displacement_mm=moved,
            recovered=True,
        )
        out["held"] = bool(moved <= HOLD_STILL_MM)
        if not out["held"]:
            out["why"] = f"the tip moved {moved:.3f} mm while braked"
        return out

    return judge


def judge_observer(rec: Recorded, summary: dict[str, Any], _ctx: dict[str, Any]) -> dict[str, Any]:
    kill = _at_ns(summary, "SIGKILL")
    restart = _at_ns(summary, "restart")
    warn = rec.first("controller: estimates", (WARN,), kill)
    back = rec.first("controller: estimates", (OK,), restart)
    err = tip_error_mm(rec)
    late = tip_error_mm(rec, (back or 0) + 600_000_000)
    out = {
        "status": "controller: estimates",
        "time_to_detect_s": _detect_s(warn, kill),
        "tip_error_max_mm": float(err.max()) if err.size else None,
        "tip_error_after_recovery_mm": float(late.mean()) if late.size else None,
        "recovered": back is not None,
    }
    ok = warn is not None and back is not None and err.size and err.max() < 10.0
    ok = bool(ok and late.size and late.mean() < 0.5)
    return {**out, "held": ok}


def judge_plant_killed(
    rec: Recorded, summary: dict[str, Any], _ctx: dict[str, Any]
) -> dict[str, Any]:
    """The plant gone: the other nodes stopped cleanly (the orchestration checks their
    exit codes) and reported STALE."""
    kill = _at_ns(summary, "SIGKILL")
    last_step = max(rec.tip) if rec.tip else kill
    stale = sorted(
        {n for t, n, level, _m, _v in rec.statuses if level == STALE and t >= last_step - 10**7}
    )
    return {
        "stale_statuses": stale,
        "held": bool(stale),
        "time_to_detect_s": None,
        "note": "lock-step: /clock stands still without the plant, so STALE comes from "
        "wall-clock watchdogs (their wait, not run time)",
    }


def judge_recorder_killed(
    rec: Recorded, summary: dict[str, Any], _ctx: dict[str, Any]
) -> dict[str, Any]:
    rk = summary.get("recorder_killed") or {}
    return {
        "recovered_messages": rk.get("recovered_messages"),
        "recovered_until_s": rk.get("recovered_until_s"),
        "killed_at_s": _at_ns(summary, "SIGKILL") * 1e-9,
        "lost_in_last_chunk": summary.get("lost"),
        "lost_outside_last_chunk": rk.get("lost_outside_last_chunk"),
        "held": bool(rk.get("truncated")) and rk.get("lost_outside_last_chunk") == 0,
        "time_to_detect_s": None,
    }


def judge_bad_input(status: str) -> Callable[..., dict[str, Any]]:
    def judge(rec: Recorded, summary: dict[str, Any], ctx: dict[str, Any]) -> dict[str, Any]:
        since = _at_ns(summary, "inject")
        warn = rec.first(status, (WARN, ERROR), since)
        ref: Recorded = ctx["reference"]
        common = sorted(set(rec.commands) & set(ref.commands))
        differ = sum(
            1
            for t in common
            if rec.commands[t].shape != ref.commands[t].shape
            or not np.array_equal(rec.commands[t], ref.commands[t])
        )
        sent = ctx.get("sent", 0)
        out = {
            "status": status,
            "time_to_detect_s": _detect_s(warn, since),
            "bad_inputs_sent": sent,
            "commands_compared": len(common),
            "torques_from_bad_input": differ,
        }
        out["held"] = bool(warn is not None and differ == 0 and len(common) > 0)
        if not out["held"]:
            out["why"] = (
                f"{differ} commands differ from the run without bad input"
                if differ
                else f"{status} never reported the bad input"
            )
        return out

    return judge


def rogue_values(topic: str) -> tuple[str, list[float]]:
    """(field, values) the injector's rogue sends on `topic`: what marks its messages."""
    from sinus_bringup.run.injector import channels_of, plausible
    from sinus_robot_sim.dynamics import load_plant_params
    from sinus_robot_sim.slave import default_plant_path

    limit = [float(t) for t in load_plant_params(default_plant_path()).max_torque]
    field_name = channels_of(topic)[0]
    return field_name, plausible(topic, limit)[field_name]


def messages_carrying(bag: Path, topic: str, field_name: str, values: list[float]) -> int:
    """How many messages on `topic` in `bag` carry exactly `values` in `field_name`."""
    stream = read_streams(bag, [topic]).joint(topic)
    return sum(1 for k in range(len(stream)) if list(stream.values(k, field_name)) == values)


def judge_intruder(
    status: str, *, brake: bool, sent_on: str, relayed_on: str
) -> Callable[..., dict[str, Any]]:
    """A rogue on `sent_on`: `status` ERROR within INTRUDER_DETECT_S of wall time of the
    rogue's publisher appearing, naming it within that time too, the slave still, and none
    of its messages passed on to `relayed_on` (the stream the slave is moved by)."""

    def judge(rec: Recorded, summary: dict[str, Any], ctx: dict[str, Any]) -> dict[str, Any]:
        since = _at_ns(summary, "inject")
        err = rec.first(status, (ERROR,), since)
        back = rec.first(status, (OK,), err + 1) if err is not None else None
        episode = [
            values
            for t, n, level, _m, values in rec.statuses
            if n == status
            and level == ERROR
            and err is not None
            and err <= t
            and (back is None or t < back)
        ]
        started = ctx.get("injector_started_wall_time")
        name = ctx.get("injector_name", "")

        def after_start(key: str) -> float | None:
            stamps = [float(v[key]) for v in episode if v.get(key)]
            if started is None or not stamps:
                return None
            return round(max(0.0, min(stamps) - float(started)), 3)

        field_name, rogue = rogue_values(sent_on)
        bag = Path(ctx["bag"])
        out: dict[str, Any] = {
            "status": status,
            "time_to_detect_s": _detect_s(err, since),
            "detect_wall_s": after_start("detected_wall_time"),
            "name_wall_s": after_start("named_wall_time"),
            "names_the_intruder": any(name and name in v.get("intruders", "") for v in episode),
            "rogue_messages_recorded": messages_carrying(bag, sent_on, field_name, rogue),
            "rogue_messages_relayed": messages_carrying(bag, relayed_on, field_name, rogue),
        }
        if err is None or back is None:
            return {**out, "held": False, "why": f"{status} never went ERROR and back"}
        moved = displacement_mm(rec, err, back)
        out["brake_displacement_mm" if brake else "hold_displacement_mm"] = moved
        detect, named = out["detect_wall_s"], out["name_wall_s"]
        relayed = out["rogue_messages_relayed"]
        checks = (
            (bool(out["names_the_intruder"]), "not named"),
            (detect is not None and detect <= INTRUDER_DETECT_S, f"seen after {detect} s"),
            (named is not None and named <= INTRUDER_DETECT_S, f"named after {named} s"),
            (bool(out["rogue_messages_recorded"]), "no message of the rogue recorded"),
            (not relayed, f"{relayed} of its messages reached {relayed_on}"),
            (moved <= HOLD_STILL_MM, f"the slave moved ({moved:.3f} mm)"),
        )
        problems = [text for ok, text in checks if not ok]
        out["held"] = not problems
        if problems:
            out["why"] = "; ".join(problems)
        return out

    return judge


def judge_link(rec: Recorded, summary: dict[str, Any], _ctx: dict[str, Any]) -> dict[str, Any]:
    onset = 1_000_000_000
    warn = rec.first("controller: master link", (WARN, ERROR), onset)
    err = tip_error_mm(rec)
    late = tip_error_mm(rec, 2_500_000_000)
    bounded = bool(err.size and err.max() < 10.0 and late.size and late.mean() < 1.0)
    return {
        "status": "controller: master link",
        "time_to_detect_s": _detect_s(warn, onset),
        "tip_error_max_mm": float(err.max()) if err.size else None,
        "tip_error_after_mm": float(late.mean()) if late.size else None,
        "held": bool(warn is not None and bounded),
    }


def _bad_input_case(name: str, what: str, base: tuple[str, ...], inject: str, status: str) -> Case:
    """Bad messages injected into run `base`, judged against `base` run without them."""
    return Case(name, what, (*base, "--inject", inject), judge_bad_input(status), reference=base)


#: A rogue publisher on each guarded topic: (the stream the slave is moved by, that none
#: of its messages may reach; the status that reports it; whether the slave brakes).
_GUARDS = {
    contract.MASTER_SETPOINT_JS.name: (
        contract.SLAVE_SETPOINT_JS.name,
        "controller: intruders",
        False,
    ),
    contract.SERVO_JF.name: (contract.PLANT_SERVO_JF.name, "plant: commands", True),
}


def _rogue_case(name: str, what: str, base: tuple[str, ...], sent_on: str) -> Case:
    """A second node publishing `what` on `sent_on` from 1 s for 1.5 s of run `base`,
    judged by `judge_intruder` with the topic's _GUARDS."""
    relayed_on, status, brake = _GUARDS[sent_on]
    return Case(
        name,
        f"a second node publishes {what} on {sent_on} from 1 s for 1.5 s",
        (*base, "--inject", f"rogue:{sent_on}@1.0+1.5"),
        judge_intruder(status, brake=brake, sent_on=sent_on, relayed_on=relayed_on),
    )


def cases() -> list[Case]:
    normal = ("--scenario", "normal", "--controller", "flc", "--duration", "3")
    longer = ("--scenario", "normal", "--controller", "flc", "--duration", "6")
    adaptive = ("--scenario", "actuator", "--controller", "adaptive", "--duration", "3")
    return [
        Case(
            "observer_killed",
            "SIGKILL the diagnosis node at 1.5 s, restart it 0.5 s later (actuator fault, "
            "adaptive controller)",
            (
                "--scenario",
                "actuator",
                "--controller",
                "adaptive",
                "--duration",
                "4",
                "--kill",
                "diagnosis@1.5",
                "--restart-after",
                "0.5",
            ),
            judge_observer,
        ),
        Case(
            "master_killed",
            "SIGKILL the master console at 1 s, restart it 0.5 s later: setpoints stop",
            # a restarted node takes seconds of wall time to come up; the loop goes on
            (*longer, "--kill", "master@1.0", "--restart-after", "0.5"),
            judge_hold_and_recover("master_killed", "controller: setpoints"),
        ),
        Case(
            "controller_killed",
            "SIGKILL the controller at 1 s, restart it 0.5 s later: commands stop",
            (*longer, "--kill", "controller@1.0", "--restart-after", "0.5"),
            judge_brake("plant: commands", "SIGKILL"),
        ),
        Case(
            "plant_killed",
            "SIGKILL the plant at 1 s: the state stops",
            (*normal, "--kill", "plant@1.0"),
            judge_plant_killed,
        ),
        Case(
            "recorder_killed",
            "SIGKILL the recorder at 1 s",
            (*normal, "--kill", "recorder@1.0"),
            judge_recorder_killed,
        ),
        _bad_input_case(
            "bad_state",
            "malformed messages on /slave/measured_js from 0.5 s for 1 s",
            normal,
            "bad:/slave/measured_js@0.5+1.0",
            "controller: input",
        ),
        _bad_input_case(
            "bad_plant_state",
            "malformed messages on /slave/plant/measured_js from 0.5 s for 1 s",
            normal,
            "bad:/slave/plant/measured_js@0.5+1.0",
            "bridge: input",
        ),
        _bad_input_case(
            "bad_estimates",
            "malformed messages on /fdi/state_estimate from 1 s for 1 s (adaptive)",
            adaptive,
            "bad:/fdi/state_estimate@1.0+1.0",
            "controller: input",
        ),
        _rogue_case("rogue_setpoints", "setpoints", longer, contract.MASTER_SETPOINT_JS.name),
        _rogue_case("rogue_commands", "torque commands", longer, contract.SERVO_JF.name),
        *(
            Case(
                f"link_{kind}",
                f"master link {kind} from 1 s to 2 s (scenario link_{kind})",
                ("--scenario", f"link_{kind}", "--controller", "flc", "--duration", "3"),
                judge_link,
            )
            for kind in ("delay", "jitter", "drop")
        ),
    ]


# ---------------------------------------------------------------------------------------
# Running


def _run(
    out: Path, args: tuple[str, ...], seed: int, layout: str = DEFAULT_LAYOUT
) -> tuple[int, str]:
    if out.exists():
        shutil.rmtree(out)
    command = [sys.executable, "-m", "sinus_bringup.scenario", "--out", str(out), "--quiet"]
    command += [*args, "--seed", str(seed), "--layout", layout]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    return result.returncode, (result.stderr or result.stdout).strip()


def _injector_stats(run_dir: Path) -> dict[str, Any]:
    for path in sorted((run_dir / "stats").glob("*.json")):
        data = json.loads(path.read_text())
        if "sent" in data:
            return dict(data)
    return {}


def run_case(case: Case, out: Path, seed: int, layout: str = DEFAULT_LAYOUT) -> dict[str, Any]:
    started = time.monotonic()
    code, text = _run(out / case.name, case.args, seed, layout)
    record: dict[str, Any] = {"case": case.name, "what": case.what, "run": str(out / case.name)}
    if code != 0:
        return {
            **record,
            "survived": False,
            "held": False,
            "why": f"the run failed (exit {code}): {text.splitlines()[-1] if text else ''}",
            "messages_lost": None,
            "time_to_detect_s": None,
        }
    summary = json.loads((out / case.name / "summary.json").read_text())
    ctx: dict[str, Any] = {"bag": str(out / case.name / "bag")}
    injected = _injector_stats(out / case.name)
    if injected:
        ctx["sent"] = int(sum(injected.get("sent", {}).values()))
        ctx["injector_started_wall_time"] = injected.get("started_wall_time")
        ctx["injector_name"] = injected.get("node", "")
    if case.reference is not None:
        ref_dir = out / f"{case.name}_reference"
        ref_code, ref_text = _run(ref_dir, case.reference, seed, layout)
        if ref_code != 0:
            return {**record, "survived": False, "held": False, "why": f"reference: {ref_text}"}
        ctx["reference"] = read_run(ref_dir / "bag")
    verdict = case.judge(read_run(out / case.name / "bag"), summary, ctx)
    record.update(verdict)
    record["survived"] = True  # the run ended and every node stopped with exit code 0
    if case.name == "recorder_killed":
        record["messages_lost"] = verdict.get("lost_outside_last_chunk")
    else:
        record["messages_lost"] = int(summary.get("lost", 0))
    record["wall_s"] = round(time.monotonic() - started, 1)
    return record


def config_error_case(out: Path) -> dict[str, Any]:
    """A malformed parameters file: one line naming file and field, exit 2, no run dir."""
    bad = out / "bad_params.yaml"
    bad.write_text("controller:\n  kp_typo: [1.0, 1.0, 1.0, 1.0]\n")
    run_dir = out / "config_error"
    code, text = _run(run_dir, ("--scenario", "normal", "--params", str(bad)), SEED)
    one_line = len(text.splitlines()) == 1 and "Traceback" not in text
    names = "kp_typo" in text and ("bad_params.yaml" in text or "controller" in text)
    return {
        "case": "config_error",
        "what": "a parameters file with an unknown controller parameter",
        "exit_code": code,
        "message": text,
        "held": bool(code == 2 and one_line and names and not run_dir.exists()),
        "survived": True,
        "time_to_detect_s": 0.0,
        "messages_lost": 0,
    }


def markdown(report: dict[str, Any]) -> str:
    f = cell
    lines = [
        "# Reliability",
        "",
        f"{report['totals']['survived']} of {report['totals']['cases']} cases survived, "
        f"{report['totals']['held']} held; {report['totals']['bad_inputs_tried']} bad inputs "
        f"tried, {report['totals']['torques_from_bad_input']} torque commands from bad "
        f"input; {report['totals']['messages_lost']} messages lost outside a killed "
        "recorder's last chunk.",
        "",
        *table_head("case", "what was done", "survived", "held", "detect [s]", "lost", "note"),
    ]
    for c in report["cases"]:
        note = c.get("why", "")
        for key in (
            "hold_displacement_mm",
            "brake_displacement_mm",
            "recovery_speed_of_limit",
            "detect_wall_s",
            "name_wall_s",
            "rogue_messages_relayed",
            "tip_error_max_mm",
            "recovered_messages",
            "torques_from_bad_input",
        ):
            if key in c and c[key] is not None:
                note += f" {key} {f(c[key])};"
        judged = (f(c.get(k)) for k in ("survived", "held", "time_to_detect_s", "messages_lost"))
        lines.append(table_row(c["case"], c["what"], *judged, note.strip()))
    return "\n".join(lines) + "\n"


def benchmark_reliability(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    runs.mkdir(exist_ok=True)
    chosen = [c for c in cases() if not args.cases or c.name in args.cases]
    unknown = set(args.cases or ()) - {c.name for c in cases()} - {"config_error"}
    if unknown:
        print(f"error: --cases: no case {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    results = []
    total = len(chosen) + (1 if not args.cases or "config_error" in args.cases else 0)
    for i, case in enumerate(chosen, 1):
        print(f"[reliability] {i}/{total} {case.name}: {case.what}", flush=True)
        result = run_case(case, runs, args.seed, args.layout)
        results.append(result)
        print(
            f"[reliability]   survived {result.get('survived')}, held {result.get('held')}"
            + (f" ({result['why']})" if result.get("why") else ""),
            flush=True,
        )
    if total > len(chosen):
        with tempfile.TemporaryDirectory() as tmp:
            results.append(config_error_case(Path(tmp)))
    totals = {
        "cases": len(results),
        "survived": sum(1 for r in results if r.get("survived")),
        "held": sum(1 for r in results if r.get("held")),
        "bad_inputs_tried": sum(int(r.get("bad_inputs_sent") or 0) for r in results),
        "torques_from_bad_input": sum(int(r.get("torques_from_bad_input") or 0) for r in results),
        "messages_lost": sum(int(r.get("messages_lost") or 0) for r in results),
    }
    report = {
        "seed": args.seed,
        "layout": args.layout,
        "cases": results,
        "totals": totals,
        "targets": {
            "every_case_survived_and_held": totals["survived"] == totals["cases"]
            and totals["held"] == totals["cases"],
            "zero_torques_from_bad_input": totals["torques_from_bad_input"] == 0,
            "zero_lost_outside_last_chunk": totals["messages_lost"] == 0,
        },
    }
    (out / "reliability.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    (out / "reliability.md").write_text(markdown(report))
    print((out / "reliability.md").read_text())
    print(f"[reliability] wrote {out / 'reliability.json'} and {out / 'reliability.md'}")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=SEED)
    add_layout_argument(parser)
    names = [c.name for c in cases()] + ["config_error"]
    parser.add_argument("--cases", nargs="*", default=None, choices=names, help="default: all")
