"""rosbag2 MCAP bags: writing raw CDR with the offered QoS, and reading them back.

Bags are rosbag2 directories (metadata.yaml + one .mcap, ros2msg schemas, CDR payloads),
written with rosbags so that ros2 bag, Foxglove, rosbags' AnyReader and mcap-ros2-support
all open them.

A recorder that is killed (SIGKILL, a crash, a power cut) leaves no metadata.yaml and an
.mcap without its summary and footer, cut wherever the last write stopped. Such a bag is
*truncated*, not lost: `inspect_bag`, `read_messages` and `read_raw_messages` read it
record by record with the mcap library's stream reader and keep every message that
reached the disk whole (rosbags' reader needs the summary and cannot). `BagWriter`
closes its MCAP chunk at least every `flush_period_s` of wall time, so a killed
recorder loses at most about that much of the run.
"""

from __future__ import annotations

import contextlib
import importlib
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

MCAP_MAGIC = b"\x89MCAP0\r\n"
# rosbag2 writes "infinite" durations as this (sec, nsec) sentinel.
_INFINITE = QosTime(sec=2147483647, nsec=4294967295)
# What a truncated record or chunk can raise while the stream reader parses it.
_CUT_ERRORS = (McapError, struct.error, ValueError, UnicodeDecodeError, IndexError, KeyError)


class BagError(Exception):
    """A bag that cannot be used as asked; the message is one line naming the path."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = " ".join(str(problem).split())  # always one line
        super().__init__(f"{path}: {self.problem}")


@dataclass(frozen=True)
class RawMessage:
    """One recorded message: its topic, type ("pkg/msg/Type"), log time and CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass
class BagInfo:
    """What a bag holds: topics, types, counts, the offered QoS and its time span.

    `path` is the bag as given (directory or .mcap file); `truncated` says the .mcap
    lacks its summary (the recorder did not close it) and the other fields describe
    what was recovered from it.
    """

    path: Path
    mcap_path: Path
    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    offered_qos: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    truncated: bool = False
    message_count: int = 0

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns)

    @property
    def recovery_note(self) -> str:
        """ "" for a complete bag, else one line saying what was recovered from where."""
        if not self.truncated:
            return ""
        return (
            f"truncated bag: recovered {self.message_count} messages "
            f"({self.start_ns * 1e-9:.3f}-{self.end_ns * 1e-9:.3f} s) from {self.mcap_path}"
        )


def message_class(msgtype: str) -> type:
    """The Python class of a ROS 2 message type written "pkg/msg/Type"."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)  # type: ignore[no-any-return]


def _duration(d: Any) -> QosTime:
    ns = int(d.nanoseconds)
    # rclpy reports "infinite" as a huge value; rosbag2 writes it as its own sentinel.
    if ns >= 0x7FFFFFFFFFFFFFFF or ns < 0:
        return _INFINITE
    return QosTime(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def rosbag_qos(profile: Any) -> Qos:
    """rosbags' Qos record of an rclpy QoSProfile, as rosbag2 stores offered QoS."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_duration(profile.deadline),
        lifespan=_duration(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _time_ns(t: QosTime) -> int | None:
    """A recorded QoS duration in ns; None for rosbag2's "infinite" (or a zero "default")."""
    if (t.sec, t.nsec) == tuple(_INFINITE) or (t.sec == 0 and t.nsec == 0):
        return None
    return int(t.sec) * 1_000_000_000 + int(t.nsec)


def qos_dict(qos: Qos) -> dict[str, Any]:
    """A recorded offered QoS profile as a plain dict (policy names in lower case)."""
    return {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": _time_ns(qos.deadline),
        "lifespan": _time_ns(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": _time_ns(qos.liveliness_lease_duration),
    }


class BagWriter:
    """A rosbag2 MCAP writer of raw CDR messages, one connection per topic.

    rosbags keeps the open MCAP chunk in memory until it holds 1 MiB; `write` closes it
    to the file whenever `flush_period_s` of wall time passed since the last time (None:
    only at 1 MiB and at close), so what a killed recorder leaves on disk is the run up
    to about that long ago.
    """

    def __init__(self, path: Path, *, flush_period_s: float | None = 0.5) -> None:
        self.path = Path(path)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.flush_period_s = flush_period_s
        self._last_flush = time.monotonic()

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._writer.storage is not None:
            self._writer.close()

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def add_topic(self, topic: str, msgtype: str, qos_profiles: Iterable[Any]) -> None:
        self._connections[topic] = self._writer.add_connection(
            topic,
            msgtype,
            typestore=TYPESTORE,
            offered_qos_profiles=[rosbag_qos(q) for q in qos_profiles],
        )
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, cdr: bytes) -> None:
        self._writer.write(self._connections[topic], t_ns, cdr)
        self.counts[topic] += 1
        if (
            self.flush_period_s is not None
            and time.monotonic() - self._last_flush >= self.flush_period_s
        ):
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand the file's buffer to the OS (a kill keeps it)."""
        self._last_flush = time.monotonic()
        storage: Any = self._writer.storage
        chunk = getattr(storage, "chunk", None)
        bio = getattr(storage, "bio", None)
        close_chunk = getattr(storage, "close_chunk", None)
        if chunk is None or bio is None or close_chunk is None:
            return  # not rosbags' MCAP writer as we know it: it flushes at 1 MiB itself
        if chunk.bio.tell():
            close_chunk()
        bio.flush()


# --- opening bags ------------------------------------------------------------------


@dataclass
class _Scan:
    """What the stream reader found in an .mcap: channels, messages, a footer or not."""

    channels: dict[int, tuple[str, str, list[Qos]]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # log, channel, cdr
    complete: bool = False


def _ends_with_footer(mcap_path: Path) -> bool:
    """True when the file ends as a closed MCAP does (the magic after the footer)."""
    try:
        size = mcap_path.stat().st_size
        if size < 2 * len(MCAP_MAGIC):
            return False
        with mcap_path.open("rb") as f:
            f.seek(size - len(MCAP_MAGIC))
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


def _scan_records(data: bytes, scan: _Scan, schemas: dict[int, str], keep_data: bool) -> None:
    """Schemas, channels and messages of a run of records (a chunk's content), in file
    order, up to the first record that is not whole (a cut chunk ends there)."""
    reader = StreamReader(BytesIO(data), skip_magic=True)
    with contextlib.suppress(*_CUT_ERRORS):
        # The stream reader reads a record's declared length and fails (EndOfFile) on
        # one that ends early, before yielding it; the clean end of `data` ends it too.
        for record in reader.records:
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                qos: list[Qos] = []
                with contextlib.suppress(Exception):
                    qos = parse_qos(record.metadata.get("offered_qos_profiles", ""))
                msgtype = schemas.get(record.schema_id, "")
                scan.channels[record.id] = (record.topic, msgtype, qos)
            elif isinstance(record, Message) and record.channel_id in scan.channels:
                scan.messages.append(
                    (record.log_time, record.channel_id, record.data if keep_data else b"")
                )


def _scan_mcap(bag: Path, mcap_path: Path, *, keep_data: bool) -> _Scan:
    """Read an .mcap front to back, without its summary, keeping every whole message.

    Top-level records are framed here (opcode, length) so that a chunk cut by a kill
    still gives the messages it holds; the records inside go through mcap's stream
    reader. Stops at the footer, at the end of the file, or at the first broken record.
    """
    scan = _Scan()
    schemas: dict[int, str] = {}
    try:
        size = mcap_path.stat().st_size
        with mcap_path.open("rb") as f:
            magic = f.read(len(MCAP_MAGIC))
            if not magic:
                raise BagError(bag, f"{mcap_path.name} is empty (0 bytes)")
            if magic != MCAP_MAGIC:
                raise BagError(bag, f"{mcap_path.name} is not an MCAP file (bad magic)")
            data_end = False
            while True:
                head = f.read(9)
                if len(head) < 9:
                    break
                opcode, length = struct.unpack("<BQ", head)
                cut = length > size - f.tell()
                body = f.read(min(length, max(0, size - f.tell())))
                if opcode == Opcode.FOOTER and not cut:
                    scan.complete = True
                    break
                if opcode == Opcode.DATA_END:
                    data_end = True  # the summary follows: no more messages
                elif data_end:
                    pass
                elif opcode == Opcode.CHUNK:
                    _scan_chunk(body, cut, scan, schemas, keep_data)
                elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE) and not cut:
                    _scan_records(head + body, scan, schemas, keep_data)
                if cut:
                    break
    except OSError as exc:
        raise BagError(bag, f"cannot read {mcap_path.name}: {exc.strerror or exc}") from None
    return scan


def _scan_chunk(
    body: bytes, cut: bool, scan: _Scan, schemas: dict[int, str], keep_data: bool
) -> None:
    try:
        chunk = Chunk.read(ReadDataStream(BytesIO(body)))
    except _CUT_ERRORS:
        return  # cut inside the chunk's own header: nothing of it is readable
    if chunk.compression:
        if cut:
            return  # a cut compressed chunk cannot be decompressed
        try:
            stream, length = get_chunk_data_stream(chunk)
            data = stream.read(length)
        except _CUT_ERRORS:
            return
    else:
        data = chunk.data
    _scan_records(data, scan, schemas, keep_data)


def _info_from_scan(bag: Path, mcap_path: Path, scan: _Scan) -> BagInfo:
    info = BagInfo(path=bag, mcap_path=mcap_path, truncated=not scan.complete)
    for topic, msgtype, qos in scan.channels.values():
        info.topics[topic] = msgtype
        info.counts.setdefault(topic, 0)
        info.offered_qos[topic] = [qos_dict(q) for q in qos]
    for _t_ns, channel, _data in scan.messages:
        info.counts[scan.channels[channel][0]] += 1
    if scan.messages:
        info.start_ns = min(m[0] for m in scan.messages)
        info.end_ns = max(m[0] for m in scan.messages)
    info.message_count = len(scan.messages)
    if info.truncated and not scan.messages:
        raise BagError(
            bag,
            f"{mcap_path.name} holds no complete message (cut before its first chunk "
            "reached the disk)",
        )
    return info


def _open(bag: Path) -> tuple[Path, BagInfo | None]:
    """The bag's .mcap, and its BagInfo when metadata.yaml describes a closed one (None:
    read it with the stream reader). BagError when the path holds no bag."""
    if not bag.exists():
        raise BagError(bag, "no such file or directory")
    if bag.is_file():
        return bag, None
    if not bag.is_dir():
        raise BagError(bag, "not a bag (neither a directory nor a file)")
    mcaps = sorted(bag.glob("*.mcap"))
    has_metadata = (bag / "metadata.yaml").is_file()
    if not mcaps:
        if has_metadata:
            raise BagError(bag, "metadata.yaml but no .mcap file (this project reads MCAP bags)")
        if (bag / "bag").is_dir():
            raise BagError(
                bag,
                f"not a bag (no metadata.yaml and no .mcap file); a run directory? "
                f"its bag is {bag / 'bag'}",
            )
        raise BagError(bag, "not a bag (no metadata.yaml and no .mcap file)")
    closed = all(_ends_with_footer(m) for m in mcaps)
    if has_metadata and closed:
        return mcaps[0], _inspect_metadata(bag, mcaps[0])
    if len(mcaps) > 1:
        names = ", ".join(m.name for m in mcaps)
        raise BagError(bag, f"several .mcap files ({names}) and not all closed: cannot recover")
    return mcaps[0], None


def _inspect_metadata(bag: Path, mcap_path: Path) -> BagInfo:
    """BagInfo of a closed rosbag2 directory, from its metadata.yaml (rosbags' reader)."""
    reader = Rosbag2Reader(bag)
    try:
        reader.open()
    except Exception as exc:  # rosbags' ReaderError and the YAML/OS errors it lets out
        raise BagError(bag, f"unreadable rosbag2 bag: {exc}") from None
    try:
        info = BagInfo(path=bag, mcap_path=mcap_path)
        for conn in reader.connections:
            info.topics[conn.topic] = conn.msgtype
            info.counts[conn.topic] = info.counts.get(conn.topic, 0) + int(conn.msgcount)
            info.offered_qos[conn.topic] = [
                qos_dict(q) for q in getattr(conn.ext, "offered_qos_profiles", [])
            ]
        info.message_count = int(reader.message_count)
        if info.message_count:
            info.start_ns = int(reader.start_time)
            info.end_ns = int(reader.end_time) - 1  # rosbags: one past the last message
        return info
    finally:
        reader.close()


def inspect_bag(path: Path | str) -> BagInfo:
    """Open a bag (rosbag2 directory or bare .mcap) and say what it holds.

    A directory without metadata.yaml, or whose .mcap lacks its footer (the recorder was
    killed), is read as a truncated bag: every whole message in the file counts, and
    `truncated` and `recovery_note` say so. BagError (one line, naming the path) for a
    missing path, a directory that is not a bag, an empty or non-MCAP file, or a
    truncated file with no complete message.
    """
    bag = Path(path)
    mcap_path, info = _open(bag)
    if info is not None:
        return info
    return _info_from_scan(bag, mcap_path, _scan_mcap(bag, mcap_path, keep_data=False))


def require_topics(info: BagInfo, topics: Iterable[str], needed_by: str) -> None:
    """BagError listing the `topics` the bag lacks (`needed_by` says who needs them)."""
    missing = [t for t in topics if t not in info.topics]
    if missing:
        raise BagError(info.path, f"lacks topics {', '.join(missing)} (needed by {needed_by})")


def read_raw_messages(bag: Path | str, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """Every recorded message (CDR exactly as recorded) of a bag, in log-time order.

    Complete and truncated bags alike (`inspect_bag`); `topics` keeps only those.
    """
    path = Path(bag)
    wanted = set(topics) if topics is not None else None
    mcap_path, info = _open(path)
    if info is not None:
        with AnyReader([path], default_typestore=TYPESTORE) as reader:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield RawMessage(conn.topic, conn.msgtype, int(t_ns), bytes(raw))
        return
    scan = _scan_mcap(path, mcap_path, keep_data=True)
    _info_from_scan(path, mcap_path, scan)  # BagError when nothing was recovered
    # Stable sort: messages logged at the same time keep their order in the file.
    for t_ns, channel, data in sorted(scan.messages, key=lambda m: m[0]):
        topic, msgtype, _qos = scan.channels[channel]
        if wanted is None or topic in wanted:
            yield RawMessage(topic, msgtype, t_ns, data)


def read_messages(bag: Path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, deserialised message) of a bag, in log-time order.

    Complete bags through rosbags' AnyReader; truncated ones (`inspect_bag`) through
    the stream reader and rosbags' typestore.
    """
    path = Path(bag)
    _mcap_path, info = _open(path)
    if info is not None:
        with AnyReader([path], default_typestore=TYPESTORE) as reader:
            wanted = set(topics) if topics is not None else None
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield conn.topic, t_ns, reader.deserialize(raw, conn.msgtype)
        return
    for m in read_raw_messages(path, topics):
        yield m.topic, m.log_time_ns, TYPESTORE.deserialize_cdr(m.data, m.msgtype)


def read_raw(bag: Path) -> dict[str, list[bytes]]:
    """Every topic's CDR payloads, in log-time order."""
    out: dict[str, list[bytes]] = {}
    for m in read_raw_messages(bag):
        out.setdefault(m.topic, []).append(m.data)
    return out
