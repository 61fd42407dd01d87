"""The master console's /joy gate: a bad Joy message is dropped, counted, and is no input.

`JoyGate` is tested as a pure function of what arrives (hypothesis drives it with
arbitrary messages); the node is driven through its callbacks with hand-made Joy messages
and its publishers replaced by lists (no DDS traffic, exact).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from hypothesis import given, settings
from hypothesis import strategies as st
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Joy

from sinus_common.conversions import time_msg
from sinus_common.testing import build_node, capture
from sinus_master_input.joy_mapping import JOY_REASONS, JoyGate, JoyInputError, JoyMapping
from sinus_master_input.master_node import JOY_TOPIC, MasterNode
from sinus_master_input.status import INPUT_STATUS

MAPPING = JoyMapping()  # reads axes 0, 1, 3, 4 and buttons 4 (clutch), 5 (deadman)
N_AXES, N_BUTTONS = 8, 11  # an Xbox pad under the Linux joy driver
DT_NS = 2_000_000


def pad(t_ns: int, *, deflect: float = 0.0, deadman: bool = True) -> tuple[int, list, list]:
    axes = [0.0] * N_AXES
    axes[4] = deflect  # deflection
    buttons = [0] * N_BUTTONS
    buttons[MAPPING.deadman_button] = int(deadman)
    return t_ns, axes, buttons


# --- the gate alone ---------------------------------------------------------------------

floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


@st.composite
def joy_messages(draw: st.DrawFn) -> tuple[int, list[float], list[int]]:
    t_ns = draw(st.integers(0, 2**40))
    axes = draw(st.lists(st.one_of(floats, st.floats(-1.0, 1.0)), max_size=10))
    buttons = draw(st.lists(st.one_of(st.integers(0, 1), st.integers(-3, 3)), max_size=14))
    return t_ns, axes, buttons


@settings(max_examples=400, deadline=None)
@given(st.lists(joy_messages(), min_size=1, max_size=8))
def test_whatever_comes_in_only_usable_input_comes_out(messages: list) -> None:
    gate = JoyGate(MAPPING)
    last = None
    for t_ns, axes, buttons in messages:
        try:
            got_axes, got_buttons = gate.accept(t_ns, axes, buttons)
        except JoyInputError as exc:
            assert str(exc).startswith("/joy: ")
            continue
        assert last is None or t_ns > last
        last = t_ns
        assert len(got_axes) >= MAPPING.min_axes and len(got_buttons) >= MAPPING.min_buttons
        assert all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in got_axes)
        assert set(got_buttons) <= {0, 1}
        assert (got_axes, got_buttons) == ([float(v) for v in axes], list(buttons))
    assert gate.accepted + gate.dropped == len(messages)
    assert set(gate.rejected) <= set(JOY_REASONS)


def _defects() -> dict[str, tuple[str, tuple[int, list, list]]]:
    t, axes, buttons = pad(2 * DT_NS, deflect=0.5)

    def with_axis(i: int, v: float) -> tuple[int, list, list]:
        a = list(axes)
        a[i] = v
        return t, a, buttons

    def with_button(i: int, v: int) -> tuple[int, list, list]:
        b = list(buttons)
        b[i] = v
        return t, axes, b

    return {
        "nan axis": ("malformed", with_axis(4, math.nan)),
        "inf axis": ("malformed", with_axis(0, -math.inf)),
        "nan unused axis": ("malformed", with_axis(7, math.nan)),
        "axis above 1": ("out_of_range", with_axis(1, 1.5)),
        "axis below -1": ("out_of_range", with_axis(3, -1.0001)),
        "too few axes": ("malformed", (t, axes[:4], buttons)),
        "too few buttons": ("malformed", (t, axes, buttons[:5])),
        "no axes no buttons": ("malformed", (t, [], [])),
        "button 2": ("malformed", with_button(5, 2)),
        "same stamp": ("out_of_order", (DT_NS, axes, buttons)),
        "older stamp": ("out_of_order", (0, axes, buttons)),
    }


@pytest.mark.parametrize("defect", sorted(_defects()))
def test_each_defect_is_dropped_for_its_reason_and_changes_nothing(defect: str) -> None:
    reason, (t_ns, axes, buttons) = _defects()[defect]
    gate = JoyGate(MAPPING)
    gate.accept(*pad(DT_NS))
    with pytest.raises(JoyInputError, match=r"^/joy: "):
        gate.accept(t_ns, axes, buttons)
    assert dict(gate.rejected) == {reason: 1}
    assert gate.dropped == 1 and gate.accepted == 1
    assert gate.last_ns == DT_NS
    assert gate.accept(*pad(2 * DT_NS)) == (pad(0)[1], pad(0)[2])  # the next good one passes


def test_full_deflection_and_exact_limits_pass() -> None:
    gate = JoyGate(MAPPING)
    _t, axes, buttons = pad(1)
    axes[0], axes[1] = -1.0, 1.0
    assert gate.accept(1, axes, buttons) == (axes, buttons)
    assert gate.rejected == {}


# --- the node ---------------------------------------------------------------------------


class Console:
    """A master node on /joy whose publishers append to lists, ticked by hand (/clock)."""

    def __init__(self, context: Any) -> None:
        self.node = build_node(MasterNode, context, use_sim_time=True, input="joy")
        self.setpoints: list[JointState] = []
        self.diagnostics: list[DiagnosticArray] = []
        capture(self.node, pub_js=self.setpoints, pub_cp=[], pub_diag=self.diagnostics)
        self.k = 0

    def joy(self, t_ns: int, axes: list, buttons: list) -> None:
        msg = Joy(axes=[float(v) for v in axes], buttons=list(buttons))
        msg.header.stamp = time_msg(t_ns)
        self.node.on_joy(msg)

    def tick(self, n: int = 1) -> JointState:
        for _ in range(n):
            self.node.on_clock(Clock(clock=time_msg(self.k * DT_NS)))
            self.k += 1
        return self.setpoints[-1]

    def state(self) -> str:
        status = self.diagnostics[-1].status[0]
        return {kv.key: kv.value for kv in status.values}["state"]

    def input_status(self) -> tuple[int, str, dict[str, str]]:
        status = next(s for s in self.diagnostics[-1].status if s.name == INPUT_STATUS)
        return status.level[0], status.message, {kv.key: kv.value for kv in status.values}


@pytest.mark.parametrize(
    "defect", ["nan axis", "inf axis", "axis above 1", "too few axes", "button 2", "same stamp"]
)
def test_a_bad_joy_message_is_dropped_counted_and_the_master_holds(
    rclpy_context: Any, defect: str
) -> None:
    console = Console(rclpy_context)
    console.joy(*pad(DT_NS, deflect=1.0))  # deadman held, deflecting at full speed
    console.tick(50)
    assert console.state() == "following"
    assert console.input_status()[0] == 0
    moving = np.asarray(console.tick().position)
    assert np.asarray(console.tick().position)[2] > moving[2]  # the setpoint moves

    reason, (_t, axes, buttons) = _defects()[defect]
    t_bad = DT_NS if reason == "out_of_order" else 2 * DT_NS
    before = len(console.diagnostics)
    console.joy(t_bad, axes, buttons)
    assert console.node.dropped == {JOY_TOPIC: 1}
    assert dict(console.node.joy_gate.rejected) == {reason: 1}
    held = np.asarray(console.tick().position)
    # No input: operator absent, the setpoint stands still (the slave holds).
    assert console.state() == "operator_absent"
    assert len(console.diagnostics) == before + 1  # published at once on the change
    level, message, values = console.input_status()
    assert level == 1 and message.startswith("dropped 1 bad message(s); last: /joy: ")
    assert values[f"dropped_{reason}"] == "1"
    for _ in range(20):
        assert np.array_equal(np.asarray(console.tick().position), held)
        assert np.array_equal(np.asarray(console.setpoints[-1].velocity), np.zeros(4))

    # The next good message brings the operator back (re-anchored: no jump).
    console.joy(*pad(3 * DT_NS, deflect=1.0))
    console.tick()
    assert console.state() == "following"
    assert console.input_status()[0] == 1  # the drop stays on record
    assert console.node.joy_gate.accepted == 2
    console.node.destroy_node()


def test_the_input_status_is_on_every_master_array(rclpy_context: Any) -> None:
    console = Console(rclpy_context)
    console.tick()  # no /joy yet: operator absent
    console.joy(*pad(DT_NS))
    console.tick()
    assert len(console.diagnostics) == 2  # the first tick and the change to following
    for array in console.diagnostics:
        assert array.status[-1].name == INPUT_STATUS
        assert array.status[-1].level[0] == 0
    assert console.input_status()[1] == "all 1 messages accepted"
    assert console.node.dropped == {}
    console.node.destroy_node()
