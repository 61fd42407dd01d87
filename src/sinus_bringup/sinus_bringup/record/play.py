"""Play a recorded run back into a live graph, as `ros2 bag play` does.

    ./env.sh python -m sinus_bringup.play BAG [--rate R] [--loop] [--topics T ...]
        [--exclude-topics T ...] [--start-offset S] [--remap OLD:=NEW ...] [--clock [HZ]]
        [--wait-for-subscribers [T ...]]

(also the installed `play`, `ros2 run sinus_bringup play ...`). The recorded CDR goes out
as it is, never deserialised, on publishers that offer each topic the QoS it was
recorded with, at the recorded log times scaled by the rate. With `--clock` the player is
the graph's time source: /clock follows the bag's time at every message (and at HZ of
wall time if given), and a recorded /clock is not played, so nodes started with
use_sim_time see the run's time, however fast it is replayed. A diagnosis node fed the
bag's /slave/measured_js and /slave/servo_jf this way reaches the recorded run's
detections (test/test_replay.py).

`--wait-for-subscribers [T ...]` (this player's own option) holds playing back until
each of those topics (default: every played one) has a subscriber, so a node started
just before sees the bag from its first message.

A truncated bag (the recorder was killed) plays what was recovered and says so. Bad
input: one line on stderr, exit 2. SIGINT/SIGTERM or the end of the bag: every reliable
subscriber's acknowledgement is awaited (up to 5 s), a summary line is printed, exit 0.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from sinus_bringup.record.bag_io import (
    BagError,
    BagInfo,
    RawMessage,
    inspect_bag,
    message_class,
    read_raw_messages,
    require_topics,
)
from sinus_common import contract
from sinus_common.conversions import time_msg
from sinus_common.node import GraphNode

NS = 1_000_000_000
# DDS discovery does not carry history and depth, so what the recorder saw offered is
# "unknown, 0" (as in ros2 bag record); the player then keeps this many samples a topic:
# as many as a Fast DDS KEEP_ALL reader holds, so a subscriber that lags (or matches
# late, transient-local) loses nothing the player could have kept (see wait_for_acks).
DEFAULT_DEPTH = 5000
FLUSH_TIMEOUT_S = 5.0
# Flow control: after 4/5 of a reliable KEEP_LAST topic's depth in messages, wait for its
# subscribers' acknowledgements, so its history never drops one not yet acknowledged.
ACK_FRACTION = 0.8
ACK_WAIT_NS = 200_000_000  # the stop flag is looked at between waits of this length
CLOCK_TOPIC = contract.CLOCK.name

_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY = {
    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
    "volatile": DurabilityPolicy.VOLATILE,
}
_LIVELINESS = {
    "automatic": LivelinessPolicy.AUTOMATIC,
    "manual_by_topic": LivelinessPolicy.MANUAL_BY_TOPIC,
}


class PlayError(ValueError):
    """Bad options for this bag; the message is one line."""


def qos_profile(recorded: Sequence[dict[str, Any]], fallback: QoSProfile | None) -> QoSProfile:
    """The rclpy profile to offer a topic with, from its recorded offered QoS profiles.

    The first recorded profile counts (rosbag2 adapts to the recorded offers the same way
    when they agree). Policies the recording leaves unknown or system-default take
    DDS's defaults (reliable, volatile, automatic liveliness); an unknown history is
    KEEP_LAST DEFAULT_DEPTH. No recorded profile: `fallback` (the graph's QoS of a
    topic of this project), else reliable, volatile, KEEP_LAST DEFAULT_DEPTH.
    """
    if not recorded:
        if fallback is not None:
            return fallback
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=DEFAULT_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    rec = recorded[0]
    if rec.get("history") == "keep_all":
        profile = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=max(1, int(rec["depth"])))
    elif rec.get("history") == "keep_last" and int(rec.get("depth", 0)) > 0:
        profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(rec["depth"]))
    else:
        profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEFAULT_DEPTH)
    profile.reliability = _RELIABILITY.get(rec.get("reliability", ""), ReliabilityPolicy.RELIABLE)
    profile.durability = _DURABILITY.get(rec.get("durability", ""), DurabilityPolicy.VOLATILE)
    profile.liveliness = _LIVELINESS.get(rec.get("liveliness", ""), LivelinessPolicy.AUTOMATIC)
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        if rec.get(key) is not None:
            setattr(profile, key, Duration(nanoseconds=int(rec[key])))
    return profile


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """{old: new} of "old:=new" remappings (topic names as in the bag)."""
    remaps: dict[str, str] = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise PlayError(f"--remap {item}: expected OLD:=NEW, e.g. /slave/measured_js:=/x")
        remaps[old] = new
    return remaps


@dataclass(frozen=True)
class PlayedTopic:
    """A bag topic as played: where it goes, its type and the QoS it is offered with."""

    name: str  # in the bag
    out: str  # published on (after --remap)
    msgtype: str
    qos: QoSProfile


@dataclass
class PlayPlan:
    """What to play from a bag: topics, the first bag time, rate, loop and clock."""

    info: BagInfo
    topics: list[PlayedTopic]
    start_ns: int  # bag time at which playing starts (the bag's start + --start-offset)
    rate: float = 1.0
    loop: bool = False
    clock: bool = False
    clock_hz: float = 0.0  # 0: /clock only at the messages
    wait_for: list[str] = field(default_factory=list)  # published topics to wait for
    messages: list[RawMessage] = field(default_factory=list)


_GRAPH_QOS = {t.name: t.qos for t in contract.ALL_TOPICS}


def make_plan(args: argparse.Namespace) -> PlayPlan:
    """Check the options against the bag and read the messages to play (BagError,
    PlayError on bad input)."""
    if not args.rate > 0.0:
        raise PlayError(f"--rate {args.rate:g}: must be > 0")
    if args.start_offset < 0.0:
        raise PlayError(f"--start-offset {args.start_offset:g}: must be >= 0 s")
    clock = args.clock is not None
    if clock and args.clock < 0.0:
        raise PlayError(f"--clock {args.clock:g}: the frequency must be >= 0 Hz")
    remaps = parse_remaps(args.remap or [])
    info = inspect_bag(args.bag)
    if args.topics:
        require_topics(info, args.topics, "play --topics")
    wanted = set(args.topics) if args.topics else set(info.topics)
    wanted -= set(args.exclude_topics or [])
    if clock:
        wanted.discard(CLOCK_TOPIC)  # the player's own /clock replaces the recorded one
    unknown = sorted(set(remaps) - set(info.topics))
    if unknown:
        raise PlayError(f"--remap: the bag has no topic {', '.join(unknown)}")
    topics: list[PlayedTopic] = []
    outs: dict[str, str] = {}
    for name in sorted(wanted):
        msgtype = info.topics[name]
        out = remaps.get(name, name)
        if clock and out == CLOCK_TOPIC:
            raise PlayError(f"--remap {name}:={out}: --clock publishes {CLOCK_TOPIC} itself")
        if outs.setdefault(out, msgtype) != msgtype:
            raise PlayError(f"--remap: {out} would carry both {outs[out]} and {msgtype}")
        try:
            message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            raise BagError(info.path, f"topic {name}: unknown message type {msgtype}") from None
        topics.append(
            PlayedTopic(
                name,
                out,
                msgtype,
                qos_profile(info.offered_qos.get(name, []), _GRAPH_QOS.get(name)),
            )
        )
    if not topics:
        raise PlayError(f"{info.path}: no topic left to play after --topics/--exclude-topics")
    wait_for: list[str] = []
    if args.wait_for_subscribers is not None:
        wait_for = list(args.wait_for_subscribers) or [t.out for t in topics]
        unplayed = [w for w in wait_for if w not in outs]
        if unplayed:
            raise PlayError(f"--wait-for-subscribers: {', '.join(unplayed)} is not played")
    start_ns = info.start_ns + round(args.start_offset * NS)
    if start_ns > info.end_ns:
        raise PlayError(
            f"--start-offset {args.start_offset:g}: past the bag's end "
            f"({info.duration_ns / NS:.3f} s of bag time)"
        )
    played = [t.name for t in topics]
    messages = [m for m in read_raw_messages(info.path, played) if m.log_time_ns >= start_ns]
    if not messages:
        raise PlayError(
            f"{info.path}: no message of {', '.join(played)} at or after "
            f"--start-offset {args.start_offset:g} s"
        )
    return PlayPlan(
        info=info,
        topics=topics,
        start_ns=start_ns,
        rate=float(args.rate),
        loop=bool(args.loop),
        clock=clock,
        clock_hz=float(args.clock or 0.0),
        wait_for=wait_for,
        messages=messages,
    )


_STOP = threading.Event()


def _request_stop(_signum: int, _frame: object) -> None:
    # Only a flag (as node_support.run does): the play loop waits on it between messages.
    _STOP.set()


@dataclass
class PlayStats:
    messages: int = 0
    bag_ns: int = 0  # bag time covered, summed over passes
    wall_s: float = 0.0
    passes: int = 0


class Player(GraphNode):
    """Publishes a PlayPlan's messages at their (scaled) log times; /clock if asked."""

    def __init__(self, plan: PlayPlan) -> None:
        super().__init__("player")
        self.plan = plan
        self.publish_on: dict[str, Callable[[Any], None]] = {}
        self.publishers_: dict[str, Any] = {}
        for t in plan.topics:
            topic = contract.Topic(t.out, t.msgtype, contract.STREAM)
            self.publish_on[t.name] = self.counted_publisher(
                topic, message_class(t.msgtype), qos=t.qos
            )
            self.publishers_[t.name] = self._publishers_to_flush[-1]
        self.unacked = dict.fromkeys(self.publishers_, 0)
        self.ack_every = {
            t.name: max(1, int(ACK_FRACTION * t.qos.depth))
            for t in plan.topics
            if t.qos.reliability == ReliabilityPolicy.RELIABLE
            and t.qos.history == HistoryPolicy.KEEP_LAST
        }
        self.waited_for = [p for p in self.publishers_.values() if p.topic_name in plan.wait_for]
        self.publish_clock: Callable[[Any], None] | None = None
        if plan.clock:
            self.publish_clock = self.counted_publisher(contract.CLOCK, Clock)
        self.last_clock_ns: int | None = None
        self.pass_start = time.monotonic()
        self.next_tick = self.pass_start

    def clock_at(self, t_ns: int) -> None:
        """/clock at bag time t_ns, never going back within a pass."""
        if self.publish_clock is None:
            return
        if self.last_clock_ns is not None and t_ns <= self.last_clock_ns:
            return
        self.last_clock_ns = t_ns
        self.publish_clock(Clock(clock=time_msg(t_ns)))

    def bag_time(self, wall: float) -> int:
        """The bag time [ns] that monotonic time `wall` stands for in the current pass."""
        return self.plan.start_ns + round((wall - self.pass_start) * self.plan.rate * NS)

    def wait_until(self, due: float) -> bool:
        """Sleep until monotonic time `due` (a message's turn), ticking /clock at clock_hz
        of wall time meanwhile; False when asked to stop."""
        period = 1.0 / self.plan.clock_hz if self.plan.clock and self.plan.clock_hz > 0 else 0.0
        while True:
            now = time.monotonic()
            wake = due
            if period:
                if now >= self.next_tick:
                    self.clock_at(self.bag_time(min(now, due)))
                    while self.next_tick <= now:
                        self.next_tick += period
                wake = min(wake, self.next_tick)
            if now >= due:
                return not _STOP.is_set()
            if _STOP.wait(wake - now):
                return False

    def play_pass(self, stats: PlayStats) -> bool:
        """One pass over the messages; False when stopped before its end."""
        plan = self.plan
        self.pass_start = self.next_tick = time.monotonic()
        self.last_clock_ns = None
        scale = 1.0 / (plan.rate * NS)
        last_ns = plan.start_ns
        for m in plan.messages:
            if not self.wait_until(self.pass_start + (m.log_time_ns - plan.start_ns) * scale):
                stats.bag_ns += last_ns - plan.start_ns
                return False
            self.clock_at(m.log_time_ns)
            self.publish_on[m.topic](m.data)  # the recorded CDR, as it is
            stats.messages += 1
            self.unacked[m.topic] += 1
            if self.unacked[m.topic] >= self.ack_every.get(
                m.topic, sys.maxsize
            ) and not self.wait_for_acks(m.topic):
                stats.bag_ns += m.log_time_ns - plan.start_ns
                return False
            last_ns = m.log_time_ns
        stats.bag_ns += last_ns - plan.start_ns
        stats.passes += 1
        return True

    def wait_for_acks(self, topic: str) -> bool:
        """Hold on until `topic`'s reliable subscribers acknowledged what was sent; False
        when asked to stop meanwhile.

        A subscriber that cannot keep up (a diagnosis node fed at --rate 3 steps at a
        fraction of that) would otherwise lose samples once its history is full: a
        KEEP_LAST reader drops its oldest (nothing to do about that here), a KEEP_ALL
        reader stops acknowledging (Fast DDS holds 5000 a topic) and this publisher's
        KEEP_LAST history would drop the oldest not yet acknowledged. So after 4/5 of
        its depth in messages the player waits for the acknowledgements, and the replay
        slows to what the subscriber takes instead of losing steps. A wait for
        acknowledgements costs up to a few hundred ms even when the subscriber keeps up
        (they come with DDS heartbeats), hence not after every message.
        """
        self.unacked[topic] = 0
        publisher = self.publishers_[topic]
        while not publisher.wait_for_all_acked(Duration(nanoseconds=ACK_WAIT_NS)):
            if _STOP.is_set():
                return False
        return not _STOP.is_set()

    def wait_for_subscribers(self) -> bool:
        """Wait until each topic of --wait-for-subscribers has a subscriber (the node to
        feed has been discovered), so nothing goes out unheard; False when stopped."""
        while not all(p.get_subscription_count() > 0 for p in self.waited_for):
            if _STOP.wait(0.02):
                return False
        return True

    def play(self) -> PlayStats:
        stats = PlayStats()
        if not self.wait_for_subscribers():
            return stats
        t0 = time.monotonic()
        while self.play_pass(stats) and self.plan.loop and not _STOP.is_set():
            pass
        stats.wall_s = time.monotonic() - t0
        return stats


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the player's own arguments, the --ros-args ... [--] blocks) of a command line.

    Not rclpy's remove_ros_args: that also takes bare "old:=new" words, which here are
    --remap values (and would otherwise remap the player node's own topics too).
    """
    ours: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
            ros.append(arg)
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            ours.append(arg)
    return ours, ros


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="play",
        description="Play a rosbag2 MCAP bag (or a bare .mcap, or what a killed recorder "
        "left) into a live graph, with the recorded QoS and timing.",
    )
    parser.add_argument("bag", type=Path, help="rosbag2 directory or .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="time scale (2: twice as fast)")
    parser.add_argument("--loop", action="store_true", help="play again from the start, forever")
    parser.add_argument("--topics", nargs="+", metavar="T", help="play only these topics")
    parser.add_argument(
        "--exclude-topics", nargs="+", metavar="T", default=[], help="do not play these topics"
    )
    parser.add_argument(
        "--start-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="skip the first S seconds of bag time",
    )
    parser.add_argument(
        "--remap", nargs="+", metavar="OLD:=NEW", default=[], help="publish OLD on NEW"
    )
    parser.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=0.0,
        default=None,
        metavar="HZ",
        help="publish /clock from the bag's time at every message (and at HZ of wall time "
        "if given); the recorded /clock is then not played",
    )
    parser.add_argument(
        "--wait-for-subscribers",
        nargs="*",
        metavar="T",
        default=None,
        help="start only once each topic T (as published, after --remap; none given: "
        "every played topic) has a subscriber: the nodes to feed are up and discovered",
    )
    return parser.parse_args(list(argv))


def main(argv: Sequence[str] | None = None) -> int:
    """Play a bag; 0 at its end or on SIGINT/SIGTERM, 2 on bad input (one line on stderr)."""
    full = list(sys.argv[1:] if argv is None else argv)
    ours, ros_args = split_ros_args(full)
    args = parse_args(ours)
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    _STOP.clear()
    for sig in previous:
        signal.signal(sig, _request_stop)
    try:
        return _play(args, ros_args)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _play(args: argparse.Namespace, ros_args: list[str]) -> int:
    try:
        plan = make_plan(args)
    except (BagError, PlayError) as exc:
        print(f"play: {exc}", file=sys.stderr)
        return 2
    if plan.info.truncated:
        print(f"play: {plan.info.recovery_note}", flush=True)
    if _STOP.is_set():
        return 0
    try:
        rclpy.init(args=["play", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rclpy's RCL errors on bad --ros-args
        print(f"play: --ros-args: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    player: Player | None = None
    stats = PlayStats()
    try:
        player = Player(plan)
        stats = player.play()
    finally:
        # As node_support.run: no signal may cut the wait for the acknowledgements.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if player is not None:
            player.flush(FLUSH_TIMEOUT_S)
            player.write_stats()
            player.destroy_node()
        rclpy.try_shutdown()
    print(
        f"played {stats.messages} messages of {len(plan.topics)} topics, "
        f"{stats.bag_ns / NS:.3f} s of bag time in {stats.wall_s:.3f} s"
        + (f" ({stats.passes} passes)" if plan.loop else ""),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
