"""The master node's parameters and what it says on /diagnostics, on plain data (no rclpy)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sinus_common.joints import JOINT_NAMES
from sinus_common.params import ParameterError, from_mapping, names, to_mapping
from sinus_master_input.console import DEFAULT_MOTION_SCALE, DEFAULT_VELOCITY_LIMIT
from sinus_master_input.joy_mapping import JoyGate, JoyInputError, JoyMapping
from sinus_master_input.params import MasterConfig
from sinus_master_input.status import INPUT_STATUS, ConsoleDiagnostics, console_statuses
from sinus_master_input.teleop import TeleopState


def test_the_parameters_and_their_checks() -> None:
    assert names(MasterConfig) == (
        "input",
        "trajectory",
        "duration_scale",
        "seed",
        "rate_hz",
        "motion_scale",
        "velocity_limit",
        "diagnostics_every",
    )
    config = MasterConfig()
    assert config.velocity_limit == DEFAULT_VELOCITY_LIMIT == (0.05, 4.0, 5.0, 3.0)
    assert config.motion_scale == DEFAULT_MOTION_SCALE == (1.0, 1.0, 1.0, 1.0)
    assert to_mapping(config)["velocity_limit"] == [0.05, 4.0, 5.0, 3.0]
    joy = from_mapping(MasterConfig, {"input": "joy", "velocity_limit": [1, 2, 3, 4]})
    assert joy.velocity_limit == (1.0, 2.0, 3.0, 4.0)
    with pytest.raises(ParameterError, match=r"^parameter input: 'mouse' is not one of"):
        from_mapping(MasterConfig, {"input": "mouse"})
    with pytest.raises(ParameterError, match=r"^seed: -1 out of range"):
        from_mapping(MasterConfig, {"seed": -1})


def gate(*, bad: int = 0) -> JoyGate:
    g = JoyGate(JoyMapping())
    axes, buttons = [0.0] * 8, [0] * 11
    g.accept(1, axes, buttons)
    for _ in range(bad):
        with pytest.raises(JoyInputError):
            g.accept(1, axes, buttons)  # the same stamp again
    return g


def test_the_console_state_per_joint_and_the_input_status() -> None:
    statuses = console_statuses(TeleopState.FOLLOWING, "following", "joy", gate(), "master")
    assert [s[0] for s in statuses] == [*(f"master: {j}" for j in JOINT_NAMES), INPUT_STATUS]
    assert [s[1] for s in statuses] == [*JOINT_NAMES, "master"]
    assert [s[2] for s in statuses] == [0] * 5
    assert statuses[0][3] == "following"
    assert statuses[0][4] == {"state": "following", "input": "joy"}
    assert statuses[-1][3] == "all 1 messages accepted"
    assert statuses[-1][4]["input"] == "joy" and statuses[-1][4]["accepted"] == 1
    clutched = console_statuses(TeleopState.CLUTCHED, "clutched", "script", gate(bad=1), "m")
    assert [s[2] for s in clutched] == [1] * 5  # WARN: not following; a message dropped
    assert clutched[1][4] == {"state": "clutched", "input": "script"}
    assert clutched[-1][3].startswith("dropped 1 bad message(s); last: /joy: stamp")
    assert clutched[-1][4]["dropped_out_of_order"] == 1


def test_the_arrays_go_out_on_a_change_and_every_n_ticks() -> None:
    every = ConsoleDiagnostics(every=4)
    g = gate()
    following, absent = TeleopState.FOLLOWING, TeleopState.OPERATOR_ABSENT
    ticks = [following] * 6 + [absent] * 2 + [following]
    due = [every.due(state, g) for state in ticks]
    # tick 1 (first), 4 (every 4th), 7 (operator absent), 8 (every 4th), 9 (following)
    assert due == [True, False, False, True, False, False, True, True, True]
    with pytest.raises(JoyInputError):
        g.accept(0, [0.0] * 8, [0] * 11)
    assert every.due(following, g)  # the input status went to WARN
    assert not every.due(following, g)


CORES = ("sinus_master_input.params", "sinus_master_input.status")


def test_the_struct_and_status_modules_import_no_rclpy() -> None:
    code = f"import sys, {', '.join(CORES)}; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
