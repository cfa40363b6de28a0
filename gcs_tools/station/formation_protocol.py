"""The formation protocol of the heliform dialect (``GroundStation.formation``).

A formation goes to every follower as rows (HELIFORM_FORMATION_SLOT: its slot and in-neighbour
mask) and a commit (HELIFORM_FORMATION_COMMIT); each answers HELIFORM_FORMATION_ACK. Rows and
commit are resent to those that have not answered; on any refusal or silence the formation is
cancelled (HELIFORM_FORMATION_CANCEL) on those that accepted it, so none switches.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from fcs.control.graph import CommGraph
from gcs_tools.station.link import StationLink
from gcs_tools.station.vehicle_state import LEADER_SYSTEM_ID, Answer
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["FormationProtocol"]

M = mavlink


class FormationProtocol:
    """Formations over a :class:`StationLink`.

    Attributes
    ----------
    last_id : int
        The id of the last formation :meth:`set` sent (0 before one).
    """

    def __init__(self, link: StationLink) -> None:
        self._link = link
        self.last_id = 0

    def next_id(self) -> int:
        """An id no follower has in force or pending (1..65535)."""
        used = {0}
        for v in self._link.vehicles.values():
            if v.formation is not None:
                used |= {int(v.formation.formation_id), int(v.formation.pending_id)}
        return max(used) % 65535 + 1

    def current_graph(self, followers: Sequence[int]) -> CommGraph | None:
        """The graph in force, from the followers' HELIFORM_FORMATION_STATUS (None if one is missing)."""
        n = len(followers)
        adjacency, leader = np.zeros((n, n)), np.zeros(n)
        for row, sysid in enumerate(followers):
            status = self._link.vehicles[sysid].formation if sysid in self._link.vehicles else None
            if status is None:
                return None
            adjacency[row] = [(status.in_neighbours >> (j - 1)) & 1 for j in followers]
            leader[row] = float(status.leader_link)
        return CommGraph(adjacency, leader)

    def set(self, followers: Sequence[int], slots_ned_m: np.ndarray, in_neighbours: Sequence[int],
            leader_links: Sequence[bool], activation_us: int, transition_s: float,
            formation_id: int | None = None, retries: int = 3, timeout_s: float = 0.6) -> list[Answer]:
        """Send a formation to every follower and collect their HELIFORM_FORMATION_ACKs.

        Every follower receives every row (its slot and in-neighbour mask), then the commit; rows
        and commit are resent to those that have not answered. When any follower refuses or does
        not answer, the formation is cancelled on those that accepted it, so none switches.

        Parameters
        ----------
        followers : sequence of int
            System ids 1..n, in order; row k belongs to ``followers[k]``.
        slots_ned_m : (n, 3) float
            Offsets from the leader, m, NED.
        in_neighbours : (n,) int
            Bitmask per row: bit j - 1 = receives from system id j.
        leader_links : (n,) bool
            Whether each row receives the leader.
        activation_us : int
            Link-clock activation time, us.
        transition_s : float
            Reshape duration, s.

        Returns
        -------
        list of Answer
            One per follower; ``reason``/``detail`` from its ack.
        """
        ids = self._link.require(followers)
        formation_id = self.next_id() if formation_id is None else formation_id
        n = len(ids)
        rows = [M.MAVLink_heliform_formation_slot_message(0, 1, formation_id, ids[k], n, *map(float, slots_ned_m[k]),
                                                           int(in_neighbours[k]), int(bool(leader_links[k])))
                for k in range(n)]
        since = self._link.request_start()
        acks = self._formation_exchange(
            ids, formation_id, M.HELIFORM_FORMATION_OP_COMMIT, retries, timeout_s,
            lambda sysid: [*rows, M.MAVLink_heliform_formation_commit_message(
                sysid, 1, formation_id, n, LEADER_SYSTEM_ID, int(activation_us), float(transition_s))])
        answers = [self._formation_answer(sysid, acks.get(sysid), since) for sysid in ids]
        if not all(a.accepted for a in answers):
            accepted = [a.system_id for a in answers if a.accepted]
            if accepted:
                self.cancel(accepted, formation_id)
        self.last_id = formation_id
        return answers

    def cancel(self, followers: Sequence[int], formation_id: int, retries: int = 3,
               timeout_s: float = 0.5) -> list[Answer]:
        """HELIFORM_FORMATION_CANCEL to each follower (retried); their answers."""
        since = self._link.request_start()
        acks = self._formation_exchange(
            list(followers), formation_id, M.HELIFORM_FORMATION_OP_CANCEL, retries, timeout_s,
            lambda sysid: [M.MAVLink_heliform_formation_cancel_message(sysid, 1, formation_id)])
        return [self._formation_answer(sysid, acks.get(sysid), since) for sysid in followers]

    def _formation_exchange(self, ids: list[int], formation_id: int, op: int, retries: int, timeout_s: float,
                            messages: Callable[[int], list]) -> dict[int, object]:
        def send(sysid: int) -> None:
            for msg in messages(sysid):
                self._link.send(sysid, msg)

        return self._link.exchange(
            ids, lambda msg: (msg.get_type() == "HELIFORM_FORMATION_ACK" and msg.formation_id == formation_id
                              and msg.op == op), send, retries, timeout_s)

    def _formation_answer(self, sysid: int, ack, since: float) -> Answer:
        if ack is None:
            return Answer(sysid, False, None)
        if ack.result == M.MAV_RESULT_ACCEPTED:
            return Answer(sysid, True, ack.result)
        reason_name = M.enums["HELIFORM_FORMATION_REASON"][ack.reason].name.removeprefix("HELIFORM_FORMATION_REASON_") \
            if ack.reason in M.enums["HELIFORM_FORMATION_REASON"] else str(ack.reason)
        text = self._link.reason(sysid, since)
        return Answer(sysid, False, ack.result, f"{reason_name}: {text}" if text else reason_name, ack.reason,
                      ack.detail)
