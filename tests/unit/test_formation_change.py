"""The formation protocol's rules on one vehicle (fcs.formation_change), without sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcs.formation_change import MIN_LEAD_US, FormationRefusedError, FormationRequests, SlotRow
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink
WEDGE = [(-4.0, -4.0, 0.0), (-4.0, 4.0, 0.0), (-8.0, -8.0, 0.0), (-8.0, 8.0, 0.0)]
TREE = [(0, True), (0, True), (0b0001, False), (0b0010, False)]
NOW = 10_000_000


def requests_with(slots=WEDGE, rows=TREE, formation_id: int = 1) -> FormationRequests:
    r = FormationRequests(4, 100)
    for vid, (slot, (mask, leader)) in enumerate(zip(slots, rows, strict=True), start=1):
        r.add_row(formation_id, vid, SlotRow(slot, mask, leader))
    return r


def commit(r: FormationRequests, formation_id: int = 1, count: int = 4, leader: int = 100,
           activation: int = NOW + 1_000_000, transition: float = 3.0, end: int = 0):
    return r.commit(formation_id, count, leader, activation, transition, NOW, end)


@pytest.mark.parametrize(("change", "reason"), [
    (dict(formation_id=0),                        M.HELIFORM_FORMATION_REASON_BAD_ID),
    (dict(leader=7),                              M.HELIFORM_FORMATION_REASON_WRONG_LEADER),
    (dict(count=3),                               M.HELIFORM_FORMATION_REASON_WRONG_COUNT),
    (dict(formation_id=2),                        M.HELIFORM_FORMATION_REASON_INCOMPLETE),
    (dict(transition=math.nan),                   M.HELIFORM_FORMATION_REASON_NON_FINITE),
    (dict(transition=0.0),                        M.HELIFORM_FORMATION_REASON_BAD_TRANSITION),
    (dict(activation=NOW + MIN_LEAD_US - 1),      M.HELIFORM_FORMATION_REASON_ACTIVATION_TOO_SOON),
    (dict(activation=NOW - 5),                    M.HELIFORM_FORMATION_REASON_ACTIVATION_TOO_SOON),
    (dict(end=NOW + 2_000_000),                   M.HELIFORM_FORMATION_REASON_TRANSITION_IN_PROGRESS),
])
def test_a_commit_breaking_a_rule_is_refused_with_that_reason_and_nothing_is_pending(change, reason) -> None:
    r = requests_with()
    with pytest.raises(FormationRefusedError) as refused:
        commit(r, **change)
    assert refused.value.reason == reason
    assert r.pending is None and r.active_id == 0


@pytest.mark.parametrize(("slots", "rows", "reason", "detail"), [
    ([WEDGE[0], WEDGE[1], (-4.0, 4.3, 0.0), WEDGE[3]], TREE, M.HELIFORM_FORMATION_REASON_DUPLICATE_SLOTS, 0b0110),
    (WEDGE, [(0, True), (0, True), (0b1000, False), (0b0100, False)], M.HELIFORM_FORMATION_REASON_NO_SPANNING_TREE,
     0b1100),
    (WEDGE, [(0b0001, True), (0, True), (1, False), (2, False)], M.HELIFORM_FORMATION_REASON_BAD_GRAPH, 0b0001),
    (WEDGE, [(0, True), (0, True), (0b10000, False), (2, False)], M.HELIFORM_FORMATION_REASON_BAD_GRAPH, 0b0100),
    ([WEDGE[0], (math.inf, 0.0, 0.0), WEDGE[2], WEDGE[3]], TREE, M.HELIFORM_FORMATION_REASON_NON_FINITE, 0b0010),
])
def test_bad_formation_content_is_refused_naming_the_vehicles_concerned(slots, rows, reason, detail) -> None:
    r = requests_with(slots, rows)
    with pytest.raises(FormationRefusedError) as refused:
        commit(r)
    assert (refused.value.reason, refused.value.detail) == (reason, detail)
    assert r.pending is None


def test_an_accepted_formation_is_pending_until_its_activation_tick_then_in_force() -> None:
    r = requests_with()
    change = commit(r)
    assert r.pending is change and r.active_id == 0
    assert commit(r) is change  # a retried commit is harmless
    assert r.due(NOW + 999_999) is None
    assert r.due(NOW + 1_000_000) is change and r.active_id == 1 and r.pending is None
    assert commit(r) is change  # a retry after activation too
    np.testing.assert_array_equal(change.slots_ned_m, WEDGE)
    assert change.graph.leader.tolist() == [1, 1, 0, 0]
    assert change.graph.adjacency[3].tolist() == [0, 1, 0, 0]


def test_a_second_formation_while_one_is_pending_is_busy_until_the_first_is_cancelled() -> None:
    r = requests_with()
    commit(r)
    for vid in range(1, 5):
        r.add_row(2, vid, SlotRow(WEDGE[vid - 1], TREE[vid - 1][0], TREE[vid - 1][1]))
    with pytest.raises(FormationRefusedError) as refused:
        commit(r, formation_id=2)
    assert refused.value.reason == M.HELIFORM_FORMATION_REASON_BUSY
    r.cancel(1)
    r.cancel(1)  # harmless when nothing is pending
    assert commit(r, formation_id=2).formation_id == 2
    r.due(NOW + 1_000_000)
    with pytest.raises(FormationRefusedError) as refused:
        r.cancel(2)
    assert refused.value.reason == M.HELIFORM_FORMATION_REASON_ALREADY_ACTIVE


@settings(max_examples=300, deadline=None)
@given(rows=st.lists(st.tuples(st.integers(0, 255), st.floats(allow_nan=True, allow_infinity=True, width=32),
                               st.integers(0, 2**32 - 1), st.booleans()), max_size=8),
       count=st.integers(0, 255), leader=st.integers(0, 255), activation=st.integers(0, 2**64 - 1),
       transition=st.floats(allow_nan=True, allow_infinity=True, width=32), fid=st.integers(0, 65535))
def test_any_rows_and_commit_from_the_wire_give_a_formation_or_a_refusal_never_an_error(
        rows, count, leader, activation, transition, fid) -> None:
    r = FormationRequests(4, 100)
    for vid, value, mask, link in rows:
        r.add_row(fid, vid, SlotRow((value, -value, 0.0), mask, link))
    try:
        change = r.commit(fid, count, leader, activation, transition, NOW, 0)
    except FormationRefusedError as refusal:
        assert refusal.reason != M.HELIFORM_FORMATION_REASON_NONE and str(refusal)
        assert r.pending is None
    else:
        assert r.pending is change and change.graph.n == 4
