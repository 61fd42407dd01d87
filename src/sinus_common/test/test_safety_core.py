"""The shared fail-safe pieces: watchdog, intruder watch and the statuses they make."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st
from sensor_msgs.msg import JointState

from sinus_common.conversions import time_msg
from sinus_common.gates import InputGate
from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import MessageError
from sinus_common.safety import (
    ERROR,
    OK,
    STALE,
    WARN,
    IntruderWatch,
    SequenceGuard,
    Watchdog,
    only_expected,
    publisher_names,
    status_of_gates,
    status_of_intruders,
    status_of_watchdog,
)

MS = 1_000_000


def test_watchdog_is_quiet_before_the_first_data_and_trips_after_the_timeout() -> None:
    w = Watchdog("setpoints", 30 * MS)
    assert not w.check(10_000 * MS)  # nothing expected yet
    w.feed(0)
    assert not w.check(30 * MS)  # exactly the limit: not yet
    assert w.check(31 * MS)
    assert w.trips == 1 and w.tripped_at_ns == 31 * MS
    assert w.check(100 * MS) and w.trips == 1  # one trip, however long it lasts
    level, message, values = status_of_watchdog(w, 100 * MS)
    assert level == STALE
    assert message == "no setpoints for 100 ms (limit 30 ms)"
    assert values["trips"] == 1 and values["timeout_ms"] == 30.0


def test_watchdog_recovers_by_itself_when_data_returns() -> None:
    w = Watchdog("commands", 30 * MS)
    w.feed(0)
    w.check(50 * MS)
    assert w.feed(60 * MS) is True  # this feed ended the trip
    assert w.feed(61 * MS) is False
    assert not w.check(80 * MS)
    assert status_of_watchdog(w, 80 * MS)[0] == OK
    w.check(200 * MS)
    assert w.trips == 2


def test_intruder_watch_names_a_second_publisher_and_clears_when_it_leaves() -> None:
    graph = {"/slave/servo_jf": ["/controller"]}
    w = IntruderWatch("/slave/servo_jf", ("controller",))
    assert not w.poll(graph.__getitem__, 0)
    assert status_of_intruders(w)[0] == OK
    graph["/slave/servo_jf"] = ["/controller", "/rogue", "/rogue"]
    assert w.poll(graph.__getitem__, 5)
    assert w.intruders == ("/rogue",) and w.detections == 1 and w.detected_at_ns == 5
    level, message, values = status_of_intruders(w)
    assert level == ERROR
    assert "/rogue" in message and "/slave/servo_jf" in message and "holding" in message
    assert w.poll(graph.__getitem__, 9) and w.detections == 1  # the same one, still there
    graph["/slave/servo_jf"] = ["/controller"]
    assert not w.poll(graph.__getitem__, 12)
    assert status_of_intruders(w)[0] == OK
    assert w.history == ["/rogue"] and values["ever_seen"] == "/rogue"


def test_the_expected_node_in_another_namespace_is_still_the_expected_node() -> None:
    w = IntruderWatch("/master/setpoint_js", ("master",))
    assert not w.poll(lambda _t: ["/surgeon1/master"], 0)
    assert w.poll(lambda _t: ["/surgeon1/master", "/teleop_twist"], 1)
    assert w.intruders == ("/teleop_twist",)


class _Info:
    def __init__(self, namespace: str, name: str) -> None:
        self.node_namespace = namespace
        self.node_name = name


class _Node:
    def __init__(self, infos: list[_Info]) -> None:
        self.infos = infos

    def get_publishers_info_by_topic(self, _topic: str) -> list[_Info]:
        return self.infos


def test_an_endpoint_discovery_has_not_named_yet_is_no_intruder_by_name() -> None:
    node = _Node([_Info("/", "controller"), _Info("/", "_NODE_NAME_UNKNOWN_"), _Info("/a", "b")])
    query = publisher_names(node)
    assert query("/slave/servo_jf") == ["/controller", "/_NODE_NAME_UNKNOWN_", "/a/b"]
    watch = IntruderWatch("/slave/servo_jf", ("controller",))
    assert watch.poll(query, 0) and watch.intruders == ("/a/b",)
    # ... but nor is the graph's word that only the expected node publishes
    assert not only_expected(query, "/slave/servo_jf", ("controller", "b"))
    named = publisher_names(_Node([_Info("/", "controller"), _Info("/", "controller")]))
    assert only_expected(named, "/slave/servo_jf", ("controller",))
    assert not only_expected(publisher_names(_Node([])), "/slave/servo_jf", ("controller",))


def _state(t_ns: int, position: list[float]) -> JointState:
    msg = JointState(name=list(JOINT_NAMES))
    msg.header.stamp = time_msg(t_ns)
    msg.position = position
    return msg


def test_gate_status_is_ok_until_a_drop_then_warns_naming_the_last() -> None:
    gate = InputGate("/slave/measured_js", ("position",))
    gate.accept(_state(1, [0.0] * 4))
    level, message, values = status_of_gates([gate])
    assert (level, message) == (OK, "all 1 messages accepted")
    try:
        gate.accept(_state(2, [0.0, math.nan, 0.0, 0.0]))
    except MessageError:
        pass
    else:
        raise AssertionError("a NaN position was accepted")
    level, message, values = status_of_gates([gate])
    assert level == WARN
    assert values["dropped"] == 1 and values["dropped_malformed"] == 1
    assert "/slave/measured_js" in message and "dropped 1" in message


# ------------------------------------------------------------------ sequence guard


def _guard() -> SequenceGuard:
    return SequenceGuard("/slave/servo_jf", adopt_after_ns=250 * MS, clear_after_ns=500 * MS)


def test_sequence_guard_refuses_a_second_publisher_from_its_first_message() -> None:
    g = _guard()
    assert all(g.accept(seq, seq * MS) for seq in range(1, 1001))
    assert not g.suspicious(1000 * MS)
    assert not g.accept(1, 1000 * MS)  # a new writer numbers from 1: not the expected one
    assert g.suspicious(1000 * MS) and g.detections == 1 and g.foreign == 1
    assert g.accept(1001, 1001 * MS)  # the expected publisher goes on being heard
    assert not g.accept(2, 1002 * MS)
    assert g.foreign == 2 and g.detections == 1  # one episode
    assert "second publisher on /slave/servo_jf" in g.message(1002 * MS)
    # The intruder stops: suspicious for clear_after_ns more, then clear by itself.
    assert g.suspicious(1502 * MS) and not g.suspicious(1503 * MS)
    assert g.message(1503 * MS) == "one publisher on /slave/servo_jf"


def test_sequence_guard_takes_over_a_restarted_publisher_without_suspicion() -> None:
    g = _guard()
    for seq in range(1, 101):
        assert g.accept(seq, seq * MS)
    # Killed at 100 ms; a new writer (numbered from 1) is first heard 2 s later.
    assert all(g.accept(seq, 2100 * MS + seq * MS) for seq in range(1, 50))
    assert g.adoptions == 1 and g.foreign == 0 and not g.suspicious(2200 * MS)


def test_a_restarted_publisher_stays_adopted_when_its_numbers_pass_its_predecessors() -> None:
    g = _guard()
    for seq in range(1, 501):  # killed after 500 messages
        assert g.accept(seq, seq * MS)
    # Its successor, seconds later, numbers from 1 and soon passes 500.
    assert all(g.accept(seq, 3000 * MS + seq * MS) for seq in range(1, 1200))
    assert g.foreign == 0 and g.adoptions == 1


def test_a_dead_intruders_numbers_do_not_catch_the_expected_stream() -> None:
    g = _guard()
    assert g.accept(1000, 0)
    for seq in range(1, 301):  # an intruder's 300 messages while the expected one lives
        assert not g.accept(seq, seq * MS)
    # Long after the intruder died, the expected one restarts (from 1) and, losing every
    # other message, jumps over where the intruder stopped (299 -> 301).
    assert all(g.accept(seq, 5000 * MS + seq * MS) for seq in range(1, 700, 2))
    assert g.foreign == 300 and g.adoptions == 1


def test_a_new_publisher_after_a_pause_waits_for_the_graph_and_is_caught_on_resume() -> None:
    """In lock-step every stream pauses while the loop waits: a second publisher first
    heard during such a pause is not taken for a restart unless the graph says so, and
    once the expected one is heard again it is an intruder."""
    g = _guard()
    for seq in range(1, 101):
        assert g.accept(seq, seq * MS)
    graph_ok = False
    # The loop pauses 1 s; a second publisher starts meanwhile; discovery has not named it.
    assert not g.accept(1, 1100 * MS, lambda: graph_ok)
    assert not g.accept(2, 1101 * MS, lambda: graph_ok)
    assert g.waiting == 2 and not g.suspicious(1101 * MS) and g.adoptions == 0
    assert g.accept(101, 1102 * MS, lambda: graph_ok)  # the expected one resumes
    assert not g.accept(3, 1103 * MS, lambda: True)  # now plainly a second publisher
    assert g.suspicious(1103 * MS) and g.adoptions == 0


def test_a_restart_is_adopted_once_the_graph_names_the_expected_node() -> None:
    g = _guard()
    for seq in range(1, 101):
        assert g.accept(seq, seq * MS)
    named = [False]
    assert not g.accept(1, 3000 * MS, lambda: named[0])  # endpoint not named yet
    named[0] = True
    assert g.accept(2, 3001 * MS, lambda: named[0])
    assert g.adoptions == 1 and g.waiting == 1 and g.foreign == 0


def test_sequence_guard_does_not_hand_over_to_an_intruder_when_the_expected_one_dies() -> None:
    g = _guard()
    for seq in range(100, 200):
        assert g.accept(seq, seq * MS)
    assert not g.accept(1, 199 * MS)  # an intruder, heard while the expected one lives
    # The expected publisher dies at 199 ms; the intruder goes on: still refused.
    assert not any(g.accept(seq, 199 * MS + seq * 10 * MS) for seq in range(2, 100))
    assert g.adoptions == 0 and g.suspicious(1200 * MS)


def test_sequence_guard_accepts_messages_without_a_sequence_number() -> None:
    g = _guard()
    assert g.accept(None, 0) and g.accept(0, 1) and g.accept(0, 2)
    assert g.foreign == 0 and g.adopted is None


def test_sequence_guard_forgets_old_streams_but_never_the_adopted_one() -> None:
    g = SequenceGuard("/t", adopt_after_ns=10**12, clear_after_ns=MS, max_streams=3)
    assert g.accept(10_000, 0)
    for k in range(10):  # ten short-lived intruders, each numbered from 1 again
        assert not g.accept(1, (k + 1) * MS)
    assert len(g.streams) == 3 and g.adopted in g.streams
    assert g.accept(10_001, 20 * MS)


@given(
    lead=st.integers(min_value=1, max_value=10_000),
    gaps=st.lists(st.integers(min_value=1, max_value=5), min_size=1, max_size=60),
    intruder=st.integers(min_value=1, max_value=60),
    order=st.randoms(use_true_random=False),
)
def test_sequence_guard_sorts_any_interleaving_of_two_publishers(
    lead: int, gaps: list[int], intruder: int, order: object
) -> None:
    """The expected publisher is heard first and has sent more messages than the intruder
    by the time the intruder is heard (its numbers stay above the intruder's); whatever
    the interleaving and the losses (gaps), each message is put with its sender."""
    expected = [lead]
    for gap in gaps:
        expected.append(expected[-1] + gap)
    rogue = list(range(1, min(intruder, lead) + 1))
    # Merge keeping each stream's own order (DDS delivers each writer's messages in order).
    arrivals: list[tuple[str, int]] = [("expected", expected[0])]
    a, b = expected[1:], list(rogue)
    while a or b:
        pick_a = bool(a) and (not b or order.random() < 0.5)  # type: ignore[attr-defined]
        arrivals.append(("expected", a.pop(0)) if pick_a else ("rogue", b.pop(0)))
    g = SequenceGuard("/t", adopt_after_ns=10**12, clear_after_ns=10**12)
    for k, (who, seq) in enumerate(arrivals):
        assert g.accept(seq, k) == (who == "expected"), (who, seq, arrivals)
    assert g.foreign == len(rogue)
