"""The player: options, QoS, and playing a small bag to an in-process listener.

The bags are made with BagWriter (50 Hz, 1 s: a measurement, a command and a recorded
/clock per step). Each test that plays takes a ROS domain of its own with localhost-only
discovery (sinus_bringup.run.processes), runs the player as a process (the installed
executable or `python -m`) and stops it; the listener spins until what it waits for came
or a deadline passed.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from sinus_bringup.record import play, play_plan
from sinus_bringup.record.bag_io import (
    TYPESTORE,
    BagWriter,
    RawMessage,
    inspect_bag,
    read_raw_messages,
)
from sinus_bringup.run import processes
from sinus_common import contract
from sinus_common.testing import Listening, joint_state_cdr

STEP_NS = 20_000_000  # 50 Hz
STEPS = 51  # 0 .. 1.0 s
RECORDED_CLOCK_OFFSET_NS = 500 * 10**9  # the recorded /clock is told apart by its values
MEASURED = contract.MEASURED_JS.name
COMMAND = contract.SERVO_JF.name


def measured_cdr(t_ns: int, value: float) -> bytes:
    """A JointState whose positions are `value` and efforts `-value` (no velocities)."""
    return joint_state_cdr(t_ns, np.full(4, value), (), np.full(4, -value))


def clock_cdr(t_ns: int) -> bytes:
    cls = TYPESTORE.types["rosgraph_msgs/msg/Clock"]
    stamp = TYPESTORE.types["builtin_interfaces/msg/Time"]
    msg = cls(clock=stamp(sec=t_ns // 10**9, nanosec=t_ns % 10**9))
    return bytes(TYPESTORE.serialize_cdr(msg, "rosgraph_msgs/msg/Clock"))


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("play") / "bag"
    with BagWriter(path, flush_period_s=None) as writer:
        for topic in (contract.CLOCK, contract.MEASURED_JS, contract.SERVO_JF):
            writer.add_topic(topic.name, topic.msgtype, [topic.qos])
        for k in range(STEPS):
            t = k * STEP_NS
            writer.write(contract.CLOCK.name, t, clock_cdr(t + RECORDED_CLOCK_OFFSET_NS))
            writer.write(MEASURED, t, measured_cdr(t, float(k)))
            writer.write(COMMAND, t + 1_000_000, measured_cdr(t, k + 0.5))
            if k == 30:
                writer.flush()  # two chunks, so a cut can fall between them
    return path


def recorded(bag: Path, topic: str) -> list[RawMessage]:
    return list(read_raw_messages(bag, [topic]))


# --- options, QoS, the plan (no ROS traffic) --------------------------------------------


def test_qos_from_what_the_recorder_saw_offered() -> None:
    """The recorder stores what discovery says: history unknown, depth 0."""
    profile = play_plan.qos_profile(
        [
            {
                "history": "unknown",
                "depth": 0,
                "reliability": "reliable",
                "durability": "transient_local",
                "deadline": None,
                "lifespan": 250_000_000,
                "liveliness": "automatic",
                "liveliness_lease_duration": None,
            },
            {"history": "keep_last", "depth": 5, "reliability": "best_effort"},
        ],
        None,
    )
    assert profile.history == HistoryPolicy.KEEP_LAST
    assert profile.depth == play_plan.DEFAULT_DEPTH
    assert profile.reliability == ReliabilityPolicy.RELIABLE
    assert profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert profile.lifespan == Duration(nanoseconds=250_000_000)


def test_qos_keeps_a_recorded_history_and_falls_back_to_the_graph() -> None:
    profile = play_plan.qos_profile(
        [{"history": "keep_last", "depth": 7, "reliability": "best_effort"}], None
    )
    assert (profile.depth, profile.reliability) == (7, ReliabilityPolicy.BEST_EFFORT)
    assert profile.durability == DurabilityPolicy.VOLATILE
    assert play_plan.qos_profile([], contract.DIAGNOSTICS.qos) == contract.DIAGNOSTICS.qos


def test_recorded_qos_is_what_the_plan_offers(bag: Path) -> None:
    plan = play_plan.make_plan(play_plan.parse_args([str(bag)]))
    offered = {t.name: t.qos for t in plan.topics}
    assert offered[MEASURED].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert offered[MEASURED].reliability == ReliabilityPolicy.RELIABLE
    assert offered[MEASURED].depth == contract.STREAM_DEPTH


def test_remaps_and_ros_args_are_told_apart() -> None:
    assert play_plan.parse_remaps(["/a:=/b", "/c:=/d"]) == {"/a": "/b", "/c": "/d"}
    with pytest.raises(play_plan.PlayError, match="OLD:=NEW"):
        play_plan.parse_remaps(["/a=/b"])
    ours, ros = play_plan.split_ros_args(
        ["BAG", "--remap", "/a:=/b", "--ros-args", "-p", "stats_dir:=/x", "--", "--loop"]
    )
    assert ours == ["BAG", "--remap", "/a:=/b", "--loop"]
    assert ros == ["--ros-args", "-p", "stats_dir:=/x"]


def test_plan_filters_offsets_and_remaps(bag: Path) -> None:
    args = play_plan.parse_args(
        [str(bag), "--clock", "--start-offset", "0.5", "--remap", f"{MEASURED}:=/replayed"]
    )
    plan = play_plan.make_plan(args)
    assert [(t.name, t.out) for t in plan.topics] == [(MEASURED, "/replayed"), (COMMAND, COMMAND)]
    assert plan.start_ns == 500_000_000
    assert plan.messages[0].log_time_ns == 500_000_000
    assert len(plan.messages) == 2 * 26
    assert (plan.clock, plan.clock_hz) == (True, 0.0)
    plan = play_plan.make_plan(play_plan.parse_args([str(bag), "--exclude-topics", COMMAND]))
    assert [t.name for t in plan.topics] == [contract.CLOCK.name, MEASURED]  # /clock as recorded
    plan = play_plan.make_plan(
        play_plan.parse_args([str(bag), "--topics", COMMAND, "--clock", "40"])
    )
    assert [t.name for t in plan.topics] == [COMMAND] and plan.clock_hz == 40.0


@pytest.mark.parametrize(
    ("options", "says"),
    [
        (["--topics", "/nope"], "lacks topics /nope (needed by play --topics)"),
        (["--remap", "/nope:=/x"], "the bag has no topic /nope"),
        (["--remap", "bad"], "expected OLD:=NEW"),
        (["--rate", "0"], "--rate 0: must be > 0"),
        (["--start-offset", "5"], "past the bag's end"),
        (["--clock", "--remap", f"{MEASURED}:=/clock"], "publishes /clock itself"),
        (["--wait-for-subscribers", "/nope"], "/nope is not played"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(
    bag: Path, options: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert play.main([str(bag), *options]) == 2
    err = capsys.readouterr().err
    assert err.startswith("play: ") and err.count("\n") == 1
    assert says in err


def test_bad_bags_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap" * 20)
    (tmp_path / "empty").mkdir()
    for path, says in [
        (tmp_path / "nope", "no such file or directory"),
        (tmp_path / "empty", "not a bag"),
        (garbage, "not an MCAP file"),
    ]:
        assert play.main([str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"play: {path}: ") and err.count("\n") == 1
        assert says in err


# --- playing to a listener ----------------------------------------------------------------


LISTEN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class Listener(Listening):
    """Raw subscriptions to a few topics; what came, with its monotonic arrival time."""

    def __init__(self, context: Any, raw_topics: dict[str, type], clock: bool = False) -> None:
        super().__init__(context, "listener")
        self.got: dict[str, list[tuple[float, bytes]]] = {t: [] for t in raw_topics}
        self.clock_ns: list[int] = []
        for topic, cls in raw_topics.items():
            self.node.create_subscription(cls, topic, self._sink(topic), LISTEN_QOS, raw=True)
        if clock:
            self.node.create_subscription(Clock, "/clock", self._on_clock, LISTEN_QOS)

    def _sink(self, topic: str) -> Callable[[bytes], None]:
        def on_message(cdr: bytes) -> None:
            self.got[topic].append((time.monotonic(), bytes(cdr)))

        return on_message

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns.append(msg.clock.sec * 10**9 + msg.clock.nanosec)

    def data(self, topic: str) -> list[bytes]:
        return [cdr for _, cdr in self.got[topic]]


Listen = Callable[..., Listener]  # the `listen` fixture


@pytest.fixture
def listen(rclpy_context: Any) -> Iterator[Listen]:
    made: list[Listener] = []

    def make(raw_topics: dict[str, type], clock: bool = False) -> Listener:
        made.append(Listener(rclpy_context, raw_topics, clock))
        return made[-1]

    yield make
    for listener in made:
        listener.close()


class PlayerProcess:
    """The player as a process in the test's domain; always stopped at the end."""

    def __init__(self, domain: int, args: list[str], *, installed: bool = False) -> None:
        if installed:
            command = [str(processes.executable("sinus_bringup", "play"))]
        else:
            command = [sys.executable, "-m", "sinus_bringup.play"]
        self.process = subprocess.Popen(
            [*command, *args],
            env=processes.ros_environment(domain),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.stdout = ""
        self.stderr = ""

    def running(self) -> bool:
        return self.process.poll() is None

    def finish(self, timeout_s: float = 30.0) -> int:
        try:
            self.stdout, self.stderr = self.process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        return self.process.returncode

    def kill(self) -> None:
        if self.running():
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.communicate()


StartPlayer = Callable[..., PlayerProcess]  # the `start_player` fixture


@pytest.fixture
def start_player(ros_domain: int) -> Iterator[StartPlayer]:
    started: list[PlayerProcess] = []

    def start(*args: str, installed: bool = False) -> PlayerProcess:
        # Playing starts once the listener is discovered: no message goes out unheard.
        cut = args.index("--ros-args") if "--ros-args" in args else len(args)
        command = [*args[:cut], "--wait-for-subscribers", *args[cut:]]
        started.append(PlayerProcess(ros_domain, command, installed=installed))
        return started[-1]

    yield start
    for p in started:
        p.kill()


def test_plays_the_recorded_bytes_in_order_at_the_rate(
    bag: Path, listen: Listen, start_player: StartPlayer
) -> None:
    from sensor_msgs.msg import JointState

    listener = listen({MEASURED: JointState, COMMAND: JointState, contract.CLOCK.name: Clock})
    player = start_player(str(bag), "--rate", "2", installed=True)  # as `ros2 run` starts it
    assert listener.spin_until(
        lambda: len(listener.got[MEASURED]) == STEPS and len(listener.got[COMMAND]) == STEPS,
        30.0,
    ), f"got {[len(v) for v in listener.got.values()]}"
    assert player.finish() == 0, player.stderr
    assert listener.data(MEASURED) == [m.data for m in recorded(bag, MEASURED)]
    assert listener.data(COMMAND) == [m.data for m in recorded(bag, COMMAND)]
    assert listener.spin_until(lambda: len(listener.got[contract.CLOCK.name]) == STEPS, 10.0)
    assert listener.data(contract.CLOCK.name) == [
        m.data for m in recorded(bag, contract.CLOCK.name)
    ]
    summary = player.stdout.strip().splitlines()[-1]
    assert summary.startswith("played 153 messages of 3 topics, 1.001 s of bag time in ")
    # 1.001 s of bag time at rate 2 takes 0.5 s: the player paces on the monotonic clock,
    # so a loaded machine can make it later, never sooner (arrival spacing at the
    # listener can bunch up under load, so it is not what is judged).
    took = float(summary.split(" in ")[1].split()[0])
    assert took >= 0.5 * 1.001 * 0.98


def test_clock_follows_the_bag_and_replaces_the_recorded_one(
    bag: Path, listen: Listen, start_player: StartPlayer
) -> None:
    from sensor_msgs.msg import JointState

    listener = listen({COMMAND: JointState}, clock=True)
    player = start_player(str(bag), "--clock", "--topics", COMMAND, "--rate", "4")
    assert listener.spin_until(lambda: len(listener.got[COMMAND]) == STEPS, 30.0)
    assert player.finish() == 0, player.stderr
    command_times = [m.log_time_ns for m in recorded(bag, COMMAND)]
    assert listener.spin_until(lambda: len(listener.clock_ns) >= len(command_times), 10.0)
    assert listener.clock_ns == command_times  # one /clock per message, at its log time
    assert "of 1 topics" in player.stdout


def test_clock_ticks_at_its_frequency_between_messages(
    bag: Path, listen: Listen, start_player: StartPlayer
) -> None:
    from sensor_msgs.msg import JointState

    listener = listen({COMMAND: JointState}, clock=True)
    player = start_player(str(bag), "--clock", "200", "--topics", COMMAND)
    assert listener.spin_until(lambda: len(listener.got[COMMAND]) == STEPS, 30.0)
    assert player.finish() == 0, player.stderr
    last = recorded(bag, COMMAND)[-1].log_time_ns
    assert listener.spin_until(
        lambda: bool(listener.clock_ns) and listener.clock_ns[-1] == last, 10
    )
    clock = listener.clock_ns
    assert clock == sorted(clock) and clock[-1] == recorded(bag, COMMAND)[-1].log_time_ns
    assert max(clock) < RECORDED_CLOCK_OFFSET_NS  # never the recorded /clock
    assert len(clock) > STEPS + 100  # ~200 ticks over the 1 s of wall time, plus messages


def test_start_offset_exclude_and_remap(
    bag: Path, tmp_path: Path, listen: Listen, start_player: StartPlayer
) -> None:
    from sensor_msgs.msg import JointState

    listener = listen({"/replayed/measured_js": JointState})
    player = start_player(
        str(bag),
        *("--rate", "4", "--start-offset", "0.5", "--exclude-topics", COMMAND, "/clock"),
        *("--remap", f"{MEASURED}:=/replayed/measured_js"),
        *("--ros-args", "-p", f"stats_dir:={tmp_path}"),
    )
    later = [m.data for m in recorded(bag, MEASURED) if m.log_time_ns >= 500_000_000]
    assert listener.spin_until(lambda: len(listener.got["/replayed/measured_js"]) == 26, 30.0)
    assert player.finish() == 0, player.stderr
    assert listener.data("/replayed/measured_js") == later
    stats = (tmp_path / "player.json").read_text()
    assert '"/replayed/measured_js": 26' in stats and COMMAND not in stats


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_loop_until_stopped_exits_0_without_traceback(
    bag: Path, listen: Listen, start_player: StartPlayer, stop: signal.Signals
) -> None:
    from sensor_msgs.msg import JointState

    listener = listen({MEASURED: JointState})
    player = start_player(str(bag), "--loop", "--rate", "5", "--topics", MEASURED)
    assert listener.spin_until(lambda: len(listener.got[MEASURED]) > STEPS + 10, 30.0)
    infos = listener.node.get_publishers_info_by_topic(MEASURED)
    assert [i.qos_profile.durability for i in infos] == [DurabilityPolicy.TRANSIENT_LOCAL]
    assert [i.qos_profile.reliability for i in infos] == [ReliabilityPolicy.RELIABLE]
    player.process.send_signal(stop)
    assert player.finish(15.0) == 0, player.stderr
    assert "Traceback" not in player.stderr
    assert listener.data(MEASURED)[STEPS] == recorded(bag, MEASURED)[0].data  # second pass
    assert " passes)" in player.stdout.strip().splitlines()[-1]


def test_truncated_bag_plays_what_was_recovered(
    bag: Path, tmp_path: Path, listen: Listen, start_player: StartPlayer
) -> None:
    from sensor_msgs.msg import JointState

    killed = tmp_path / "killed"
    killed.mkdir()
    data = (bag / "bag.mcap").read_bytes()
    (killed / "bag.mcap").write_bytes(data[: len(data) // 2])
    info = inspect_bag(killed)
    assert info.truncated
    kept = [m.data for m in recorded(killed, MEASURED)]
    assert 0 < len(kept) < STEPS
    listener = listen({MEASURED: JointState})
    player = start_player(str(killed), "--rate", "4", "--topics", MEASURED)
    assert listener.spin_until(lambda: len(listener.got[MEASURED]) == len(kept), 30.0)
    assert player.finish() == 0, player.stderr
    assert listener.data(MEASURED) == kept
    assert f"play: {info.recovery_note}" in player.stdout


def test_bad_bag_exits_2_with_one_line(tmp_path: Path, ros_domain: int) -> None:
    shutil.rmtree(tmp_path, ignore_errors=True)
    result = subprocess.run(
        [str(processes.executable("sinus_bringup", "play")), str(tmp_path)],
        env=processes.ros_environment(ros_domain),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr == f"play: {tmp_path}: no such file or directory\n"


def test_a_subscriber_that_lags_loses_nothing(
    tmp_path: Path, listen: Listen, start_player: StartPlayer
) -> None:
    """More messages than a KEEP_ALL reader holds (5000), taken at ~1 ms each: the player
    waits for acknowledgements instead of letting its history drop them."""
    n = 6500
    path = tmp_path / "long"
    with BagWriter(path, flush_period_s=None) as writer:
        writer.add_topic("/count", "std_msgs/msg/UInt32", [contract.qos_profile(contract.STREAM)])
        cls = TYPESTORE.types["std_msgs/msg/UInt32"]
        for i in range(n):
            cdr = bytes(TYPESTORE.serialize_cdr(cls(data=i), "std_msgs/msg/UInt32"))
            writer.write("/count", i * 100_000, cdr)  # 10 kHz: 0.65 s of bag time
    from std_msgs.msg import UInt32

    listener = listen({})
    got: list[int] = []

    def slow(msg: UInt32) -> None:
        end = time.perf_counter() + 0.001  # a node busy with each message
        while time.perf_counter() < end:
            pass
        got.append(msg.data)

    keep_all = QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    listener.node.create_subscription(UInt32, "/count", slow, keep_all)
    player = start_player(str(path), "--rate", "10")
    assert listener.spin_until(lambda: len(got) >= n, 60.0), f"{len(got)} of {n}"
    assert player.finish() == 0, player.stderr
    assert got == list(range(n))
