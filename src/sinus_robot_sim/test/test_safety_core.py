"""The shared fail-safe pieces: watchdog, intruder watch and the statuses they make."""

from __future__ import annotations

import math

from sensor_msgs.msg import JointState
from sinus_robot_sim.conversions import MessageError, time_msg
from sinus_robot_sim.input_checks import InputGate
from sinus_robot_sim.joints import JOINT_NAMES
from sinus_robot_sim.safety import (
    ERROR,
    OK,
    STALE,
    WARN,
    IntruderWatch,
    Watchdog,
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


def test_publisher_names_skip_endpoints_discovery_has_not_named_yet() -> None:
    node = _Node([_Info("/", "controller"), _Info("/", "_NODE_NAME_UNKNOWN_"), _Info("/a", "b")])
    assert publisher_names(node)("/slave/servo_jf") == ["/controller", "/a/b"]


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
