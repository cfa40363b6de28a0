"""The receiving end of the MAVLink mission upload, for the virtual leader's waypoint paths.

The standard exchange (conventions.md section 3): the ground sends ``MISSION_COUNT``; the node
asks for each item in turn with ``MISSION_REQUEST_INT(seq)``; the ground answers with
``MISSION_ITEM_INT``; after the last item the node answers ``MISSION_ACK``. Accepted items are
``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_LOCAL_NED``, where ``x`` and ``y`` are north and east in
units of 1e-4 m and ``z`` is down in metres (MAVLink's MISSION_ITEM_INT convention for local
frames). A repeated item (the ground retrying) is answered again; ``MISSION_COUNT`` with 0 items
clears the mission. Anything else ends the upload with a ``MISSION_ACK`` error and a reason,
a waypoint outside the safety envelope (:class:`fcs.envelope.Envelope`) included (``MAV_MISSION_INVALID``,
the reason naming the limit).
"""

from __future__ import annotations

import math

import numpy as np

from fcs.envelope import Envelope
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["MAX_ITEMS", "MissionReceiver"]

M = mavlink
MAX_ITEMS = 100
"""Most waypoints a path may have."""


class MissionReceiver:
    """Mission upload state of one node.

    Attributes
    ----------
    waypoints_ned_m : (k, 3) float ndarray or None
        The last complete mission (None: none uploaded, or cleared).

    Parameters
    ----------
    envelope : Envelope, optional
        Where waypoints may be (default: the default envelope).
    """

    def __init__(self, envelope: Envelope | None = None) -> None:
        self.envelope = envelope or Envelope()
        self.waypoints_ned_m: np.ndarray | None = None
        self._count: int | None = None
        self._items: list[tuple[float, float, float]] = []

    def on_count(self, msg) -> tuple[list, str]:
        """Answer a MISSION_COUNT: ([replies], reason of a refusal or "")."""
        sys_id, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.mission_type != M.MAV_MISSION_TYPE_MISSION:
            return [M.MAVLink_mission_ack_message(sys_id, comp, M.MAV_MISSION_UNSUPPORTED, msg.mission_type)], \
                "mission refused: only the MISSION type (waypoints)"
        if msg.count == 0:
            self.waypoints_ned_m, self._count = None, None
            return [M.MAVLink_mission_ack_message(sys_id, comp, M.MAV_MISSION_ACCEPTED)], ""
        if msg.count > MAX_ITEMS:
            return [M.MAVLink_mission_ack_message(sys_id, comp, M.MAV_MISSION_NO_SPACE)], \
                f"mission refused: {msg.count} items, at most {MAX_ITEMS}"
        self._count, self._items = int(msg.count), []
        return [M.MAVLink_mission_request_int_message(sys_id, comp, 0)], ""

    def on_item(self, msg) -> tuple[list, str]:
        """Answer a MISSION_ITEM_INT: ([replies], reason of a refusal or "")."""
        sys_id, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self._count is None:
            return [], ""  # not uploading (a late retry): nothing to say
        if msg.seq == len(self._items) - 1:  # the ground did not hear our next request: ask again
            return [self._next(sys_id, comp)], ""
        error, reason = None, ""
        point = (msg.x * 1e-4, msg.y * 1e-4, float(msg.z))
        if msg.seq != len(self._items):
            error, reason = M.MAV_MISSION_INVALID_SEQUENCE, f"mission item {msg.seq}, expected {len(self._items)}"
        elif msg.frame != M.MAV_FRAME_LOCAL_NED:
            error = M.MAV_MISSION_UNSUPPORTED_FRAME
            reason = f"mission item {msg.seq}: frame {msg.frame}, need LOCAL_NED"
        elif msg.command != M.MAV_CMD_NAV_WAYPOINT:
            error, reason = M.MAV_MISSION_UNSUPPORTED, f"mission item {msg.seq}: command {msg.command}, need WAYPOINT"
        elif not all(math.isfinite(v) for v in point):
            error, reason = M.MAV_MISSION_INVALID, f"mission item {msg.seq}: non-finite position"
        elif (outside := self.envelope.refusal(np.array(point))) is not None:
            error, reason = M.MAV_MISSION_INVALID, f"mission item {msg.seq}: {outside}"
        if error is not None:
            self._count = None
            return [M.MAVLink_mission_ack_message(sys_id, comp, error)], f"mission refused: {reason}"
        self._items.append(point)
        if len(self._items) < self._count:
            return [self._next(sys_id, comp)], ""
        self.waypoints_ned_m, self._count = np.array(self._items), None
        return [M.MAVLink_mission_ack_message(sys_id, comp, M.MAV_MISSION_ACCEPTED)], ""

    def _next(self, sys_id: int, comp: int):
        return M.MAVLink_mission_request_int_message(sys_id, comp, len(self._items))
