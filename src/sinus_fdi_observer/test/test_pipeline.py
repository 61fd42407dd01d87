"""The one pairing rule (`pipeline.paired_command`) and its two users: the node's
`StepPairer` (also the batch engine's) and the offline `replay`."""

from __future__ import annotations

from typing import Any

import numpy as np

from sinus_fdi_observer.pipeline import Measurement, StepPairer, paired_command, replay

A, B, C = np.full(4, 0.1), np.full(4, 0.2), np.full(4, 0.3)
READING = np.full(4, 0.9)  # a torque sensor reading


def no_earlier(_t: int) -> int | None:
    return None


def test_the_first_measurement_is_paired_with_its_own_torque_reading() -> None:
    assert paired_command(None, READING, {0: A}, no_earlier) is READING


def test_a_measurement_is_paired_with_the_command_stamped_at_the_one_before() -> None:
    assert paired_command(2, READING, {0: A, 2: B, 4: C}, no_earlier) is B


def test_without_it_the_latest_command_before_stands_in_else_the_reading() -> None:
    asked: list[int] = []

    def latest_before(t: int) -> int | None:
        asked.append(t)
        return 0

    assert paired_command(2, READING, {0: A, 4: C}, latest_before) is A
    assert asked == [2]
    assert paired_command(2, READING, {4: C}, no_earlier) is READING


class Recorder:
    """Stands in for a DiagnosisCore: what each step was given."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, Any]] = []

    def step(self, t_ns: int, q: Any, v: Any, tau: Any, u: Any) -> tuple[int, Any]:
        self.calls.append((t_ns, u))
        return t_ns, u


def test_replay_pairs_every_measurement_by_the_rule() -> None:
    core = Recorder()
    stamps = np.array([0, 2, 4, 6], dtype=np.int64)
    effort = np.array([READING, READING + 1.0, READING + 2.0, READING + 3.0])
    zeros = np.zeros((4, 4))
    replay(core, stamps, zeros, zeros, effort, {0: A, 6: C})  # type: ignore[arg-type]
    used = [u for _, u in core.calls]
    assert [t for t, _ in core.calls] == [0, 2, 4, 6]
    np.testing.assert_array_equal(used[0], READING)  # its own reading
    assert used[1] is A  # the command of 0
    assert used[2] is A and used[3] is A  # 2 and 4 lack theirs: the latest before, 0's


def test_replay_falls_back_to_the_reading_with_no_command_before() -> None:
    core = Recorder()
    stamps = np.array([0, 2, 4], dtype=np.int64)
    effort = np.array([READING, READING + 1.0, READING + 2.0])
    zeros = np.zeros((3, 4))
    replay(core, stamps, zeros, zeros, effort, {4: C})  # type: ignore[arg-type]
    np.testing.assert_array_equal(core.calls[1][1], READING + 1.0)
    np.testing.assert_array_equal(core.calls[2][1], READING + 2.0)


def test_the_pairer_forgets_commands_before_the_previous_measurements_predecessor() -> None:
    """The node's history of commands is short; replay has the whole recording: where a
    command is missing after a gap, the two can differ (both kept as they are)."""
    pairer = StepPairer(wait=True)
    m = [Measurement(2 * k, np.zeros(4), np.zeros(4), READING + k) for k in range(4)]
    pairer.add_measurement(m[0])
    pairer.add_command(0, A)
    pairer.add_measurement(m[1])
    pairer.add_measurement(m[2])
    first = list(pairer.ready())
    assert [x.t_ns for x, _ in first] == [0, 2]  # 4 awaits the command of 2
    assert first[0][1] is m[0].effort and first[1][1] is A
    pairer.add_command(6, C)  # 2 and 4 will never come
    pairer.add_measurement(m[3])
    out = list(pairer.ready())
    assert [x.t_ns for x, _ in out] == [4, 6]
    assert out[0][1] is A  # the latest before 2
    np.testing.assert_array_equal(out[1][1], READING + 3)  # 0's is forgotten by now
    core = Recorder()
    stamps = np.array([0, 2, 4, 6], dtype=np.int64)
    effort = np.array([x.effort for x in m])
    zeros = np.zeros((4, 4))
    replay(core, stamps, zeros, zeros, effort, {0: A, 6: C})  # type: ignore[arg-type]
    assert core.calls[3][1] is A  # replay still has it
