"""What `play` plays: its command line, checked against the bag, as a PlayPlan.

The options (`parse_args`, with the --ros-args blocks split off first by
`split_ros_args`), the QoS each topic is offered with (`qos_profile`, from what the bag
recorded) and `make_plan`, which reads the messages to play. Bad input raises PlayError
or BagError with a one-line message. The node that plays a plan is
`sinus_bringup.record.player`; the command is `sinus_bringup.record.play`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from sinus_bringup.record.bag_io import (
    BagError,
    BagInfo,
    RawMessage,
    inspect_bag,
    message_class,
    read_raw_messages,
    require_topics,
)
from sinus_bringup.record.live import add_live_argument
from sinus_common import contract

NS = 1_000_000_000
# DDS discovery does not carry history and depth, so what the recorder saw offered is
# "unknown, 0" (as in ros2 bag record); the player then keeps this many samples a topic:
# as many as a Fast DDS KEEP_ALL reader holds, so a subscriber that lags (or matches
# late, transient-local) loses nothing the player could have kept (see
# player.Player.wait_for_acks).
DEFAULT_DEPTH = 5000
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
    live_port: int = 0  # also serve what is played at ws://localhost:PORT (0: no)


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
        live_port=int(args.live or 0),
    )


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
    add_live_argument(parser, "what is played, as a run started with --live does,")
    return parser.parse_args(list(argv))
