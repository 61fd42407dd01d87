"""Play a recorded run back into a live graph, as `ros2 bag play` does.

    ./env.sh python -m sinus_bringup.play BAG [--rate R] [--loop] [--topics T ...]
        [--exclude-topics T ...] [--start-offset S] [--remap OLD:=NEW ...] [--clock [HZ]]
        [--wait-for-subscribers [T ...]] [--live [PORT]]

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

The options and what they make of the bag: `record.play_plan`; the node: `record.player`.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

import rclpy
from rclpy.signals import SignalHandlerOptions

from sinus_bringup.record.bag_io import BagError
from sinus_bringup.record.live import LiveError
from sinus_bringup.record.play_plan import NS, PlayError, make_plan, parse_args, split_ros_args
from sinus_bringup.record.player import FLUSH_TIMEOUT_S, STOP, Player, PlayStats, request_stop


def main(argv: Sequence[str] | None = None) -> int:
    """Play a bag; 0 at its end or on SIGINT/SIGTERM, 2 on bad input (one line on stderr)."""
    full = list(sys.argv[1:] if argv is None else argv)
    ours, ros_args = split_ros_args(full)
    args = parse_args(ours)
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    STOP.clear()
    for sig in previous:
        signal.signal(sig, request_stop)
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
    if STOP.is_set():
        return 0
    try:
        rclpy.init(args=["play", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rclpy's RCL errors on bad --ros-args
        print(f"play: --ros-args: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    player: Player | None = None
    stats = PlayStats()
    try:
        try:
            player = Player(plan)
        except LiveError as exc:
            print(f"play: --live: {exc}", file=sys.stderr)
            return 2
        if player.live is not None:
            print(f"play: live view at {player.live.url}", flush=True)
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
