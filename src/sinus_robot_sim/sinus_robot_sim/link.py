"""The master link's communication faults: delay, jitter, drops (pure core).

The bridge relays the master's setpoints (/master/setpoint_js -> /slave/setpoint_js)
through this model of the link. A scenario file may hold a list ``link`` beside its
``faults``; each entry is one fault of the link, active from ``onset_s`` (inclusive) to
``end_s`` (exclusive; absent or null: to the end of the run), in scenario time (the
message stamps, counted like the joint faults' times)::

    link:
      - {kind: delay, onset_s: 1.0, end_s: 2.0, delay_s: 0.05}     # every setpoint 50 ms late
      - {kind: jitter, onset_s: 1.0, end_s: 2.0, jitter_s: 0.02}   # + uniform 0 .. 20 ms
      - {kind: drop, onset_s: 1.0, end_s: 2.0, probability: 0.3}   # each one lost with p
      - {kind: burst, onset_s: 1.5, end_s: 1.6}                    # every one lost

What happens to a setpoint depends on the stamp it was sent with: its transit time is the
sum of the active delays and one uniform draw per active jitter; it is lost when any
active burst or any active drop's draw says so. Each entry draws from its own numpy
Generator spawned from the bridge's seed (every active random entry draws for every
message, lost or not), so the same seed and the same messages give the same fate.

Delivery, given the fates (`LockstepRelay`, `DelayQueue`):

- lock-step: one output per master tick, at the tick's stamp. A setpoint arrives at its
  stamp plus its transit time and is delivered at the first tick at or after that (so
  delays are whole ticks, rounded up). Of the setpoints delivered at a tick only the
  newest (by send stamp) counts, and only if it is newer than the last one delivered; a
  tick that delivers nothing new gives None (the bridge's empty marker).
- real time: each surviving setpoint is due at its stamp plus its transit time and goes
  out when due, with its own header; a large jitter reorders them, as a real link would.

With no link faults every setpoint is delivered at once, at its own tick.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

from sinus_robot_sim.faults import FaultScenarioError
from sinus_robot_sim.scenario_yaml import (
    entries,
    number,
    optional_float,
    read_scenario_mapping,
)
from sinus_robot_sim.scenario_yaml import ns as _ns

#: Link fault kinds and the parameter fields each one takes (all required).
LINK_KINDS: dict[str, tuple[str, ...]] = {
    "delay": ("delay_s",),
    "jitter": ("jitter_s",),
    "drop": ("probability",),
    "burst": (),
}
_COMMON_FIELDS = ("kind", "onset_s", "end_s")
_PARAMETER_FIELDS = ("delay_s", "jitter_s", "probability")
#: The largest delay or jitter a link fault may have [s] (a typo guard: a longer one
#: would hold a whole run's setpoints).
MAX_DELAY_S = 10.0

T = TypeVar("T")


class LinkScenarioError(FaultScenarioError):
    """A link list that cannot be used: ``<file>: link[i].<field>: <problem>``."""


@dataclass(frozen=True)
class LinkFault:
    """One fault of the master link; ``index`` is its position in the scenario's list."""

    index: int
    kind: str
    onset_s: float
    end_s: float | None = None
    delay_s: float | None = None
    jitter_s: float | None = None
    probability: float | None = None

    def __post_init__(self) -> None:
        values = {name: getattr(self, name) for name in (*_COMMON_FIELDS, *_PARAMETER_FIELDS)}
        _check_fields(values, f"<LinkFault {self.index}>", f"link[{self.index}]")

    @property
    def onset_ns(self) -> int:
        return _ns(self.onset_s)

    @property
    def end_ns(self) -> int | None:
        return None if self.end_s is None else _ns(self.end_s)

    def active(self, t_ns: int) -> bool:
        """Active at scenario time ``t_ns``: onset inclusive, end exclusive."""
        end = self.end_ns
        return t_ns >= self.onset_ns and (end is None or t_ns < end)

    def parameters(self) -> dict[str, float]:
        """The kind's parameters (delay_s, jitter_s or probability; none for a burst)."""
        return {name: float(getattr(self, name)) for name in LINK_KINDS[self.kind]}

    def describe(self) -> str:
        """e.g. "delay 50 ms", "jitter 0..20 ms", "drop p=0.3", "burst"."""
        if self.kind == "delay":
            return f"delay {float(self.delay_s or 0.0) * 1e3:g} ms"
        if self.kind == "jitter":
            return f"jitter 0..{float(self.jitter_s or 0.0) * 1e3:g} ms"
        if self.kind == "drop":
            return f"drop p={float(self.probability or 0.0):g}"
        return "burst"

    def to_mapping(self) -> dict[str, Any]:
        """The fault as a scenario-file entry."""
        out: dict[str, Any] = {"kind": self.kind, "onset_s": self.onset_s}
        if self.end_s is not None:
            out["end_s"] = self.end_s
        out.update(self.parameters())
        return out


def _check_fields(v: Mapping[str, Any], source: str, where: str) -> None:
    """Check the raw values of one link fault (every field present, None when absent)."""

    def fail(name: str, problem: str) -> LinkScenarioError:
        return LinkScenarioError(source, f"{where}.{name}", problem)

    kind = v["kind"]
    if not isinstance(kind, str) or kind not in LINK_KINDS:
        raise fail("kind", f"unknown kind {kind!r} (kinds: {', '.join(LINK_KINDS)})")
    onset, end = v["onset_s"], v["end_s"]
    if not number(onset):
        raise fail("onset_s", f"must be a number of seconds, got {onset!r}")
    if onset < 0:
        raise fail("onset_s", "must be >= 0")
    if end is not None:
        if not number(end):
            raise fail("end_s", f"must be a number of seconds or null, got {end!r}")
        if end <= onset:
            raise fail("end_s", f"must be after onset_s ({onset:g} s), got {end:g}")
    wanted = LINK_KINDS[kind]
    for name in _PARAMETER_FIELDS:
        value = v[name]
        if name not in wanted:
            if value is not None:
                raise fail(name, f"not a field of kind {kind} ({_kind_fields(kind)})")
            continue
        if value is None:
            raise fail(name, f"missing (kind {kind}: {_kind_fields(kind)})")
        if not number(value):
            raise fail(name, f"must be a number, got {value!r}")
        if name == "probability":
            if not 0.0 <= value <= 1.0:
                raise fail(name, f"must be in [0, 1], got {value:g}")
        elif not 0.0 <= value <= MAX_DELAY_S:
            raise fail(name, f"must be in [0, {MAX_DELAY_S:g}] s, got {value:g}")


def _kind_fields(kind: str) -> str:
    fields = (*_COMMON_FIELDS, *LINK_KINDS[kind])
    return f"its fields: {', '.join(fields)}"


def parse_link(items: object, source: str | os.PathLike[str]) -> tuple[LinkFault, ...]:
    """Validate a scenario's ``link`` list (None: no link faults) into LinkFaults.

    Raises LinkScenarioError naming ``source`` and the field, e.g.
    ``scenarios/x.yaml: link[1].probability: must be in [0, 1], got 1.5``.
    """
    src = os.fspath(source)
    out = []
    known = (*_COMMON_FIELDS, *_PARAMETER_FIELDS)
    for i, where, item in entries(
        items,
        src,
        name="link",
        what="link faults",
        known=known,
        required=("kind", "onset_s"),
        error=LinkScenarioError,
    ):
        values = {key: item.get(key) for key in known}
        _check_fields(values, src, where)
        out.append(
            LinkFault(
                index=i,
                kind=str(values["kind"]),
                onset_s=float(item["onset_s"]),
                end_s=optional_float(values["end_s"]),
                delay_s=optional_float(values["delay_s"]),
                jitter_s=optional_float(values["jitter_s"]),
                probability=optional_float(values["probability"]),
            )
        )
    return tuple(out)


def load_scenario_link(path: str | os.PathLike[str]) -> tuple[LinkFault, ...]:
    """The validated ``link`` of a scenario file (other top-level fields are not read).

    Raises LinkScenarioError (naming the file and the field) for an unreadable file,
    invalid YAML or an invalid link fault.
    """
    src, data = read_scenario_mapping(path, LinkScenarioError)
    return parse_link(data.get("link"), src)


@dataclass(frozen=True)
class LinkTruth:
    """The ground truth of the link at one instant: which of its faults are active."""

    active: tuple[LinkFault, ...]

    @property
    def faulty(self) -> bool:
        return bool(self.active)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(f.index for f in self.active)

    @property
    def message(self) -> str:
        if not self.active:
            return "no link fault"
        return f"{', '.join(f.describe() for f in self.active)} active"

    def values(self) -> dict[str, str]:
        """The KeyValues of the /fault/truth status: kind, parameters, ids."""
        return {
            "kind": ",".join(f.kind for f in self.active),
            "parameters": "; ".join(
                ", ".join(f"{k}={v:g}" for k, v in f.parameters().items()) or f.kind
                for f in self.active
            ),
            "ids": ",".join(str(f.index) for f in self.active),
        }


class MasterLink:
    """The fate of each setpoint sent over the link: its transit time, or lost.

    Times are scenario times in integer nanoseconds (lock-step: the stamps).
    """

    def __init__(self, faults: Sequence[LinkFault], seed: int = 0) -> None:
        self.faults: tuple[LinkFault, ...] = tuple(faults)
        children = np.random.SeedSequence([int(seed), 0x6C696E6B]).spawn(len(self.faults))
        self._rng = [np.random.default_rng(c) for c in children]
        self.sent = 0
        self.lost = 0

    def active(self, t_ns: int) -> tuple[LinkFault, ...]:
        return tuple(f for f in self.faults if f.active(t_ns))

    def truth(self, t_ns: int) -> LinkTruth:
        return LinkTruth(self.active(t_ns))

    def transit_ns(self, t_ns: int) -> int | None:
        """The transit time [ns] of a setpoint sent at ``t_ns``, None if it is lost.

        Draws once from every active jitter and drop entry (in list order), whatever the
        outcome, so each entry's stream does not depend on the others.
        """
        self.sent += 1
        delay = 0
        lost = False
        for f in self.faults:
            if not f.active(t_ns):
                continue
            if f.kind == "delay":
                delay += _ns(float(f.delay_s or 0.0))
            elif f.kind == "jitter":
                delay += round(float(self._rng[f.index].random()) * _ns(float(f.jitter_s or 0.0)))
            elif f.kind == "drop":
                lost |= bool(self._rng[f.index].random() < float(f.probability or 0.0))
            elif f.kind == "burst":
                lost = True
        if lost:
            self.lost += 1
            return None
        return delay


@dataclass
class _Pending(Generic[T]):
    arrival_ns: int
    stamp_ns: int
    payload: T = field(compare=False)


class LockstepRelay(Generic[T]):
    """Lock-step delivery over a MasterLink: one answer per master tick.

    ``tick(t_ns, payload)`` is called with every master setpoint in stamp order (each
    stamp is a tick); it returns the payload the link delivers at this tick, or None
    when nothing new arrived (see the module text). ``origin_ns`` is scenario time zero.
    """

    def __init__(self, link: MasterLink, origin_ns: int = 0) -> None:
        self.link = link
        self.origin_ns = int(origin_ns)
        self._pending: list[_Pending[T]] = []
        self.last_tick_ns: int | None = None
        self.last_delivered_ns: int | None = None  # send stamp of the newest delivered
        self.delivered = 0
        self.superseded = 0  # arrived after a newer one had been delivered: never used
        self.empty_ticks = 0

    @property
    def pending(self) -> int:
        return len(self._pending)

    def tick(self, t_ns: int, payload: T) -> T | None:
        if self.last_tick_ns is not None and t_ns <= self.last_tick_ns:
            raise ValueError(f"tick {t_ns} ns is not after the last one, {self.last_tick_ns} ns")
        self.last_tick_ns = t_ns
        transit = self.link.transit_ns(t_ns - self.origin_ns)
        if transit is not None:
            self._pending.append(_Pending(t_ns + transit, t_ns, payload))
        due = [p for p in self._pending if p.arrival_ns <= t_ns]
        newest: _Pending[T] | None = None
        if due:
            self._pending = [p for p in self._pending if p.arrival_ns > t_ns]
            newest = max(due, key=lambda p: p.stamp_ns)
            if self.last_delivered_ns is not None and newest.stamp_ns <= self.last_delivered_ns:
                newest = None
            self.superseded += len(due) - (newest is not None)
        if newest is None:
            self.empty_ticks += 1
            return None
        self.last_delivered_ns = newest.stamp_ns
        self.delivered += 1
        # What is still in flight and older than what was just delivered can never count.
        before = len(self._pending)
        self._pending = [p for p in self._pending if p.stamp_ns > newest.stamp_ns]
        self.superseded += before - len(self._pending)
        return newest.payload


class DelayQueue(Generic[T]):
    """Real time: items due at given times, popped when due (ties in push order)."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, T]] = []
        self._count = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, due_ns: int, item: T) -> None:
        heapq.heappush(self._heap, (int(due_ns), self._count, item))
        self._count += 1

    def next_due_ns(self) -> int | None:
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_ns: int) -> list[T]:
        """The items due at or before ``now_ns``, in due order."""
        out = []
        while self._heap and self._heap[0][0] <= now_ns:
            out.append(heapq.heappop(self._heap)[2])
        return out
