"""Property tests of the input gate: whatever a subscriber receives, either it gets four
finite, physically possible values in joint order with a later stamp, or the message is
rejected with a MessageError and counted; nothing else can come out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import JointState

from sinus_common.conversions import joint_state
from sinus_common.gates import REASONS, InputGate, PhysicalRange, counts
from sinus_common.joints import JOINT_NAMES
from sinus_common.reading import MessageError

LOWER = [0.0, -math.pi, 0.0, 0.0]
UPPER = [0.04, math.pi, 1.5 * math.pi, math.pi / 3]
TORQUE = [0.5, 0.004, 0.004, 0.004]
PHYSICAL = PhysicalRange.of_slave(LOWER, UPPER, TORQUE)
CHANNELS = ("position", "velocity", "effort")

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
names = st.one_of(
    st.permutations(list(JOINT_NAMES)),
    st.lists(st.sampled_from([*JOINT_NAMES, "elbow", ""]), max_size=6),
)


@st.composite
def joint_messages(draw: st.DrawFn) -> JointState:
    msg = JointState()
    t_ns = draw(st.integers(min_value=0, max_value=2**40))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.name = draw(names)
    for channel in CHANNELS:
        setattr(msg, channel, draw(st.lists(floats, max_size=6)))
    return msg


@st.composite
def good_messages(draw: st.DrawFn, t_ns: int) -> JointState:
    order = draw(st.permutations(range(4)))

    def inside(lo: float, hi: float) -> st.SearchStrategy[float]:
        return st.floats(min_value=lo, max_value=hi, allow_nan=False)

    position = [draw(inside(LOWER[j], UPPER[j])) for j in range(4)]
    velocity = [draw(inside(-0.5, 0.5)) for _ in range(4)]
    effort = [draw(inside(-TORQUE[j], TORQUE[j])) for j in range(4)]
    msg = joint_state(t_ns, np.array(position), np.array(velocity), np.array(effort))
    msg.name = [JOINT_NAMES[i] for i in order]
    for channel, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        setattr(msg, channel, [values[i] for i in order])
    return msg


@settings(max_examples=400, deadline=None)
@given(st.lists(joint_messages(), min_size=1, max_size=8), st.integers(0, 2**40))
def test_whatever_comes_in_only_good_values_come_out(messages: list, now_ns: int) -> None:
    gate = InputGate("/t", CHANNELS, PHYSICAL, clock_tolerance_ns=2**41)
    last = None
    for msg in messages:
        try:
            t_ns, values = gate.accept(msg, now_ns)
        except MessageError as exc:
            assert str(exc).startswith("/t: ")
            continue
        assert last is None or t_ns > last
        last = t_ns
        for channel, v in values.items():
            assert v.shape == (4,) and np.all(np.isfinite(v))
            assert PHYSICAL.violation(channel, v) is None
    assert gate.accepted + gate.dropped == len(messages)
    assert set(gate.rejected) <= set(REASONS)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_good_messages_pass_in_joint_order(data: st.DataObject) -> None:
    gate = InputGate("/t", CHANNELS, PHYSICAL)
    for k in range(3):
        msg = data.draw(good_messages(1_000_000 * (k + 1)))
        t_ns, values = gate.accept(msg, 1_000_000 * (k + 1))
        assert t_ns == 1_000_000 * (k + 1)
        order = [list(msg.name).index(n) for n in JOINT_NAMES]
        for channel in CHANNELS:
            assert list(values[channel]) == [list(getattr(msg, channel))[i] for i in order]
    assert gate.dropped == 0


def _good(t_ns: int = 2_000_000) -> JointState:
    return joint_state(t_ns, np.array([0.01, 0.0, 0.5, 0.5]), np.zeros(4), np.zeros(4))


def _defects() -> dict[str, tuple[str, JointState, int]]:
    nan = _good()
    nan.velocity = [0.0, float("nan"), 0.0, 0.0]
    inf = _good()
    inf.effort = [0.0, 0.0, float("inf"), 0.0]
    short = _good()
    short.position = [0.01, 0.0, 0.5]
    renamed = _good()
    renamed.name = ["translation", "rotation", "bend", "gripper"]
    missing = _good()
    missing.name = ["translation", "rotation", "deflection"]
    far = _good()
    far.position = [0.01, 0.0, 9.0, 0.5]
    fast = _good()
    fast.velocity = [0.0, 0.0, 0.0, 1e4]
    strong = _good()
    strong.effort = [0.0, 0.0, 0.05, 0.0]
    return {
        "nan": ("malformed", nan, 2_000_000),
        "inf": ("malformed", inf, 2_000_000),
        "length": ("malformed", short, 2_000_000),
        "names": ("malformed", renamed, 2_000_000),
        "missing name": ("malformed", missing, 2_000_000),
        "position": ("out_of_range", far, 2_000_000),
        "velocity": ("out_of_range", fast, 2_000_000),
        "effort": ("out_of_range", strong, 2_000_000),
        "old stamp": ("out_of_order", _good(1_000_000), 2_000_000),
        "same stamp": ("out_of_order", _good(1_500_000), 2_000_000),
        "future": ("stale_or_future", _good(9_000_000_000), 2_000_000),
    }


@pytest.mark.parametrize("defect", sorted(_defects()))
def test_each_defect_is_rejected_for_its_reason_and_changes_nothing(defect: str) -> None:
    reason, msg, now_ns = _defects()[defect]
    gate = InputGate("/slave/measured_js", CHANNELS, PHYSICAL)
    gate.accept(_good(1_500_000), 1_500_000)
    with pytest.raises(MessageError, match=r"^/slave/measured_js: "):
        gate.accept(msg, now_ns)
    assert gate.rejected == {reason: 1}
    assert gate.last_ns == 1_500_000
    assert counts([gate])[reason] == 1
    # the next good message still passes
    assert gate.accept(_good(2_000_000), 2_000_000)[0] == 2_000_000
