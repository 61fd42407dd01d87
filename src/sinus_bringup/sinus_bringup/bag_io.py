"""rosbag2 MCAP bags: writing raw CDR with the offered QoS, and reading them back.

Bags are rosbag2 directories (metadata.yaml + one .mcap, ros2msg schemas, CDR payloads),
written with rosbags so that ros2 bag, Foxglove, rosbags' AnyReader and mcap-ros2-support
all open them.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def message_class(msgtype: str) -> type:
    """The Python class of a ROS 2 message type written "pkg/msg/Type"."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)  # type: ignore[no-any-return]


def _duration(d: Any) -> QosTime:
    ns = int(d.nanoseconds)
    # rclpy reports "infinite" as a huge value; rosbag2 writes it as its own sentinel.
    if ns >= 0x7FFFFFFFFFFFFFFF or ns < 0:
        return QosTime(sec=2147483647, nsec=4294967295)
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


class BagWriter:
    """A rosbag2 MCAP writer of raw CDR messages, one connection per topic."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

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


def read_messages(bag: Path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, deserialised message) of a bag, in log-time order."""
    with AnyReader([Path(bag)], default_typestore=TYPESTORE) as reader:
        wanted = set(topics) if topics is not None else None
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, t_ns, reader.deserialize(raw, conn.msgtype)


def read_raw(bag: Path) -> dict[str, list[bytes]]:
    """Every topic's CDR payloads, in log-time order."""
    out: dict[str, list[bytes]] = {}
    with AnyReader([Path(bag)], default_typestore=TYPESTORE) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(bytes(raw))
    return out
