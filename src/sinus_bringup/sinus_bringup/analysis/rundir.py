"""The one reader of recorded runs: a run directory (or a bag) as typed arrays.

A run directory (what `python -m sinus_bringup.scenario --out DIR` writes) holds `bag/`
(rosbag2 MCAP), `params.yaml` (every node's parameters), `summary.json` and `config/`
(copies of the files the nodes read). `bag_of` is the one rule for finding the bag of a
path; `read_streams` reads a bag in one pass into

- `JointStream` per sensor_msgs/JointState topic: header stamps (N,) and log times (N,)
  in log order, position / velocity / effort (N, 4); a channel that did not hold four
  values (an injected malformed message) is NaN in its row, its `widths` entry says how
  many it held and `values(row, channel)` gives them as recorded;
- `PoseStream` per geometry_msgs/PoseStamped topic: stamps (N,) and positions (N, 3);
- the diagnostic arrays of /diagnostics and /fault/truth as `StatusArray`s (header stamp,
  each status's name, level, message and key/values), sorted by stamp (stable);
- the /clock times (N,) and the count of messages per topic read.

`RunDirectory` adds the run's files: summary.json, recorded parameters, identity. Every
consumer (run summaries, FDI scoring, reanalyze, the report, the reliability judges)
reads bags through here, so a stream is decoded, and a malformed message skipped, in one
place.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from sinus_bringup.record.bag_io import BagInfo, inspect_bag, read_messages, require_topics
from sinus_common import contract
from sinus_common.joints import N_JOINTS

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
NS = 1_000_000_000
CHANNELS = ("position", "velocity", "effort")
JOINT_TOPICS = frozenset(
    t.name for t in contract.ALL_TOPICS if t.msgtype == "sensor_msgs/msg/JointState"
)
POSE_TOPICS = frozenset(
    t.name for t in contract.ALL_TOPICS if t.msgtype == "geometry_msgs/msg/PoseStamped"
)
STATUS_TOPICS = frozenset((contract.DIAGNOSTICS.name, contract.FAULT_TRUTH.name))


def bag_of(path: Path) -> Path:
    """The rosbag2 directory of `path`: itself, or the `bag/` of a run directory (a
    directory with neither metadata.yaml nor an .mcap of its own, holding `bag/`)."""
    if (
        path.is_dir()
        and not (path / "metadata.yaml").exists()
        and not any(path.glob("*.mcap"))
        and (path / "bag").is_dir()
    ):
        return path / "bag"
    return path


def run_directory(bag: Path) -> Path:
    """The run directory of a bag directory (where params.yaml and summary.json live)."""
    return bag.parent


def header_stamp(msg: Any) -> int:
    """A message's header stamp [ns]."""
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


# --- streams --------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointStream:
    """One JointState topic as recorded, in log order (see the module docstring)."""

    stamps: IntArray
    log_ns: IntArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray
    widths: IntArray  # (N, 3): how many values position, velocity, effort held
    irregular: dict[tuple[int, str], FloatArray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamps.size)

    def ok(self, channel: str) -> npt.NDArray[np.bool_]:
        """Rows whose `channel` held one value per joint."""
        return np.asarray(self.widths[:, CHANNELS.index(channel)] == N_JOINTS)

    def values(self, row: int, channel: str) -> FloatArray:
        """The `channel` of message `row` exactly as recorded (any length)."""
        odd = self.irregular.get((row, channel))
        return odd if odd is not None else np.asarray(getattr(self, channel)[row])

    def by_stamp(
        self, channel: str, *, need: Iterable[str] = (), first: bool = False
    ) -> dict[int, FloatArray]:
        """`channel` (4,) by header stamp, over the rows where it and every `need` channel
        held one value per joint; the latest message of a stamp wins (`first`: the first)."""
        keep = self.ok(channel)
        for other in need:
            keep = keep & self.ok(other)
        values = getattr(self, channel)
        out: dict[int, FloatArray] = {}
        for k in np.flatnonzero(keep):
            t = int(self.stamps[k])
            if first and t in out:
                continue
            out[t] = values[k]
        return out


@dataclass(frozen=True)
class PoseStream:
    """One PoseStamped topic as recorded, in log order: stamps (N,), positions (N, 3) [m]."""

    stamps: IntArray
    position: FloatArray

    def by_stamp(self) -> dict[int, FloatArray]:
        """Position by header stamp (the latest message of a stamp wins)."""
        return {int(t): self.position[k] for k, t in enumerate(self.stamps)}


@dataclass(frozen=True)
class Status:
    """One diagnostic status: its name, level, message and key/values."""

    name: str
    level: int
    message: str
    values: dict[str, str]


@dataclass(frozen=True)
class StatusArray:
    """One diagnostic array message: its header stamp [ns] and statuses, in order."""

    stamp_ns: int
    statuses: tuple[Status, ...]


def _level(level: Any) -> int:
    """A status level: an int in the bag's messages, one byte in rclpy's."""
    return int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)


def status_arrays(messages: Iterable[Any]) -> list[StatusArray]:
    """DiagnosticArray messages (rclpy's or the bag's) as StatusArrays, in the order given."""
    return [
        StatusArray(
            header_stamp(msg),
            tuple(
                Status(s.name, _level(s.level), s.message, {kv.key: kv.value for kv in s.values})
                for s in msg.status
            ),
        )
        for msg in messages
    ]


@dataclass
class Streams:
    """What `read_streams` read from one bag."""

    joints: dict[str, JointStream] = field(default_factory=dict)
    poses: dict[str, PoseStream] = field(default_factory=dict)
    statuses: dict[str, list[StatusArray]] = field(default_factory=dict)
    clock_ns: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    counts: dict[str, int] = field(default_factory=dict)

    def joint(self, topic: str) -> JointStream:
        return self.joints.get(topic) or _joint_stream([], [], [])

    def pose(self, topic: str) -> PoseStream:
        return self.poses.get(topic) or PoseStream(np.zeros(0, np.int64), np.zeros((0, 3)))

    def status(self, topic: str) -> list[StatusArray]:
        return self.statuses.get(topic, [])


def _channel_row(values: Any) -> tuple[FloatArray, int, FloatArray | None]:
    a = np.asarray(values, dtype=float)
    if a.shape == (N_JOINTS,):
        return a, N_JOINTS, None
    return np.full(N_JOINTS, np.nan), int(a.size), a


def _joint_stream(stamps: list[int], log_ns: list[int], msgs: list[Any]) -> JointStream:
    rows = {c: np.full((len(msgs), N_JOINTS), np.nan) for c in CHANNELS}
    widths = np.zeros((len(msgs), len(CHANNELS)), dtype=np.int64)
    irregular: dict[tuple[int, str], FloatArray] = {}
    for k, msg in enumerate(msgs):
        for c, channel in enumerate(CHANNELS):
            row, widths[k, c], odd = _channel_row(getattr(msg, channel))
            rows[channel][k] = row
            if odd is not None:
                irregular[(k, channel)] = odd
    return JointStream(
        np.array(stamps, dtype=np.int64),
        np.array(log_ns, dtype=np.int64),
        rows["position"],
        rows["velocity"],
        rows["effort"],
        widths,
        irregular,
    )


def read_streams(bag: Path, topics: Iterable[str] | None = None) -> Streams:
    """One pass over `bag` (every topic, or `topics`) into typed streams."""
    wanted = sorted(set(topics)) if topics is not None else None
    joints: dict[str, tuple[list[int], list[int], list[Any]]] = {}
    poses: dict[str, tuple[list[int], list[FloatArray]]] = {}
    status_msgs: dict[str, list[Any]] = {}
    clock: list[int] = []
    counts: Counter[str] = Counter()
    for topic, log_ns, msg in read_messages(bag, topics=wanted):
        counts[topic] += 1
        if topic in JOINT_TOPICS:
            stamps, logs, msgs = joints.setdefault(topic, ([], [], []))
            stamps.append(header_stamp(msg))
            logs.append(int(log_ns))
            msgs.append(msg)
        elif topic in POSE_TOPICS:
            p = msg.pose.position
            pose_stamps, xyz = poses.setdefault(topic, ([], []))
            pose_stamps.append(header_stamp(msg))
            xyz.append(np.array([p.x, p.y, p.z]))
        elif topic in STATUS_TOPICS:
            status_msgs.setdefault(topic, []).append(msg)
        elif topic == contract.CLOCK.name:
            clock.append(int(msg.clock.sec) * NS + int(msg.clock.nanosec))
    return Streams(
        joints={t: _joint_stream(*v) for t, v in joints.items()},
        poses={
            t: PoseStream(np.array(s, dtype=np.int64), np.array(x).reshape(-1, 3))
            for t, (s, x) in poses.items()
        },
        statuses={
            t: sorted(status_arrays(m), key=lambda a: a.stamp_ns) for t, m in status_msgs.items()
        },
        clock_ns=np.array(clock, dtype=np.int64),
        counts=dict(sorted(counts.items())),
    )


# --- the run's files ------------------------------------------------------------------------


def read_run_summary(run_dir: Path) -> dict[str, Any]:
    """The run's summary.json (the scenario's), or {} if there is none or it is unreadable."""
    try:
        data = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def recorded_parameter(run_dir: Path, node: str, key: str) -> str:
    """One node's parameter as recorded in the run's params.yaml ("" if it is not there)."""
    try:
        data = yaml.safe_load((run_dir / "params.yaml").read_text())
        return str(data[node]["ros__parameters"][key])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return ""


def run_identity(run_dir: Path) -> dict[str, Any]:
    """scenario, controller, mode, seed, rate_hz of a run: from its summary.json, else (a
    run whose orchestration did not finish) what its params.yaml says."""
    run = read_run_summary(run_dir)
    keys = ("scenario", "controller", "mode", "seed", "rate_hz")
    out: dict[str, Any] = {k: run[k] for k in keys if k in run}
    if "scenario" not in out:
        scenario_file = recorded_parameter(run_dir, "bridge", "scenario_file")
        if scenario_file:
            out["scenario"] = Path(scenario_file).stem
    if "controller" not in out:
        controller = recorded_parameter(run_dir, "controller", "controller")
        if controller:
            out["controller"] = controller
    return out


@dataclass(frozen=True)
class RunDirectory:
    """A recorded run: its bag (and what the bag holds) and its run directory's files."""

    bag: Path
    info: BagInfo

    @property
    def run_dir(self) -> Path:
        return run_directory(self.bag)

    def summary(self) -> dict[str, Any]:
        return read_run_summary(self.run_dir)

    def parameter(self, node: str, key: str) -> str:
        return recorded_parameter(self.run_dir, node, key)

    def identity(self) -> dict[str, Any]:
        return run_identity(self.run_dir)

    def streams(self, topics: Iterable[str] | None = None) -> Streams:
        return read_streams(self.bag, topics)


def open_run(path: Path, needed: Iterable[str] = (), needed_by: str = "") -> RunDirectory:
    """The run at `path` (a run directory, a bag, or a bare .mcap), its bag inspected and
    the `needed` topics present (BagError, one line, otherwise)."""
    bag = bag_of(path)
    info = inspect_bag(bag)
    needed = list(needed)
    if needed:
        require_topics(info, needed, needed_by)
    return RunDirectory(bag, info)
