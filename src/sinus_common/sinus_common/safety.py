"""Fail-safe building blocks the nodes share: watchdogs, intruder watches, input statuses.

When the system doubts, the slave holds still and says why. A node that moves the slave
(plant, controller) keeps one `Watchdog` per stream it depends on and one `IntruderWatch`
per stream only one node may publish; every subscriber keeps an `InputGate`
(input_checks). Each of them turns into one DiagnosticStatus (`status_*` below), so the
statuses read the same whichever node publishes them:

- a watchdog: OK while data comes, STALE "no <what> for 41 ms (limit 30 ms)" when it
  stopped, back to OK by itself when data returns;
- an intruder watch: ERROR "intruder on /slave/servo_jf: /rogue (expected controller)"
  while another node publishes there;
- a gate: OK "all N accepted", WARN "dropped K bad messages (...)" naming the last one.

Pure Python; the graph query is passed in as a function, so the tests drive it without
ROS. Levels are diagnostic_msgs' OK 0, WARN 1, ERROR 2, STALE 3.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from sinus_common.gates import REASONS, InputGate

OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass
class Watchdog:
    """Trips when nothing was fed for more than `timeout_ns` (of whatever clock the node
    feeds it with: message time in lock-step, the node's clock in real time)."""

    what: str
    timeout_ns: int
    last_ns: int | None = None
    tripped: bool = False
    trips: int = 0
    tripped_at_ns: int | None = None

    def feed(self, now_ns: int) -> bool:
        """Data arrived at now_ns. True when this ends a trip (the stream recovered)."""
        recovered = self.tripped
        self.last_ns = now_ns
        self.tripped = False
        return recovered

    def silence_ns(self, now_ns: int) -> int:
        """How long nothing came (0 before the first feed: nothing was expected yet)."""
        return 0 if self.last_ns is None else max(0, now_ns - self.last_ns)

    def check(self, now_ns: int) -> bool:
        """True while tripped (silent for more than the timeout); counts each new trip."""
        if self.silence_ns(now_ns) > self.timeout_ns and not self.tripped:
            self.tripped = True
            self.trips += 1
            self.tripped_at_ns = now_ns
        return self.tripped

    def message(self, now_ns: int) -> str:
        if not self.tripped:
            return f"{self.what} arriving"
        return (
            f"no {self.what} for {self.silence_ns(now_ns) * 1e-6:.0f} ms "
            f"(limit {self.timeout_ns * 1e-6:g} ms)"
        )


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"

#: A graph query: the node names (with namespace, e.g. "/master") publishing on a topic,
#: one per endpoint; an endpoint whose node discovery has not named yet has a name
#: containing UNKNOWN_NODE.
PublisherQuery = Callable[[str], Sequence[str]]


def publisher_names(node: object) -> PublisherQuery:
    """The PublisherQuery of an rclpy node (its view of the ROS graph)."""

    def query(topic: str) -> list[str]:
        infos = node.get_publishers_info_by_topic(topic)  # type: ignore[attr-defined]
        return [_full_name(i.node_namespace, i.node_name) for i in infos]

    return query


def _expected(name: str, expected: Iterable[str]) -> bool:
    return name.rsplit("/", 1)[-1] in tuple(expected)


def only_expected(query: PublisherQuery, topic: str, expected: Iterable[str]) -> bool:
    """True when the graph shows publishers on `topic`, every one of them named and
    expected: what a restarted node's new stream waits for before it is adopted."""
    names = list(query(topic))
    return bool(names) and all(UNKNOWN_NODE not in n and _expected(n, expected) for n in names)


def _full_name(namespace: str, name: str) -> str:
    namespace = namespace.rstrip("/")
    return f"{namespace}/{name}" if name else namespace or "/"


@dataclass
class IntruderWatch:
    """Publishers on `topic` other than the expected node names are intruders."""

    topic: str
    expected: tuple[str, ...]
    intruders: tuple[str, ...] = ()
    detections: int = 0
    detected_at_ns: int | None = None
    history: list[str] = field(default_factory=list)

    def poll(self, query: PublisherQuery, now_ns: int) -> bool:
        """Look at the graph; True while an intruder publishes. New intruders are counted
        and remembered in `history` (by name) with the time they were first seen."""
        # An endpoint discovery has not yet tied to its node is no intruder by name (yet):
        # DDS announces endpoints before the participant's node names.
        names = sorted({n for n in query(self.topic) if UNKNOWN_NODE not in n})
        intruders = tuple(n for n in names if not _expected(n, self.expected))
        new = [n for n in intruders if n not in self.intruders]
        if new:
            self.detections += len(new)
            self.detected_at_ns = now_ns
            self.history.extend(n for n in new if n not in self.history)
        self.intruders = intruders
        return bool(intruders)

    def message(self) -> str:
        if not self.intruders:
            return f"only {', '.join(self.expected)} publishing"
        return (
            f"intruder on {self.topic}: {', '.join(self.intruders)} "
            f"(expected {', '.join(self.expected)}); its messages are ignored, holding"
        )


#: What the middleware gives as a message's publication sequence number when it has none.
SEQUENCE_UNKNOWN = 0


def sequence_number(info: object) -> int | None:
    """The publication sequence number in an rclpy message info (a subscription callback
    taking two arguments gets one), None when there is none."""
    try:
        value = info.get("publication_sequence_number")  # type: ignore[attr-defined]
    except AttributeError:
        return None
    return value if isinstance(value, int) else None


@dataclass
class _Stream:
    """One publisher's messages as the guard sees them: DDS numbers each writer's
    messages 1, 2, 3, ... (a lost message leaves a gap, the order never goes back)."""

    last_seq: int
    first_ns: int
    last_ns: int


@dataclass
class SequenceGuard:
    """Tells, message by message, the expected publisher's messages on `topic` from any
    other's, by their publication sequence numbers (rclpy's message info); no discovery
    needed, so it works from an intruder's first delivered message.

    A message continues, of the streams whose last number is below its own, the one
    with the largest last number, or starts a new stream; streams other than the adopted
    one are forgotten after `clear_after_ns` of silence (a dead stream's numbers must not
    catch a live one's). The first stream is adopted (taken for the expected publisher). A new
    stream replaces it only when it began after the adopted one had been silent for
    `adopt_after_ns` and `confirm` (the graph: only the expected node publishes there,
    named) agrees: a restarted node, whose messages are refused, without suspicion, until
    then (the replaced stream is forgotten). Any other stream is foreign: its messages
    are refused, and the guard is suspicious until none came for `clear_after_ns`. A new
    stream that began while the adopted one paused is foreign as soon as the adopted one
    is heard again. Times are the caller's (a steady wall clock).

    What it cannot tell: a second publisher that sent more messages than the expected one
    before it was first heard (its numbers then run above the adopted stream's and
    continue it), and an intruder that is already publishing when the guard starts, or
    starts while the expected publisher is gone; the graph's watch (IntruderWatch) names
    those.
    """

    topic: str
    adopt_after_ns: int
    clear_after_ns: int
    max_streams: int = 8
    streams: list[_Stream] = field(default_factory=list)
    adopted: _Stream | None = None
    foreign: int = 0  # messages refused
    detections: int = 0  # suspicious episodes begun
    adoptions: int = 0  # streams taken over from a silent one (restarts)
    waiting: int = 0  # messages of a new stream refused until the graph confirmed it
    suspect_since_ns: int | None = None
    last_foreign_ns: int | None = None

    def accept(
        self, seq: int | None, now_ns: int, confirm: Callable[[], bool] | None = None
    ) -> bool:
        """True for a message of the adopted stream (or one without a sequence number).
        `confirm` (None: always) is asked before a new stream replaces a silent one."""
        if seq is None or seq == SEQUENCE_UNKNOWN or seq < 0:
            return True
        # Streams other than the adopted one are forgotten after clear_after_ns of silence:
        # a dead one's numbers must not catch a live one's.
        self.streams = [
            s
            for s in self.streams
            if s is self.adopted or now_ns - s.last_ns <= self.clear_after_ns
        ]
        below = [s for s in self.streams if s.last_seq < seq]
        # the largest last number; on a tie, the adopted stream
        stream = max(below, key=lambda s: (s.last_seq, s is self.adopted)) if below else None
        if stream is None:
            stream = _Stream(seq, now_ns, now_ns)
            self.streams.append(stream)
            if len(self.streams) > self.max_streams:  # forget the longest silent one
                oldest = min(
                    (s for s in self.streams if s is not self.adopted), key=lambda s: s.last_ns
                )
                self.streams.remove(oldest)
        stream.last_seq = seq
        stream.last_ns = now_ns
        if self.adopted is None:
            self.adopted = stream
        elif (
            stream is not self.adopted
            and stream.first_ns - self.adopted.last_ns > self.adopt_after_ns
        ):
            if confirm is not None and not confirm():
                self.waiting += 1
                return False
            self.streams.remove(self.adopted)
            self.adopted = stream
            self.adoptions += 1
        if stream is self.adopted:
            return True
        if not self.suspicious(now_ns):
            self.detections += 1
            self.suspect_since_ns = now_ns
        self.foreign += 1
        self.last_foreign_ns = now_ns
        return False

    def suspicious(self, now_ns: int) -> bool:
        """True while foreign messages come (until clear_after_ns after the last one)."""
        return (
            self.last_foreign_ns is not None
            and now_ns - self.last_foreign_ns <= self.clear_after_ns
        )

    def message(self, now_ns: int) -> str:
        if not self.suspicious(now_ns):
            return f"one publisher on {self.topic}"
        return f"a second publisher on {self.topic}: {self.foreign} of its messages refused"


class IntruderMonitor:
    """A node's watch over the streams only one node may publish, from both sides: each
    message's sequence number (SequenceGuard: at once, and it sorts the intruder's
    messages out) and the ROS graph (IntruderWatch: the intruder's name, once discovery
    tells it). Intruded while either sees one.

    `now_ns` is a steady wall clock; `epoch` (s since the epoch) dates the episode's
    detection and naming for the statuses (`detected_wall_time`, `named_wall_time`).
    """

    def __init__(
        self,
        expected: dict[str, tuple[str, ...]],
        *,
        adopt_after_ns: int,
        clear_after_ns: int,
        epoch: Callable[[], float],
    ) -> None:
        self.watches = {t: IntruderWatch(t, names) for t, names in expected.items()}
        self.guards = {t: SequenceGuard(t, adopt_after_ns, clear_after_ns) for t in expected}
        self.epoch = epoch
        self.intruded = False
        self.episodes = 0
        self.detected_wall_time: float | None = None
        self.named_wall_time: float | None = None

    def on_message(
        self, topic: str, seq: int | None, now_ns: int, query: PublisherQuery | None = None
    ) -> bool:
        """A message on `topic` came with publication sequence number `seq`: True when it
        is the expected publisher's (to be used), False for an intruder's, or a new
        publisher's the graph (`query`) has not confirmed yet (refused)."""
        expected = self.watches[topic].expected
        confirm = None if query is None else (lambda: only_expected(query, topic, expected))
        return self.guards[topic].accept(seq, now_ns, confirm)

    def poll(self, query: PublisherQuery, now_ns: int) -> None:
        for watch in self.watches.values():
            watch.poll(query, now_ns)

    def present(self, now_ns: int) -> bool:
        return any(w.intruders for w in self.watches.values()) or any(
            g.suspicious(now_ns) for g in self.guards.values()
        )

    def update(self, now_ns: int) -> bool:
        """Bring `intruded` up to date; True when it changed (an episode began or ended)."""
        present = self.present(now_ns)
        if present and self.named_wall_time is None and self.names():
            self.named_wall_time = self.epoch()
        if present == self.intruded:
            return False
        self.intruded = present
        if present:
            self.episodes += 1
            self.detected_wall_time = self.epoch()
            self.named_wall_time = self.detected_wall_time if self.names() else None
        else:
            self.detected_wall_time = self.named_wall_time = None
        return True

    def names(self) -> list[str]:
        return [n for w in self.watches.values() for n in w.intruders]

    def describe(self, now_ns: int) -> list[str]:
        """One line per intruded topic: the intruders' names, or that discovery has not
        named the second publisher yet."""
        lines = []
        for topic, watch in self.watches.items():
            expected = ", ".join(watch.expected)
            if watch.intruders:
                lines.append(
                    f"intruder on {topic}: {', '.join(watch.intruders)} (expected {expected})"
                )
            elif self.guards[topic].suspicious(now_ns):
                lines.append(
                    f"intruder on {topic}: a second publisher, not yet named by discovery "
                    f"(expected {expected})"
                )
        if not lines and self.intruded:  # stopped since the last update: clearing
            lines.append("the intruder's messages stopped")
        return lines

    def values(self, now_ns: int) -> dict[str, object]:
        def stamp(t: float | None) -> str:
            return "" if t is None else f"{t:.6f}"

        guards = self.guards.values()
        return {
            "watched": ", ".join(self.watches),
            "intruders": ", ".join(self.names()),
            "unnamed_on": ", ".join(
                t
                for t, g in self.guards.items()
                if g.suspicious(now_ns) and not self.watches[t].intruders
            ),
            "ever_seen": ", ".join(n for w in self.watches.values() for n in w.history),
            "detections": self.episodes,
            "refused_messages": sum(g.foreign for g in guards),
            "detected_wall_time": stamp(self.detected_wall_time),
            "named_wall_time": stamp(self.named_wall_time),
        }


def status_of_watchdog(w: Watchdog, now_ns: int) -> tuple[int, str, dict[str, object]]:
    """(level, message, values) of a watchdog."""
    return (
        STALE if w.tripped else OK,
        w.message(now_ns),
        {
            "timeout_ms": w.timeout_ns * 1e-6,
            "silence_ms": round(w.silence_ns(now_ns) * 1e-6, 3),
            "trips": w.trips,
        },
    )


def status_of_intruders(w: IntruderWatch) -> tuple[int, str, dict[str, object]]:
    return (
        ERROR if w.intruders else OK,
        w.message(),
        {
            "topic": w.topic,
            "expected": ", ".join(w.expected),
            "intruders": ", ".join(w.intruders),
            "ever_seen": ", ".join(w.history),
            "detections": w.detections,
        },
    )


def status_of_gates(gates: Iterable[InputGate]) -> tuple[int, str, dict[str, object]]:
    """WARN once any message was dropped (the count never goes back), naming the last."""
    gates = list(gates)
    dropped = sum(g.dropped for g in gates)
    accepted = sum(g.accepted for g in gates)
    values: dict[str, object] = {"accepted": accepted, "dropped": dropped}
    for reason in REASONS:
        values[f"dropped_{reason}"] = sum(int(g.rejected.get(reason, 0)) for g in gates)
    last = [g.last_error for g in gates if g.last_error]
    if dropped == 0:
        return OK, f"all {accepted} messages accepted", values
    values["last_error"] = last[-1] if last else ""
    return WARN, f"dropped {dropped} bad message(s); last: {values['last_error']}", values
