"""The live view (`scenario --live PORT`, `record.live`): a WebSocket client of a live
lock-step run gets the messages the bag holds, in the bag's order, and a client that
subscribes and never reads changes nothing in the bag."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from rosbags.typesys import Stores, get_typestore
from scenario_runs import LOCKSTEP_SECONDS, SEED
from test_layouts import payloads

from sinus_bringup.record.bag_io import read_raw_messages
from sinus_bringup.record.live_client import LiveClient
from sinus_common import contract

WATCHED = (contract.MEASURED_JS.name, contract.DIAGNOSTICS.name)
LAYOUT = (
    Path(__file__).resolve().parents[1]
    / "src/sinus_bringup/config/foxglove/sinus_teleop_layout.json"
)
_TYPES = get_typestore(Stores.ROS2_JAZZY)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def connect_when_served(port: int, topics: tuple[str, ...], *, read: bool) -> LiveClient:
    """A client of the run's live view, as soon as the recorder serves it (polled)."""
    deadline = time.monotonic() + 60.0
    while True:
        try:
            return LiveClient(port, topics, read=read)
        except OSError:  # not listening yet
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def decoded(cdr: bytes, msgtype: str) -> bytes:
    """The message re-serialised (the sender's string padding is uninitialised)."""
    return bytes(_TYPES.serialize_cdr(_TYPES.deserialize_cdr(cdr, msgtype), msgtype))


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The session's reference lock-step run (normal, FLC, seed SEED) again, with the
    live view on, one client reading /slave/measured_js and /diagnostics and one
    subscribed to every topic that never reads."""
    out = tmp_path_factory.mktemp("live") / "run"
    port = free_port()
    command = [
        sys.executable,
        "-m",
        "sinus_bringup.scenario",
        *("--scenario", "normal", "--controller", "flc"),
        *("--duration", str(LOCKSTEP_SECONDS), "--seed", str(SEED)),
        *("--out", str(out), "--quiet", "--live", str(port)),
    ]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    try:
        reader = connect_when_served(port, WATCHED, read=True)
        every = tuple(t.name for t in contract.ALL_TOPICS)
        stalled = connect_when_served(port, every, read=False)
        stdout, stderr = process.communicate(timeout=600)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    reader.close()
    stalled.close()
    assert process.returncode == 0, f"scenario failed:\n{stdout}\n{stderr}"
    return {
        "out": out,
        "summary": json.loads((out / "summary.json").read_text()),
        "reader": reader,
    }


def test_a_live_client_gets_the_bags_messages_in_order(live_run: dict[str, Any]) -> None:
    reader: LiveClient = live_run["reader"]
    msgtypes = {t.name: t.msgtype for t in contract.ALL_TOPICS}
    in_bag: dict[str, list[tuple[int, bytes]]] = {t: [] for t in WATCHED}
    for m in read_raw_messages(live_run["out"] / "bag"):
        if m.topic in in_bag:
            in_bag[m.topic].append((m.log_time_ns, decoded(m.data, msgtypes[m.topic])))
    for topic in WATCHED:
        got = [(t, decoded(cdr, msgtypes[topic])) for t, cdr in reader.received.by_topic[topic]]
        assert in_bag[topic], topic
        assert got == in_bag[topic], (
            f"{topic}: {len(got)} live messages, {len(in_bag[topic])} in the bag"
        )
        assert reader.received.schemas[topic] == (msgtypes[topic], "ros2msg")
    # the stream is the run itself: one measurement per step, from step 0
    steps = [_TYPES.deserialize_cdr(c, msgtypes[WATCHED[0]]) for _, c in in_bag[WATCHED[0]]]
    assert steps[0].header.stamp.sec == 0 and steps[0].header.stamp.nanosec == 0
    assert len(steps) == live_run["summary"]["steps"] + 1


def _diagnosis_arrays(cdrs: list[bytes]) -> tuple[list[bytes], list[bytes]]:
    """/diagnostics split: (the diagnosis node's arrays in order, the others' sorted)."""
    mine, others = [], []
    for cdr in cdrs:
        msg = _TYPES.deserialize_cdr(cdr, contract.DIAGNOSTICS.msgtype)
        (mine if msg.status[0].name.startswith("diagnosis:") else others).append(cdr)
    return mine, sorted(others)


def test_a_client_that_never_reads_changes_nothing_in_the_bag(
    live_run: dict[str, Any], lockstep_run: dict[str, Any]
) -> None:
    """The live run's bag against the session's run of the same seed without the live
    view (its stalled client was subscribed to every topic, and connected until the
    run had stopped). Under the FLC the loop does not wait for the diagnosis node, which
    may still be behind when the run stops on a loaded machine: its streams are then a
    prefix of the other run's. Everything else is the same message for message."""
    summary = live_run["summary"]
    assert summary["lost"] == 0
    first = payloads(live_run["out"] / "bag")
    second = payloads(Path(lockstep_run["bag"]))
    assert first.keys() == second.keys()
    diagnosis_topics = {
        t for t, names in summary["graph"].items() if "diagnosis" in names.get("publishers", [])
    }
    for topic in first:
        if topic == contract.DIAGNOSTICS.name:
            (a, others_a), (b, others_b) = (
                _diagnosis_arrays(first[topic]),
                _diagnosis_arrays(second[topic]),
            )
            assert others_a == others_b, topic  # several publishers interleave on arrival
            n = min(len(a), len(b))
            assert n > 0 and a[:n] == b[:n], topic
        elif topic in diagnosis_topics:
            n = min(len(first[topic]), len(second[topic]))
            assert n > 0 and first[topic][:n] == second[topic][:n], topic
        else:
            assert first[topic] == second[topic], topic


def test_the_shipped_layout_finds_its_topics_and_fields_in_the_live_view(
    live_run: dict[str, Any],
) -> None:
    """Every topic the layout shows is advertised with its ros2msg schema, and every
    field it plots is in that schema."""
    from sinus_bringup.record.live import LiveView, schema_text

    text = LAYOUT.read_text()
    shown = set(re.findall(r'"(/[\w/]+)(?:\.(\w+)\[\d+\])?"', text))
    assert shown
    view = LiveView(0, topics=contract.ALL_TOPICS)
    try:
        client = LiveClient(view.port, tuple(sorted({t for t, _ in shown})), read=False)
        client.close()
    finally:
        view.close()
    msgtypes = {t.name: t.msgtype for t in contract.ALL_TOPICS}
    for topic, field in shown:
        assert client.received.schemas[topic] == (msgtypes[topic], "ros2msg"), topic
        if field:
            assert f"[] {field}\n" in schema_text(msgtypes[topic]), (topic, field)


def test_play_serves_what_it_plays(live_run: dict[str, Any]) -> None:
    """`play --live PORT`: the recorded run again, to a client as to the graph."""
    bag = live_run["out"] / "bag"
    port = free_port()
    command = [sys.executable, "-m", "sinus_bringup.play", str(bag)]
    command += ["--topics", *WATCHED, "--live", str(port)]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    try:
        client = connect_when_served(port, WATCHED, read=True)
        stdout, stderr = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    client.close()
    assert process.returncode == 0, stdout + stderr
    recorded = {t: [m.data for m in read_raw_messages(bag) if m.topic == t] for t in WATCHED}
    for topic in WATCHED:
        got = [cdr for _, cdr in client.received.by_topic[topic]]
        # the player starts at once: a client may miss the first few, never one after
        assert got and got == recorded[topic][len(recorded[topic]) - len(got) :], topic
