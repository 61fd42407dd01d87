"""Joystick mapping: rate integration, deadzone, buttons, limits and message validation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sinus_master_input.joy_mapping import JoyIntegrator, JoyMapping
from sinus_master_input.teleop import TeleopConfig, TeleopProcessor, TeleopState

Q0 = np.array([0.020, 0.0, 1.0, 0.5])
# Xbox pad under the Linux joy driver: 8 axes, 11 buttons.
IDLE_AXES = [0.0] * 8
IDLE_BUTTONS = [0] * 11


def axes(**values: float) -> list[float]:
    a = list(IDLE_AXES)
    for key, v in values.items():
        a[int(key[1:])] = v
    return a


def buttons(*pressed: int) -> list[int]:
    b = list(IDLE_BUTTONS)
    for i in pressed:
        b[i] = 1
    return b


def test_full_deflection_integrates_at_the_configured_speed() -> None:
    joy = JoyIntegrator(JoyMapping(), Q0)
    # Defaults: translation <- axis 1 (+), rotation <- axis 0 (-), deflection <- axis 4 (+),
    # gripper <- axis 3 (-); speeds 0.010 m/s and 1 rad/s.
    q, clutch, present = joy.step(axes(a1=1.0, a0=1.0, a4=-1.0, a3=-1.0), buttons(5), 0.1)
    assert_allclose(q, Q0 + np.array([0.001, -0.1, -0.1, 0.1]))
    assert not clutch and present
    q, _, _ = joy.step(axes(a1=1.0), buttons(5), 0.3)
    assert_allclose(q, Q0 + np.array([0.004, -0.1, -0.1, 0.1]))
    assert_allclose(joy.master_q, q)


def test_deadzone_and_rescaling() -> None:
    joy = JoyIntegrator(JoyMapping(deadzone=0.1), Q0)
    assert joy.axis_command(0.05) == 0.0
    assert joy.axis_command(-0.1) == 0.0
    # (0.55 - 0.1) / (1 - 0.1) = 0.5: the command rises from 0 at the deadzone edge.
    assert_allclose(joy.axis_command(0.55), 0.5)
    assert_allclose(joy.axis_command(-0.55), -0.5)
    assert joy.axis_command(1.7) == 1.0
    q, _, _ = joy.step(axes(a1=0.55, a0=0.05), IDLE_BUTTONS, 1.0)
    assert_allclose(q, Q0 + np.array([0.005, 0.0, 0.0, 0.0]))


def test_buttons_report_clutch_and_operator_presence() -> None:
    joy = JoyIntegrator(JoyMapping(clutch_button=2, deadman_button=7), Q0)
    assert joy.step(IDLE_AXES, buttons(), 0.01)[1:] == (False, False)
    assert joy.step(IDLE_AXES, buttons(2), 0.01)[1:] == (True, False)
    assert joy.step(IDLE_AXES, buttons(2, 7), 0.01)[1:] == (True, True)
    assert joy.step(IDLE_AXES, buttons(7), 0.01)[1:] == (False, True)


def test_master_stays_inside_its_limits() -> None:
    joy = JoyIntegrator(JoyMapping(), [0.035, 3.0, 4.6, 1.0])
    q, _, _ = joy.step(axes(a1=1.0, a0=-1.0, a4=1.0, a3=-1.0), IDLE_BUTTONS, 10.0)
    assert_allclose(q, [0.040, math.pi, 1.5 * math.pi, math.pi / 3])
    q, _, _ = joy.step(axes(a1=-1.0), IDLE_BUTTONS, 0.5)
    assert_allclose(q[0], 0.035)


def test_unmapped_joint_and_zero_dt() -> None:
    mapping = JoyMapping(axis_index=(0, 1, None, 2), clutch_button=0, deadman_button=1)
    joy = JoyIntegrator(mapping, Q0)
    assert mapping.min_axes == 3 and mapping.min_buttons == 2
    q, _, _ = joy.step([1.0, 1.0, 1.0], [0, 1], 0.0)
    assert_array_equal(q, Q0)
    q, _, _ = joy.step([0.0, 0.0, 0.0], [0, 1], 0.5)
    assert_array_equal(q, Q0)
    q, _, _ = joy.step([0.0, 0.0, 1.0], [0, 1], 0.5)
    assert_allclose(q, Q0 + np.array([0.0, 0.0, 0.0, -0.5]))


def test_empty_message_means_no_input_yet() -> None:
    joy = JoyIntegrator(JoyMapping(), Q0)
    q, clutch, present = joy.step([], [], 0.002)
    assert_array_equal(q, Q0)
    assert (clutch, present) == (False, False)


def test_short_or_bad_messages_are_rejected_and_position_kept() -> None:
    joy = JoyIntegrator(JoyMapping(), Q0)
    with pytest.raises(
        ValueError, match=r"4 axes but axis_index 4 \(deflection\) needs at least 5"
    ):
        joy.step([0.0] * 4, IDLE_BUTTONS, 0.01)
    with pytest.raises(ValueError, match=r"5 buttons but clutch_button=4 and deadman_button=5"):
        joy.step(IDLE_AXES, [0] * 5, 0.01)
    with pytest.raises(ValueError, match=r"axis 1 \(translation\) is not finite"):
        joy.step(axes(a1=math.nan, a0=1.0), IDLE_BUTTONS, 0.01)
    with pytest.raises(ValueError, match="dt"):
        joy.step(IDLE_AXES, IDLE_BUTTONS, -0.01)
    assert_array_equal(joy.master_q, Q0)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"axis_index": (0, 1, 2)}, "axis_index must have 4 entries"),
        ({"axis_index": (0, 1, 1, 2)}, "one axis to several joints"),
        ({"axis_index": (0, -1, 2, 3)}, "axis_index for rotation"),
        ({"axis_sign": (1.0, 2.0, 1.0, 1.0)}, "axis_sign must be"),
        ({"speed": (0.01, -1.0, 1.0, 1.0)}, "speed must be >= 0"),
        ({"speed": (0.01, 1.0)}, "speed must be 4 finite numbers"),
        ({"deadzone": 1.0}, "deadzone"),
        ({"clutch_button": -1}, "clutch_button"),
        ({"clutch_button": 5, "deadman_button": 5}, "must differ"),
        ({"lower": (0.0, 0.0, 0.0, 0.0), "upper": (0.04, 0.0, 1.0, 1.0)}, "rotation"),
    ],
)
def test_bad_mapping_is_rejected(options: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        JoyMapping(**options)


def test_joystick_through_teleop_clutch() -> None:
    """Stick pushed while clutched: the master moves, the slave setpoint does not."""
    rate = 500.0
    joy = JoyIntegrator(JoyMapping(), Q0)
    proc = TeleopProcessor(TeleopConfig(rate_hz=rate), Q0)
    for _ in range(100):
        m, clutch, present = joy.step(IDLE_AXES, buttons(5), 1 / rate)
        proc.step(m, clutch=clutch, operator_present=present)
    held = proc.setpoint
    for _ in range(250):
        m, clutch, present = joy.step(axes(a1=1.0), buttons(4, 5), 1 / rate)
        out = proc.step(m, clutch=clutch, operator_present=present)
        assert out.state is TeleopState.CLUTCHED
        assert_array_equal(out.q, held)
    assert_allclose(joy.master_q[0], Q0[0] + 0.010 * 0.5)
