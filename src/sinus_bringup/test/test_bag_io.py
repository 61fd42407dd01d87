from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages

from sinus_bringup.record.bag_io import BagWriter, read_messages, read_raw
from sinus_common import contract
from sinus_common.testing import joint_state_cdr


def write_bag(path: Path, n: int) -> list[bytes]:
    payloads = [joint_state_cdr(i * 2_000_000, np.full(4, float(i))) for i in range(n)]
    with BagWriter(path) as writer:
        writer.add_topic(
            contract.MEASURED_JS.name, contract.MEASURED_JS.msgtype, [contract.MEASURED_JS.qos]
        )
        for i, cdr in enumerate(payloads):
            writer.write(contract.MEASURED_JS.name, i * 2_000_000, cdr)
    return payloads


def test_round_trip_keeps_payloads_bytes(tmp_path: Path) -> None:
    payloads = write_bag(tmp_path / "bag", 25)
    assert read_raw(tmp_path / "bag") == {contract.MEASURED_JS.name: payloads}


def test_round_trip_deserialises_with_rosbags(tmp_path: Path) -> None:
    write_bag(tmp_path / "bag", 5)
    got = list(read_messages(tmp_path / "bag"))
    assert [t for _, t, _ in got] == [0, 2_000_000, 4_000_000, 6_000_000, 8_000_000]
    assert list(got[3][2].position) == [3.0, 3.0, 3.0, 3.0]
    assert list(got[3][2].name) == ["translation", "rotation", "deflection", "gripper"]


def test_bag_opens_with_mcap_ros2(tmp_path: Path) -> None:
    write_bag(tmp_path / "bag", 4)
    mcap_file = next((tmp_path / "bag").glob("*.mcap"))
    positions = [list(m.ros_msg.position) for m in read_ros2_messages(str(mcap_file))]
    assert positions == [[float(i)] * 4 for i in range(4)]


def test_offered_qos_is_recorded(tmp_path: Path) -> None:
    write_bag(tmp_path / "bag", 1)
    metadata = (tmp_path / "bag" / "metadata.yaml").read_text()
    assert "transient_local" in metadata or "durability: 1" in metadata
    assert f"depth: {contract.STREAM_DEPTH}" in metadata


def test_writer_refuses_existing_bag(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(Exception, match="exists"):
        BagWriter(tmp_path / "bag").__enter__()
