"""The player node: publishes a PlayPlan's recorded CDR at the (scaled) log times.

Publishers offer each topic the QoS of its PlayedTopic; with the plan's clock, /clock
follows the bag's time. STOP (set by `request_stop`, the command's SIGINT/SIGTERM
handler) is looked at between messages and while waiting. The command that makes the
plan and runs this node is `sinus_bringup.record.play`.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from sinus_bringup.record.bag_io import message_class
from sinus_bringup.record.live import LiveView
from sinus_bringup.record.play_plan import NS, PlayPlan
from sinus_common import contract
from sinus_common.conversions import time_msg
from sinus_common.node import GraphNode

FLUSH_TIMEOUT_S = 5.0
# Flow control: after 4/5 of a reliable KEEP_LAST topic's depth in messages, wait for its
# subscribers' acknowledgements, so its history never drops one not yet acknowledged.
ACK_FRACTION = 0.8
ACK_WAIT_NS = 200_000_000  # the stop flag is looked at between waits of this length

STOP = threading.Event()


def request_stop(_signum: int, _frame: object) -> None:
    # Only a flag (as node_support.run does): the play loop waits on it between messages.
    STOP.set()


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
        # --live: what is published also goes to the live view, by its published name
        self.live: LiveView | None = None
        self.live_name = {t.name: t.out for t in plan.topics}
        if plan.live_port:
            self.live = LiveView(
                plan.live_port,
                topics=[contract.Topic(t.out, t.msgtype, contract.STREAM) for t in plan.topics],
            )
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
                return not STOP.is_set()
            if STOP.wait(wake - now):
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
            if self.live is not None:
                self.live.log(self.live_name[m.topic], m.log_time_ns, m.data)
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
            if STOP.is_set():
                return False
        return not STOP.is_set()

    def wait_for_subscribers(self) -> bool:
        """Wait until each topic of --wait-for-subscribers has a subscriber (the node to
        feed has been discovered), so nothing goes out unheard; False when stopped."""
        while not all(p.get_subscription_count() > 0 for p in self.waited_for):
            if STOP.wait(0.02):
                return False
        return True

    def destroy_node(self) -> None:
        if self.live is not None:
            self.live.close()
        super().destroy_node()

    def play(self) -> PlayStats:
        stats = PlayStats()
        if not self.wait_for_subscribers():
            return stats
        t0 = time.monotonic()
        while self.play_pass(stats) and self.plan.loop and not STOP.is_set():
            pass
        stats.wall_s = time.monotonic() - t0
        return stats
