"""Formation changes requested from the ground (the heliform dialect), as a pure state machine.

Every follower receives the *whole* formation (one ``HELIFORM_FORMATION_SLOT`` row per follower:
its slot and its in-neighbours), then ``HELIFORM_FORMATION_COMMIT`` with an activation time on the
fleet's link clock. Each vehicle checks the whole formation with the same deterministic rules, so
for everything about its content (slot count, duplicate slots, spanning tree, finite numbers) all
vehicles give the same verdict; only the time rules (activation too soon) depend on when the
commit arrived, and a ground station cancels a formation that any vehicle refused before it takes
effect (``HELIFORM_FORMATION_CANCEL``). An accepted formation is *pending* until the first sample
at or after its activation time, when it replaces the graph and starts a smooth reshape of the
slots. The followers step one lockstep clock, so they all switch on the same tick and no vehicle
flies a mixed graph.

The rules, in the order they are checked (the first that fails is the reason given):

1. ``formation_id`` 0 is reserved (``BAD_ID``);
2. the leader id is the fleet's (``WRONG_LEADER``);
3. ``slot_count`` is the fleet's follower count and every row's vehicle id is in ``1..n``
   (``WRONG_COUNT``);
4. a row arrived for every follower (``INCOMPLETE``, detail: the missing ones);
5. offsets finite and within ``MAX_OFFSET_M``; transition finite (``NON_FINITE``);
6. transition duration in ``(0, MAX_TRANSITION_S]`` (``BAD_TRANSITION``);
7. no self-loop, no in-neighbour bit beyond ``n`` (``BAD_GRAPH``);
8. no two slots closer than ``MIN_SEPARATION_M`` (``DUPLICATE_SLOTS``, detail: the pair);
9. every follower reachable from the leader (``NO_SPANNING_TREE``, detail: the unreachable);
10. a repeat of the formation in force or of the pending one is accepted again, unchanged
    (retries are harmless); another pending formation (``BUSY``) or the in-force id with other
    content (``BAD_ID``) is refused;
11. every slot inside the safety envelope (``OUTSIDE_ENVELOPE``, detail: the vehicles; the check
    the vehicle passes in, :mod:`fcs.envelope`: the slot under the leader's current position);
12. activation at least ``MIN_LEAD_US`` after the vehicle's clock (``ACTIVATION_TOO_SOON``) and at
    most ``MAX_TRANSITION_S`` ahead of it (``ACTIVATION_TOO_LATE``: a formation pending for ever
    would make every later change ``BUSY``);
13. activation not inside the transition now running (``TRANSITION_IN_PROGRESS``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fcs.control.graph import CommGraph, _unreachable
from heliform.mavlink import heliform_dialect as mavlink

__all__ = [
    "MAX_OFFSET_M",
    "MAX_TRANSITION_S",
    "MIN_LEAD_US",
    "MIN_SEPARATION_M",
    "FormationChange",
    "FormationRefusedError",
    "FormationRequests",
    "SlotRow",
    "mask_of",
]

M = mavlink
MIN_SEPARATION_M = 0.5
"""Two slots closer than this (m, 3-D) are duplicates."""
MAX_OFFSET_M = 1000.0
"""Largest slot offset from the leader per axis, m."""
MAX_TRANSITION_S = 600.0
"""Longest reshape transition, s."""
MIN_LEAD_US = 200_000
"""An activation time must be at least this far ahead of the vehicle's link clock, us (time to
answer, for the ground station to cancel on a refusal, and to subscribe to new neighbours)."""


def mask_of(system_ids) -> int:
    """Bitmask with bit ``j - 1`` set for every system id ``j``."""
    mask = 0
    for j in system_ids:
        mask |= 1 << (int(j) - 1)
    return mask


@dataclass(frozen=True)
class SlotRow:
    """One follower's row of a formation: slot offset (m, NED, from the leader) and in-edges."""

    offset_ned_m: tuple[float, float, float]
    in_neighbours: int
    leader_link: bool


@dataclass(frozen=True)
class FormationChange:
    """An accepted formation.

    Attributes
    ----------
    formation_id : int
        1..65535.
    activation_us : int
        Link-clock time it takes effect, us.
    transition_s : float
        Duration of the quintic move from the slots in force to ``slots_ned_m``, s.
    slots_ned_m : (n, 3) float ndarray
        Offsets from the leader, m, NED, follower i - 1 in row i - 1.
    graph : CommGraph
        Unit-weight graph (spanning tree rooted at the leader checked).
    """

    formation_id: int
    activation_us: int
    transition_s: float
    slots_ned_m: np.ndarray
    graph: CommGraph

    def same_content(self, other: FormationChange) -> bool:
        """Same id, slots, graph, transition and activation time."""
        return (self.formation_id == other.formation_id and self.activation_us == other.activation_us
                and self.transition_s == other.transition_s
                and np.array_equal(self.slots_ned_m, other.slots_ned_m)
                and np.array_equal(self.graph.adjacency, other.graph.adjacency)
                and np.array_equal(self.graph.leader, other.graph.leader))


class FormationRefusedError(Exception):
    """A refused request: ``reason`` (HELIFORM_FORMATION_REASON), ``detail`` (bitmask of followers),
    ``str()`` the reason in words (the STATUSTEXT)."""

    def __init__(self, reason: int, text: str, detail: int = 0) -> None:
        super().__init__(text)
        self.reason = reason
        self.detail = detail


class FormationRequests:
    """One follower's view of the formation protocol: rows collected, pending and in-force formation.

    Parameters
    ----------
    n : int
        Followers in the fleet.
    leader_system_id : int
        The fleet's virtual leader.
    """

    def __init__(self, n: int, leader_system_id: int) -> None:
        self.n = n
        self.leader_system_id = leader_system_id
        self.collecting_id: int | None = None
        self.rows: dict[int, SlotRow] = {}
        self.pending: FormationChange | None = None
        self.active: FormationChange | None = None

    @property
    def active_id(self) -> int:
        """The formation in force (0: the one the vehicle started with)."""
        return 0 if self.active is None else self.active.formation_id

    def add_row(self, formation_id: int, vehicle_id: int, row: SlotRow) -> None:
        """Store one HELIFORM_FORMATION_SLOT; a row of another formation id starts a new collection."""
        if formation_id != self.collecting_id:
            self.collecting_id = formation_id
            self.rows = {}
        self.rows[int(vehicle_id)] = row

    def commit(self, formation_id: int, slot_count: int, leader_system_id: int, activation_us: int,
               transition_s: float, now_us: int, transition_end_us: int,
               slot_check: Callable[[np.ndarray], tuple[list[int], str] | None] | None = None) -> FormationChange:
        """Validate a HELIFORM_FORMATION_COMMIT; on success the returned change is pending.

        Parameters
        ----------
        now_us : int
            The vehicle's link clock, us.
        transition_end_us : int
            When the reshape now running ends (0 if none), us.
        slot_check : callable, optional
            ``slots (n, 3) -> None`` or ``(vehicle ids, why)`` of slots outside the envelope.

        Raises
        ------
        FormationRefusedError
            With the first rule (module docstring) that fails; nothing changes then.
        """
        change = self._validate(formation_id, slot_count, leader_system_id, int(activation_us), transition_s)
        if self.active is not None and change.formation_id == self.active.formation_id:
            if change.same_content(self.active):
                return self.active
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_BAD_ID,
                                        f"formation {formation_id} refused: that id is in force with other content")
        if self.pending is not None:
            if change.same_content(self.pending):
                return self.pending
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_BUSY,
                                        f"formation {formation_id} refused: formation {self.pending.formation_id} "
                                        "is pending (cancel it first)")
        outside = slot_check(change.slots_ned_m) if slot_check is not None else None
        if outside:
            bad, why = outside
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_OUTSIDE_ENVELOPE,
                                        f"formation {formation_id} refused: slot of {_names(bad)} {why}",
                                        mask_of(bad))
        if change.activation_us > now_us + round(MAX_TRANSITION_S * 1e6):
            ahead = (change.activation_us - now_us) / 1e6
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_ACTIVATION_TOO_LATE,
                                        f"formation {formation_id} refused: activation {ahead:.3g} s from now, "
                                        f"at most {MAX_TRANSITION_S:g} s ahead")
        if change.activation_us < now_us + MIN_LEAD_US:
            ahead = (change.activation_us - now_us) / 1e6
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_ACTIVATION_TOO_SOON,
                                        f"formation {formation_id} refused: activation {ahead:+.3f} s from now, "
                                        f"needs >= {MIN_LEAD_US / 1e6:g} s ahead")
        if change.activation_us < transition_end_us:
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_TRANSITION_IN_PROGRESS,
                                        f"formation {formation_id} refused: activation inside the transition "
                                        f"that ends at {transition_end_us / 1e6:.3f} s")
        self.pending = change
        return change

    def cancel(self, formation_id: int) -> None:
        """Drop the pending formation ``formation_id``; harmless if it is not pending.

        Raises
        ------
        FormationRefusedError
            ``ALREADY_ACTIVE`` when it is already in force.
        """
        if self.pending is not None and self.pending.formation_id == formation_id:
            self.pending = None
            return
        if self.active is not None and self.active.formation_id == formation_id:
            raise FormationRefusedError(M.HELIFORM_FORMATION_REASON_ALREADY_ACTIVE,
                                        f"cancel refused: formation {formation_id} is already in force")

    def due(self, t_us: int) -> FormationChange | None:
        """The pending formation if it takes effect at ``t_us`` (it is then in force), else None."""
        if self.pending is None or t_us < self.pending.activation_us:
            return None
        self.active, self.pending = self.pending, None
        return self.active

    # -- rules -----------------------------------------------------------------------------
    def _validate(self, formation_id: int, slot_count: int, leader_system_id: int, activation_us: int,
                  transition_s: float) -> FormationChange:
        n = self.n
        refuse = FormationRefusedError
        what = f"formation {formation_id} refused"
        if formation_id == 0:
            raise refuse(M.HELIFORM_FORMATION_REASON_BAD_ID, f"{what}: id 0 is reserved")
        if leader_system_id != self.leader_system_id:
            raise refuse(M.HELIFORM_FORMATION_REASON_WRONG_LEADER,
                         f"{what}: leader {leader_system_id} is not the fleet's leader {self.leader_system_id}")
        rows = self.rows if self.collecting_id == formation_id else {}
        outside = sorted(v for v in rows if not 1 <= v <= n)
        if slot_count != n or outside:
            raise refuse(M.HELIFORM_FORMATION_REASON_WRONG_COUNT,
                         f"{what}: {slot_count} slots{f', rows for {outside}' if outside else ''}; "
                         f"the fleet has followers 1..{n}")
        missing = [v for v in range(1, n + 1) if v not in rows]
        if missing:
            raise refuse(M.HELIFORM_FORMATION_REASON_INCOMPLETE,
                         f"{what}: no slot received for {_names(missing)}", mask_of(missing))
        slots = np.array([rows[v].offset_ned_m for v in range(1, n + 1)], dtype=float)
        bad = [v for v in range(1, n + 1) if not np.all(np.isfinite(slots[v - 1]))
               or np.any(np.abs(slots[v - 1]) > MAX_OFFSET_M)]
        if bad or not math.isfinite(transition_s):
            raise refuse(M.HELIFORM_FORMATION_REASON_NON_FINITE,
                         f"{what}: non-finite numbers or offsets beyond {MAX_OFFSET_M:g} m "
                         f"({_names(bad) if bad else 'transition'})", mask_of(bad))
        if not 0.0 < transition_s <= MAX_TRANSITION_S:
            raise refuse(M.HELIFORM_FORMATION_REASON_BAD_TRANSITION,
                         f"{what}: transition {transition_s:g} s not in (0, {MAX_TRANSITION_S:g}]")
        adjacency = np.zeros((n, n))
        leader = np.zeros(n)
        wrong = []
        for v in range(1, n + 1):
            row = rows[v]
            if row.in_neighbours >> n or row.in_neighbours >> (v - 1) & 1:
                wrong.append(v)
            adjacency[v - 1] = [(row.in_neighbours >> j) & 1 for j in range(n)]
            leader[v - 1] = 1.0 if row.leader_link else 0.0
        if wrong:
            raise refuse(M.HELIFORM_FORMATION_REASON_BAD_GRAPH,
                         f"{what}: self-loop or neighbour outside 1..{n} in the rows of {_names(wrong)}",
                         mask_of(wrong))
        for i in range(n):
            for j in range(i + 1, n):
                if float(np.linalg.norm(slots[i] - slots[j])) < MIN_SEPARATION_M:
                    raise refuse(M.HELIFORM_FORMATION_REASON_DUPLICATE_SLOTS,
                                 f"{what}: slots of {i + 1} and {j + 1} closer than {MIN_SEPARATION_M:g} m",
                                 mask_of([i + 1, j + 1]))
        unreachable = [i + 1 for i in _unreachable(adjacency, leader)]
        if unreachable:
            raise refuse(M.HELIFORM_FORMATION_REASON_NO_SPANNING_TREE,
                         f"{what}: {_names(unreachable)} unreachable from the leader (no spanning tree)",
                         mask_of(unreachable))
        slots.setflags(write=False)
        return FormationChange(formation_id, activation_us, float(transition_s), slots, CommGraph(adjacency, leader))


def _names(ids: list[int]) -> str:
    return ("vehicle " if len(ids) == 1 else "vehicles ") + ", ".join(str(v) for v in ids)
