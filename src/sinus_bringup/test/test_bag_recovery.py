"""Opening bags: complete ones, ones a killed recorder left behind, and what is no bag.

The bags are made with BagWriter (the recorder's writer) rather than by running the
graph; a recorder killed with SIGKILL is simulated by copying the .mcap while the writer
is still open, or by cutting a closed one at byte offsets and dropping metadata.yaml.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from sinus_bringup.record.bag_io import (
    BagError,
    BagWriter,
    RawMessage,
    inspect_bag,
    read_messages,
    read_raw,
    read_raw_messages,
    require_topics,
)
from sinus_common import contract
from sinus_common.testing import joint_state_cdr

STEP_NS = 2_000_000  # 500 Hz
MEASURED = contract.MEASURED_JS
COMMAND = contract.SERVO_JF


def measured_cdr(t_ns: int, value: float) -> bytes:
    """A JointState whose positions are `value` and efforts `-value` (no velocities)."""
    return joint_state_cdr(t_ns, np.full(4, value), (), np.full(4, -value))


def write_bag(path: Path, steps: int, *, chunk_every: int = 40) -> list[RawMessage]:
    """A measurement and a command per step (distinct payloads), a chunk every
    `chunk_every` steps; the messages as written, in log-time order."""
    written: list[RawMessage] = []
    with BagWriter(path, flush_period_s=None) as writer:
        for topic in (MEASURED, COMMAND):
            writer.add_topic(topic.name, topic.msgtype, [topic.qos])
        for k in range(steps):
            for i, topic in enumerate((MEASURED, COMMAND)):
                t_ns = k * STEP_NS + i * 1000
                cdr = measured_cdr(t_ns, float(k) + 0.5 * i)
                writer.write(topic.name, t_ns, cdr)
                written.append(RawMessage(topic.name, topic.msgtype, t_ns, cdr))
            if (k + 1) % chunk_every == 0:
                writer.flush()
    return written


@pytest.fixture
def complete_bag(tmp_path: Path) -> tuple[Path, list[RawMessage]]:
    bag = tmp_path / "run" / "bag"
    bag.parent.mkdir()
    return bag, write_bag(bag, 200)


def cut_copy(bag: Path, dest: Path, size: int, *, keep_metadata: bool = False) -> Path:
    """A copy of `bag` as a killed recorder leaves it: the .mcap cut at `size` bytes."""
    dest.mkdir(parents=True)
    data = (bag / "bag.mcap").read_bytes()
    (dest / "bag.mcap").write_bytes(data[:size])
    if keep_metadata:
        shutil.copy(bag / "metadata.yaml", dest / "metadata.yaml")
    return dest


def payload_ends(bag: Path, written: list[RawMessage]) -> list[int]:
    """Byte offset in the .mcap just past each message's record (chunks are uncompressed)."""
    data = (bag / "bag.mcap").read_bytes()
    ends = []
    for m in written:
        at = data.find(m.data)
        assert at > 0 and data.find(m.data, at + 1) == -1
        ends.append(at + len(m.data))
    return ends


def test_complete_bag_round_trip(complete_bag: tuple[Path, list[RawMessage]]) -> None:
    bag, written = complete_bag
    info = inspect_bag(bag)
    assert info.path == bag and info.mcap_path == bag / "bag.mcap"
    assert not info.truncated and info.recovery_note == ""
    assert info.topics == {MEASURED.name: MEASURED.msgtype, COMMAND.name: COMMAND.msgtype}
    assert info.counts == {MEASURED.name: 200, COMMAND.name: 200}
    assert info.message_count == 400
    assert (info.start_ns, info.end_ns) == (0, 199 * STEP_NS + 1000)
    assert list(read_raw_messages(bag)) == written
    assert list(read_raw_messages(bag, [COMMAND.name])) == [
        m for m in written if m.topic == COMMAND.name
    ]
    assert read_raw(bag)[MEASURED.name] == [m.data for m in written if m.topic == MEASURED.name]
    topic, t_ns, msg = list(read_messages(bag, [MEASURED.name]))[7]
    assert (topic, t_ns, list(msg.position)) == (MEASURED.name, 7 * STEP_NS, [7.0] * 4)


def test_offered_qos_is_reported_per_topic(complete_bag: tuple[Path, list[RawMessage]]) -> None:
    qos = inspect_bag(complete_bag[0]).offered_qos[MEASURED.name]
    assert qos == [
        {
            "history": "keep_last",
            "depth": contract.STREAM_DEPTH,
            "reliability": "reliable",
            "durability": "transient_local",
            "deadline": None,
            "lifespan": None,
            "liveliness": "system_default",
            "liveliness_lease_duration": None,
        }
    ]


def test_bare_mcap_file_is_a_complete_bag(complete_bag: tuple[Path, list[RawMessage]]) -> None:
    bag, written = complete_bag
    info = inspect_bag(bag / "bag.mcap")
    assert not info.truncated and info.message_count == 400
    assert info.offered_qos == inspect_bag(bag).offered_qos
    assert list(read_raw_messages(bag / "bag.mcap")) == written


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.5, 0.77, 0.95])
def test_truncated_bag_gives_every_whole_message_before_the_cut(
    complete_bag: tuple[Path, list[RawMessage]], tmp_path: Path, fraction: float
) -> None:
    bag, written = complete_bag
    ends = payload_ends(bag, written)
    size = int(ends[-1] * fraction)
    cut = cut_copy(bag, tmp_path / "killed" / "bag", size)
    expected = [m for m, end in zip(written, ends, strict=True) if end <= size]
    assert expected, "the cut should leave some messages"
    info = inspect_bag(cut)
    assert info.truncated
    assert info.message_count == len(expected)
    assert info.counts[MEASURED.name] + info.counts[COMMAND.name] == len(expected)
    assert (info.start_ns, info.end_ns) == (0, expected[-1].log_time_ns)
    assert info.offered_qos == inspect_bag(bag).offered_qos
    assert info.recovery_note == (
        f"truncated bag: recovered {len(expected)} messages "
        f"(0.000-{expected[-1].log_time_ns * 1e-9:.3f} s) from {cut / 'bag.mcap'}"
    )
    assert list(read_raw_messages(cut)) == expected
    positions = [list(msg.position) for _, _, msg in read_messages(cut, [COMMAND.name])]
    assert positions == [[k + 0.5] * 4 for k in range(len(positions))]


def test_cut_one_byte_short_of_a_message_loses_only_that_message(
    complete_bag: tuple[Path, list[RawMessage]], tmp_path: Path
) -> None:
    bag, written = complete_bag
    ends = payload_ends(bag, written)
    short = inspect_bag(cut_copy(bag, tmp_path / "a", ends[100] - 1))
    whole = inspect_bag(cut_copy(bag, tmp_path / "b", ends[100]))
    assert (short.message_count, whole.message_count) == (100, 101)


def test_cut_mcap_beside_its_metadata_is_truncated(
    complete_bag: tuple[Path, list[RawMessage]], tmp_path: Path
) -> None:
    bag, written = complete_bag
    size = (bag / "bag.mcap").stat().st_size - 40  # into the summary: every message is there
    cut = cut_copy(bag, tmp_path / "cut", size, keep_metadata=True)
    info = inspect_bag(cut)
    assert info.truncated and info.message_count == 400
    assert list(read_raw_messages(cut)) == written


def test_open_writer_leaves_a_readable_bag_after_each_flush(tmp_path: Path) -> None:
    """What a SIGKILLed recorder leaves: the file as it is on disk while still writing."""
    bag = tmp_path / "bag"
    writer = BagWriter(bag, flush_period_s=None)
    writer.__enter__()
    writer.add_topic(MEASURED.name, MEASURED.msgtype, [MEASURED.qos])
    for k in range(30):
        writer.write(MEASURED.name, k * STEP_NS, measured_cdr(k * STEP_NS, float(k)))
    writer.flush()
    writer.write(MEASURED.name, 30 * STEP_NS, measured_cdr(30 * STEP_NS, 30.0))  # in memory
    copy = tmp_path / "killed"
    copy.mkdir()
    shutil.copy(bag / "bag.mcap", copy / "bag.mcap")
    writer.close()
    info = inspect_bag(copy)
    assert info.truncated and info.counts == {MEASURED.name: 30}


def test_writer_flushes_on_its_own_every_period(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag, flush_period_s=0.0)  # every write
    writer.__enter__()
    writer.add_topic(MEASURED.name, MEASURED.msgtype, [MEASURED.qos])
    for k in range(5):
        writer.write(MEASURED.name, k * STEP_NS, measured_cdr(k * STEP_NS, float(k)))
    try:
        assert inspect_bag(bag).message_count == 5
    finally:
        writer.close()
    assert not inspect_bag(bag).truncated


def one_line_error(path: Path | str) -> str:
    with pytest.raises(BagError) as caught:
        inspect_bag(path)
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: ")
    return text


def test_missing_path(tmp_path: Path) -> None:
    assert "no such file or directory" in one_line_error(tmp_path / "nope")


def test_directory_that_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("no bag here\n")
    text = one_line_error(tmp_path)
    assert "not a bag (no metadata.yaml and no .mcap file)" in text


def test_run_directory_points_at_its_bag(complete_bag: tuple[Path, list[RawMessage]]) -> None:
    run = complete_bag[0].parent
    assert f"its bag is {run / 'bag'}" in one_line_error(run)


@pytest.mark.parametrize("name", ["garbage.mcap", "garbage.bin"])
def test_file_of_another_format(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b"%YAML 1.2\nthis is not an mcap file\n" * 10)
    assert "not an MCAP file" in one_line_error(path)


def test_empty_mcap(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "bag.mcap").write_bytes(b"")
    assert "empty" in one_line_error(tmp_path / "bag")


def test_mcap_cut_before_any_message(
    complete_bag: tuple[Path, list[RawMessage]], tmp_path: Path
) -> None:
    cut = cut_copy(complete_bag[0], tmp_path / "cut", 40)
    assert "no complete message" in one_line_error(cut)
    with pytest.raises(BagError):
        list(read_raw_messages(cut))


def test_missing_topics_are_listed(complete_bag: tuple[Path, list[RawMessage]]) -> None:
    info = inspect_bag(complete_bag[0])
    require_topics(info, [MEASURED.name, COMMAND.name], "reanalyze")
    with pytest.raises(BagError) as caught:
        require_topics(info, [MEASURED.name, "/fdi/residuals", "/diagnostics"], "reanalyze")
    assert str(caught.value) == (
        f"{complete_bag[0]}: lacks topics /fdi/residuals, /diagnostics (needed by reanalyze)"
    )


def test_readers_raise_bag_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such file"):
        list(read_messages(tmp_path / "nope"))
    with pytest.raises(BagError, match="no such file"):
        list(read_raw_messages(tmp_path / "nope"))
