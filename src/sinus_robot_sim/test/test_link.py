"""The master link's communication faults (pure core): parsing, fates, delivery."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from sinus_robot_sim.faults import FaultScenarioError
from sinus_robot_sim.link import (
    DelayQueue,
    LinkFault,
    LinkScenarioError,
    LockstepRelay,
    MasterLink,
    load_scenario_link,
    parse_link,
)

DT = 2_000_000  # 500 Hz lock-step ticks [ns]
MS = 1_000_000
S = 1_000_000_000
CATALOGUE = Path(__file__).resolve().parents[1] / "config" / "scenarios"


def fault(kind: str, onset_s: float = 1.0, end_s: float | None = 2.0, **kw: float) -> LinkFault:
    return LinkFault(index=int(kw.pop("index", 0)), kind=kind, onset_s=onset_s, end_s=end_s, **kw)


def lockstep(
    faults: list[LinkFault], seed: int = 0, ticks: int = 1500
) -> tuple[list[int | None], LockstepRelay[int]]:
    """Drive a relay with one setpoint per tick (payload = its send stamp); what each tick
    delivers (the send stamp, or None for the empty marker)."""
    relay: LockstepRelay[int] = LockstepRelay(MasterLink(faults, seed))
    return [relay.tick(k * DT, k * DT) for k in range(ticks)], relay


# --- parsing -----------------------------------------------------------------------------


def test_every_kind_parses_with_its_fields() -> None:
    items = [
        {"kind": "delay", "onset_s": 1, "end_s": 2.0, "delay_s": 0.05},
        {"kind": "jitter", "onset_s": 1.0, "jitter_s": 0.02},
        {"kind": "drop", "onset_s": 0, "end_s": None, "probability": 0.3},
        {"kind": "burst", "onset_s": 1.5, "end_s": 1.6},
    ]
    link = parse_link(items, "s.yaml")
    assert [f.kind for f in link] == ["delay", "jitter", "drop", "burst"]
    assert [f.index for f in link] == [0, 1, 2, 3]
    assert link[0].parameters() == {"delay_s": 0.05}
    assert link[1].end_s is None and link[1].parameters() == {"jitter_s": 0.02}
    assert link[2].parameters() == {"probability": 0.3}
    assert link[3].parameters() == {}
    assert [f.to_mapping() for f in link] == [
        {"kind": "delay", "onset_s": 1.0, "end_s": 2.0, "delay_s": 0.05},
        {"kind": "jitter", "onset_s": 1.0, "jitter_s": 0.02},
        {"kind": "drop", "onset_s": 0.0, "probability": 0.3},
        {"kind": "burst", "onset_s": 1.5, "end_s": 1.6},
    ]
    assert parse_link(None, "s.yaml") == ()
    assert parse_link([], "s.yaml") == ()


@pytest.mark.parametrize(
    ("items", "match"),
    [
        ({"kind": "delay"}, r"^s\.yaml: link: must be a list"),
        (["delay"], r"^s\.yaml: link\[0\]: must be a mapping"),
        ([{"onset_s": 1, "delay_s": 0.1}], r"^s\.yaml: link\[0\]\.kind: missing$"),
        ([{"kind": "delay", "delay_s": 0.1}], r"^s\.yaml: link\[0\]\.onset_s: missing$"),
        (
            [{"kind": "drop", "onset_s": 0, "probability": 0.1}, {"kind": "lag", "onset_s": 1}],
            r"^s\.yaml: link\[1\]\.kind: unknown kind 'lag' \(kinds: delay, jitter, drop, burst\)",
        ),
        (
            [{"kind": "delay", "onset_s": 1, "delay_s": 0.1, "joint": "rotation"}],
            r"^s\.yaml: link\[0\]\.joint: unknown field",
        ),
        ([{"kind": "delay", "onset_s": -1, "delay_s": 0.1}], r"link\[0\]\.onset_s: must be >= 0"),
        (
            [{"kind": "delay", "onset_s": "soon", "delay_s": 0.1}],
            r"link\[0\]\.onset_s: must be a number",
        ),
        ([{"kind": "delay", "onset_s": True, "delay_s": 0.1}], r"link\[0\]\.onset_s: must be a"),
        (
            [{"kind": "delay", "onset_s": 2, "end_s": 1, "delay_s": 0.1}],
            r"link\[0\]\.end_s: must be after onset_s",
        ),
        ([{"kind": "delay", "onset_s": 1}], r"^s\.yaml: link\[0\]\.delay_s: missing \(kind delay"),
        ([{"kind": "jitter", "onset_s": 1}], r"link\[0\]\.jitter_s: missing"),
        ([{"kind": "drop", "onset_s": 1}], r"link\[0\]\.probability: missing"),
        (
            [{"kind": "drop", "onset_s": 1, "probability": 1.5}],
            r"^s\.yaml: link\[0\]\.probability: must be in \[0, 1\], got 1\.5$",
        ),
        (
            [{"kind": "drop", "onset_s": 1, "probability": 0.5, "delay_s": 0.1}],
            r"link\[0\]\.delay_s: not a field of kind drop",
        ),
        ([{"kind": "burst", "onset_s": 1, "probability": 1}], r"link\[0\]\.probability: not a"),
        ([{"kind": "delay", "onset_s": 1, "delay_s": -0.01}], r"link\[0\]\.delay_s: must be in"),
        ([{"kind": "delay", "onset_s": 1, "delay_s": 60}], r"link\[0\]\.delay_s: must be in"),
        ([{"kind": "jitter", "onset_s": 1, "jitter_s": "x"}], r"link\[0\]\.jitter_s: must be a"),
    ],
)
def test_bad_link_entries_name_file_and_field(items: object, match: str) -> None:
    with pytest.raises(LinkScenarioError, match=match) as info:
        parse_link(items, "s.yaml")
    # The bridge and the scenario loader catch the fault list's error class.
    assert isinstance(info.value, FaultScenarioError)


def test_programmatic_link_faults_are_checked_too() -> None:
    with pytest.raises(LinkScenarioError, match=r"link\[3\]\.probability: must be in"):
        LinkFault(index=3, kind="drop", onset_s=0.0, probability=2.0)


def test_the_loader_names_file_and_field(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(
        "trajectory: sinus_access\nduration_s: 3\n"
        "link:\n  - {kind: drop, onset_s: 1, end_s: 2, probability: 1.5}\n"
    )
    with pytest.raises(LinkScenarioError) as info:
        load_scenario_link(path)
    assert str(info.value) == f"{path}: link[0].probability: must be in [0, 1], got 1.5"
    path.write_text(
        "trajectory: sinus_access\nduration_s: 3\n"
        "link:\n  - {kind: delay, onset_s: 1, end_s: 2, delay_s: 0.05}\n"
    )
    assert load_scenario_link(path) == (
        LinkFault(index=0, kind="delay", onset_s=1.0, end_s=2.0, delay_s=0.05),
    )


@pytest.mark.parametrize("name", ["link_delay", "link_jitter", "link_drop"])
def test_catalogue_link_scenarios(name: str) -> None:
    link = load_scenario_link(CATALOGUE / f"{name}.yaml")
    assert [(f.kind, f.onset_s, f.end_s) for f in link] == [(name[5:], 1.0, 2.0)]


# --- fates and lock-step delivery --------------------------------------------------------


def test_without_faults_every_setpoint_is_delivered_at_its_own_tick() -> None:
    link = MasterLink((), seed=3)
    relay: LockstepRelay[object] = LockstepRelay(link)
    payloads = [object() for _ in range(50)]
    for k, p in enumerate(payloads):
        assert relay.tick(k * DT, p) is p  # the very object: bit-identical content
    assert (relay.delivered, relay.empty_ticks, relay.superseded, relay.pending) == (50, 0, 0, 0)
    assert link.transit_ns(123) == 0 and link.lost == 0


def test_delay_holds_back_by_whole_ticks_and_supersedes_at_its_end() -> None:
    got, relay = lockstep([fault("delay", delay_s=0.05)])
    onset, end, delay = 500, 1000, 25  # ticks
    assert got[:onset] == [k * DT for k in range(onset)]
    assert got[onset : onset + delay] == [None] * delay  # nothing arrives for 50 ms
    assert got[onset + delay : end] == [(k - delay) * DT for k in range(onset + delay, end)]
    # The first setpoint sent after the end comes at once; the 25 in flight never count.
    assert got[end:] == [k * DT for k in range(end, 1500)]
    assert (relay.empty_ticks, relay.superseded, relay.pending) == (delay, delay, 0)


def test_a_delay_between_ticks_is_rounded_up_to_the_next_tick() -> None:
    got, _ = lockstep([fault("delay", onset_s=0.0, end_s=None, delay_s=0.003)], ticks=10)
    # 3 ms after its stamp: delivered at the first tick at or after, 4 ms later.
    assert got == [None, None, 0, DT, 2 * DT, 3 * DT, 4 * DT, 5 * DT, 6 * DT, 7 * DT]


def test_onset_is_inclusive_and_end_exclusive() -> None:
    got, _ = lockstep([fault("burst", onset_s=0.004, end_s=0.008)], ticks=6)
    assert got == [0, DT, None, None, 4 * DT, 5 * DT]


def test_drop_loses_each_setpoint_with_its_probability_and_nothing_else() -> None:
    got, relay = lockstep([fault("drop", probability=0.3)])
    window = got[500:1000]
    lost = [k for k, v in zip(range(500, 1000), window, strict=True) if v is None]
    assert 110 <= len(lost) <= 190  # 150 expected, sd ~10
    assert relay.link.lost == len(lost) and relay.empty_ticks == len(lost)
    # What is not lost comes on time; outside the window nothing is lost.
    assert all(v == k * DT for k, v in enumerate(got) if v is not None)
    assert None not in got[:500] + got[1000:]


def test_jitter_delivers_newer_setpoints_in_order_within_the_jitter() -> None:
    got, relay = lockstep([fault("jitter", jitter_s=0.02)])
    assert got[:500] == [k * DT for k in range(500)]
    delivered = [(k, v) for k, v in enumerate(got) if v is not None]
    stamps = [v for _, v in delivered]
    assert stamps == sorted(set(stamps))  # strictly newer each time
    assert all(0 <= k * DT - v <= 20 * MS for k, v in delivered)
    ticks = [k for k, _ in delivered]
    assert max(b - a for a, b in itertools.pairwise(ticks)) * DT <= 20 * MS
    window = got[500:1000]
    assert window.count(None) > 50  # overtaken setpoints leave ticks without a new one
    assert relay.superseded > 50
    assert relay.link.lost == 0


def test_the_fates_are_the_same_for_the_same_seed_only() -> None:
    faults = [fault("jitter", jitter_s=0.02), fault("drop", index=1, probability=0.3)]
    assert lockstep(faults, seed=5)[0] == lockstep(faults, seed=5)[0]
    assert lockstep(faults, seed=5)[0] != lockstep(faults, seed=6)[0]


def test_faults_combine_delay_plus_jitter_and_any_loss() -> None:
    link = MasterLink(
        [
            fault("delay", onset_s=0, end_s=None, delay_s=0.01),
            fault("jitter", onset_s=0, end_s=None, jitter_s=0.004, index=1),
            fault("burst", onset_s=1.0, end_s=1.1, index=2),
        ]
    )
    transits = [link.transit_ns(k * DT) for k in range(500)]
    assert all(t is not None and 10 * MS <= t <= 14 * MS for t in transits)
    assert len(set(transits)) > 100  # the jitter draws vary
    assert all(link.transit_ns(S + k * DT) is None for k in range(50))
    assert link.transit_ns(S + 50 * DT) is not None


def test_ticks_must_advance() -> None:
    relay: LockstepRelay[int] = LockstepRelay(MasterLink(()))
    relay.tick(DT, 1)
    with pytest.raises(ValueError, match="not after"):
        relay.tick(DT, 2)


def test_truth_names_the_active_kinds_and_their_parameters() -> None:
    link = MasterLink([fault("delay", delay_s=0.05), fault("drop", index=1, probability=0.3)])
    assert not link.truth(S - 1).faulty
    assert link.truth(S - 1).message == "no link fault"
    assert link.truth(0).values() == {"kind": "", "parameters": "", "ids": ""}
    t = link.truth(S)
    assert t.faulty and t.ids == (0, 1)
    assert t.message == "delay 50 ms, drop p=0.3 active"
    assert t.values() == {
        "kind": "delay,drop",
        "parameters": "delay_s=0.05; probability=0.3",
        "ids": "0,1",
    }
    assert not link.truth(2 * S).faulty


# --- real time -----------------------------------------------------------------------------


def test_delay_queue_pops_what_is_due_in_due_order() -> None:
    q: DelayQueue[str] = DelayQueue()
    q.push(30, "c")
    q.push(10, "a")
    q.push(30, "d")
    q.push(20, "b")
    assert len(q) == 4 and q.next_due_ns() == 10
    assert q.pop_due(9) == []
    assert q.pop_due(20) == ["a", "b"]
    assert q.pop_due(100) == ["c", "d"]  # ties in push order
    assert len(q) == 0 and q.next_due_ns() is None


def test_real_time_jitter_beyond_the_period_reorders() -> None:
    link = MasterLink([fault("jitter", onset_s=0, end_s=None, jitter_s=0.02)], seed=1)
    q: DelayQueue[int] = DelayQueue()
    for k in range(200):
        transit = link.transit_ns(k * DT)
        assert transit is not None
        q.push(k * DT + transit, k)
    order = q.pop_due(10 * S)
    assert sorted(order) == list(range(200))
    assert order != list(range(200))  # some overtook others
