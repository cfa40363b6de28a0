"""The MAVLink mission protocol (mission type 0) of one node, as a pure state machine (no sockets, no clock).

Every call takes the message, the sender's address and the wall time (s) and returns a :class:`Reply`: the
messages to send to that address, a text for the ground (a refusal, a timeout) and whether the stored mission
changed. :meth:`MissionProtocol.poll` is called once per loop pass for the retries and the timeout.

Upload, driven by the node as in PX4 (``mavlink_mission.cpp``):
``MISSION_COUNT(n)`` -> ``MISSION_REQUEST_INT(0)`` -> ``MISSION_ITEM_INT(0)`` -> ... -> ``MISSION_ACK``. Each item
is checked as it arrives (``check(item)`` raising :class:`fcs.mission_items.MissionItemError`: the ACK carries its
result and the upload ends; the stored mission stays). A request not answered within :data:`RETRY_S` is sent again,
alternating ``MISSION_REQUEST_INT`` and ``MISSION_REQUEST`` as PX4 does (a GCS that knows only one form answers
one of them); an item other than the one asked for is ignored (the retry asks again); nothing from the sender
for :data:`TIMEOUT_S` ends the upload with a warning. A legacy ``MISSION_ITEM`` is taken as the float form of the
item. ``MISSION_COUNT(0)`` clears the mission. An item of the last upload that comes again after its ACK (the
ACK was lost) is answered with that ACK again.

Download, driven by the ground: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT(n)``; every ``MISSION_REQUEST_INT(seq)``
or legacy ``MISSION_REQUEST(seq)`` is answered with ``MISSION_ITEM_INT(seq)``, exactly as uploaded; a sequence
beyond the mission gets ``MISSION_ACK`` INVALID_SEQUENCE; the ground's final ``MISSION_ACK`` needs no answer.

``MISSION_CLEAR_ALL`` empties the mission (ACK ACCEPTED); ``MISSION_SET_CURRENT(seq)`` moves the current item and
is answered with ``MISSION_CURRENT``. Other mission types (fence, rally) are not kept: their uploads and clears get
``MISSION_ACK`` UNSUPPORTED, their downloads a count of 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from fcs.mission_items import MissionItem, MissionItemError
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["MAX_ITEMS", "MISSION_MSG_IDS", "RETRY_S", "TIMEOUT_S", "MissionProtocol", "Reply"]

M = mavlink
MAX_ITEMS = 100
"""Most items a mission may have."""
RETRY_S = 0.25
"""Wall seconds without the requested item before the request is sent again (PX4's MAVLINK_MISSION_RETRY_TIMEOUT)."""
TIMEOUT_S = 5.0
"""Wall seconds without a message from the uploader that end the upload (PX4's MAVLINK_MISSION_PROTOCOL_TIMEOUT)."""
ACK_AGAIN_S = 5.0
"""Wall seconds after an upload during which a repeated last item gets the ACK again."""

#: The messages :meth:`MissionProtocol.on_message` answers.
MISSION_MSG_IDS = (
    M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, M.MAVLINK_MSG_ID_MISSION_REQUEST,
    M.MAVLINK_MSG_ID_MISSION_ACK, M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
)


@dataclass
class Reply:
    """What a message (or a poll) comes to.

    Attributes
    ----------
    messages : list
        To send to ``to`` (the sender of the message; for a poll, the uploader).
    to : object
        The address to send them to.
    text : str
        For a STATUSTEXT warning ("" for none).
    changed : bool
        The stored mission was replaced or cleared.
    current_set : bool
        MISSION_SET_CURRENT moved the current item.
    """

    messages: list = field(default_factory=list)
    to: object = None
    text: str = ""
    changed: bool = False
    current_set: bool = False


@dataclass
class _Upload:
    """An upload in progress: who sends it, how many items, those received, the request last sent."""

    sysid: int
    compid: int
    address: object
    count: int
    items: list[MissionItem] = field(default_factory=list)
    sent_s: float = 0.0
    heard_s: float = 0.0
    int_form: bool = True


class MissionProtocol:
    """The mission of one node and its transfers.

    Parameters
    ----------
    check : callable ``(MissionItem) -> object``
        Reads one item for flying; raises :class:`fcs.mission_items.MissionItemError` to refuse it.
    items : list of MissionItem
        The stored mission to start with (from its file).

    Attributes
    ----------
    items : list of MissionItem
        The mission (the last complete upload; ``[]`` for none).
    current : int
        The current item (MISSION_CURRENT.seq).
    state : int
        MISSION_STATE_* for MISSION_CURRENT, kept by the node that flies the mission.
    """

    def __init__(self, check: Callable[[MissionItem], object], items: list[MissionItem] | None = None) -> None:
        self.check = check
        self.items: list[MissionItem] = list(items or [])
        self.current = 0
        self.state = M.MISSION_STATE_NOT_STARTED if self.items else M.MISSION_STATE_NO_MISSION
        self._upload: _Upload | None = None
        self._last_ack: tuple[int, int, int, float] | None = None  # (sysid, compid, last seq, when) of an upload

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def current_message(self):
        """MISSION_CURRENT of now: seq, total (items), mission_state."""
        return M.MAVLink_mission_current_message(self.current, len(self.items), self.state)

    # -- messages ------------------------------------------------------------------------------------------
    def on_message(self, msg, address, now_s: float) -> Reply:
        """Answer one mission message from ``address`` at wall time ``now_s``."""
        kind = msg.get_type()
        mission_type = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        reply = Reply(to=address)
        upload = self._upload
        if upload is not None and (sysid, compid) == (upload.sysid, upload.compid):
            upload.heard_s = now_s
        if kind == "MISSION_COUNT":
            return self._count(msg, address, now_s, reply)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if mission_type == M.MAV_MISSION_TYPE_MISSION:
                self._item(msg, now_s, reply)
            return reply
        if kind == "MISSION_REQUEST_LIST":
            count = len(self.items) if mission_type == M.MAV_MISSION_TYPE_MISSION else 0
            reply.messages.append(M.MAVLink_mission_count_message(sysid, compid, count, mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mission_type != M.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(self.items):
                reply.messages.append(M.MAVLink_mission_ack_message(
                    sysid, compid, M.MAV_MISSION_INVALID_SEQUENCE, mission_type))
                reply.text = f"mission download: no item {msg.seq} (mission of {len(self.items)})"
            else:
                reply.messages.append(self.items[msg.seq].message(sysid, compid))
        elif kind == "MISSION_CLEAR_ALL":
            if mission_type != M.MAV_MISSION_TYPE_MISSION:
                reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_UNSUPPORTED,
                                                                    mission_type))
            else:
                self._store([])
                reply.changed = True
                reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_ACCEPTED))
        elif kind == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < len(self.items):
                self.current, reply.current_set = int(msg.seq), True
            else:
                reply.text = f"mission set current: no item {msg.seq} (mission of {len(self.items)})"
            reply.messages.append(self.current_message())
        return reply  # MISSION_ACK: the end of a download, nothing to say

    def _count(self, msg, address, now_s: float, reply: Reply) -> Reply:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mission_type = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_UNSUPPORTED,
                                                                mission_type))
            reply.text = f"mission refused: mission type {mission_type} (only 0, the mission)"
            return reply
        self._upload = None
        if msg.count == 0:
            self._store([])
            reply.changed = True
            reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_ACCEPTED))
            return reply
        if msg.count > MAX_ITEMS:
            reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_NO_SPACE))
            reply.text = f"mission refused: {msg.count} items, at most {MAX_ITEMS}"
            return reply
        self._upload = _Upload(sysid, compid, address, int(msg.count), sent_s=now_s, heard_s=now_s)
        reply.messages.append(self._request(self._upload))
        return reply

    def _item(self, msg, now_s: float, reply: Reply) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        upload = self._upload
        if upload is None or (sysid, compid) != (upload.sysid, upload.compid):
            last = self._last_ack
            if last is not None and last[:3] == (sysid, compid, msg.seq) and now_s - last[3] < ACK_AGAIN_S:
                reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_ACCEPTED))
            return  # not uploading (a late retry), or another sender's: nothing to say
        if msg.seq != len(upload.items):
            return  # a repeat or one ahead: the retry asks for the one wanted
        try:
            item = MissionItem.from_message(msg)
            self.check(item)
        except MissionItemError as refusal:
            self._upload = None
            reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, refusal.result))
            reply.text = f"mission refused: {refusal}"
            return
        upload.items.append(item)
        if len(upload.items) < upload.count:
            upload.sent_s = now_s
            reply.messages.append(self._request(upload))
            return
        self._upload = None
        self._store(upload.items)
        self._last_ack = (sysid, compid, upload.count - 1, now_s)
        reply.changed = True
        reply.messages.append(M.MAVLink_mission_ack_message(sysid, compid, M.MAV_MISSION_ACCEPTED))

    def _request(self, upload: _Upload):
        seq = len(upload.items)
        if upload.int_form:
            return M.MAVLink_mission_request_int_message(upload.sysid, upload.compid, seq)
        return M.MAVLink_mission_request_message(upload.sysid, upload.compid, seq)

    def _store(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        self.current = 0
        self.state = M.MISSION_STATE_NOT_STARTED if self.items else M.MISSION_STATE_NO_MISSION

    # -- time ----------------------------------------------------------------------------------------------
    def poll(self, now_s: float) -> Reply:
        """The retry of an unanswered request, or the end of an upload whose sender fell silent."""
        upload = self._upload
        if upload is None:
            return Reply()
        reply = Reply(to=upload.address)
        if now_s - upload.heard_s > TIMEOUT_S:
            self._upload = None
            reply.text = (f"mission upload timed out: no item {len(upload.items)} of {upload.count} "
                          f"for {TIMEOUT_S:g} s (mission unchanged)")
        elif now_s - upload.sent_s > RETRY_S:
            upload.int_form = not upload.int_form
            upload.sent_s = now_s
            reply.messages.append(self._request(upload))
        return reply
