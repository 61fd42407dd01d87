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

from sinus_robot_sim.input_checks import REASONS, InputGate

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

#: A graph query: the node names (with namespace, e.g. "/master") publishing on a topic.
PublisherQuery = Callable[[str], Sequence[str]]


def publisher_names(node: object) -> PublisherQuery:
    """The PublisherQuery of an rclpy node (its view of the ROS graph)."""

    def query(topic: str) -> list[str]:
        infos = node.get_publishers_info_by_topic(topic)  # type: ignore[attr-defined]
        # An endpoint discovery has not yet tied to its node is no intruder (yet): DDS
        # announces endpoints before the participant's node names.
        return [
            _full_name(i.node_namespace, i.node_name)
            for i in infos
            if UNKNOWN_NODE not in i.node_name
        ]

    return query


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
        names = sorted(set(query(self.topic)))
        intruders = tuple(n for n in names if n.rsplit("/", 1)[-1] not in self.expected)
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
