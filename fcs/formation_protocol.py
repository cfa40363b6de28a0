"""The formation-change messages of a follower (the heliform dialect, docs/protocol.md).

HELIFORM_FORMATION_SLOT rows are gathered, HELIFORM_FORMATION_COMMIT checks and schedules the
change and HELIFORM_FORMATION_CANCEL withdraws it, each answered with HELIFORM_FORMATION_ACK
(a refusal also with a STATUSTEXT). The checks and the pending change are the pure
:class:`fcs.formation_change.FormationRequests`; the change is put in force by
:meth:`fcs.service.VehicleService.activate_due_formation` at its activation tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from fcs.control.offsets import FormationSlots
from fcs.formation_change import FormationChange, FormationRefusedError, SlotRow
from heliform.mavlink import heliform_dialect as mavlink

if TYPE_CHECKING:
    from fcs.service import VehicleService

__all__ = ["FORMATION_MSG_IDS", "FormationProtocol", "transition_end_us"]

MSG = mavlink
#: Every message of the formation protocol; those addressed to the vehicle go to :class:`FormationProtocol`.
FORMATION_MSG_IDS = (MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_SLOT, MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_COMMIT,
                     MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_CANCEL, MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_ACK,
                     MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS)


def transition_end_us(slots: FormationSlots) -> int:
    """When the reshape of ``slots`` ends (0 if none), us of link time."""
    if not slots.reshapes:
        return 0
    last = slots.reshapes[-1]
    return math.ceil((last.start_s + last.duration_s) * 1e6)


class FormationProtocol:
    """The formation requests to ``vehicle`` (its :attr:`~fcs.service.VehicleService.formations`)."""

    def __init__(self, vehicle: VehicleService) -> None:
        self.vehicle = vehicle
        self._by_id: dict[int, Callable[[object, tuple], None]] = {
            MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_SLOT: self._slot,
            MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_COMMIT: self._commit,
            MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_CANCEL: self._cancel,
        }

    def on_message(self, msg, address) -> None:
        """Any message of :data:`FORMATION_MSG_IDS` (one without a target fails here, as a handler error)."""
        if msg.target_system in (0, self.vehicle.system_id):
            handler = self._by_id.get(msg.get_msgId())
            if handler is not None:
                handler(msg, address)

    def _slot(self, msg, address) -> None:
        row = SlotRow((float(msg.north), float(msg.east), float(msg.down)), int(msg.in_neighbours),
                      bool(msg.leader_link))
        self.vehicle.formations.add_row(msg.formation_id, msg.vehicle_id, row)

    def _commit(self, msg, address) -> None:
        v = self.vehicle
        formations = v.formations
        op = MSG.HELIFORM_FORMATION_OP_COMMIT
        try:
            change = formations.commit(msg.formation_id, msg.slot_count, msg.leader_system_id,
                                       msg.activation_time_usec, msg.transition_s, v.clock_us,
                                       transition_end_us(v.slots), v.slot_check)
        except FormationRefusedError as refusal:
            self._ack(msg, address, op, refusal)
            v.audit_event("formation", address, msg, op="commit", formation_id=msg.formation_id, result="refused",
                          reason=str(refusal))
            return
        v.audit_event("formation", address, msg, op="commit", formation_id=msg.formation_id, result="accepted",
                      activation_us=change.activation_us, transition_s=change.transition_s,
                      slots_ned_m=change.slots_ned_m)
        # subscribe to new in-neighbours now, so their states flow before the activation time
        v.link.subscribe([int(j) + 1 for j in change.graph.in_neighbours(v.index)])
        self._ack(msg, address, op, None, change)
        if change is formations.pending:
            v.log(f"formation {change.formation_id} pending, in force at {change.activation_us / 1e6:.3f} s")

    def _cancel(self, msg, address) -> None:
        op = MSG.HELIFORM_FORMATION_OP_CANCEL
        try:
            self.vehicle.formations.cancel(msg.formation_id)
        except FormationRefusedError as refusal:
            self._ack(msg, address, op, refusal)
            return
        self.vehicle.audit_event("formation", address, msg, op="cancel", formation_id=msg.formation_id,
                                 result="accepted")
        self._ack(msg, address, op, None)

    def _ack(self, msg, address, op: int, refusal: FormationRefusedError | None,
             change: FormationChange | None = None) -> None:
        """HELIFORM_FORMATION_ACK to the requester; a refusal also goes out as a STATUSTEXT."""
        v = self.vehicle
        if refusal is None:
            result, reason, detail = MSG.MAV_RESULT_ACCEPTED, MSG.HELIFORM_FORMATION_REASON_NONE, 0
        else:
            result, reason, detail = MSG.MAV_RESULT_DENIED, refusal.reason, refusal.detail
            v.errors["commands_refused"] += 1
        activation = change.activation_us if change is not None else 0
        if refusal is not None:  # the reason first: a GCS holding the ACK has its text too
            v.statustext(str(refusal), MSG.MAV_SEVERITY_WARNING)
        v.gcs.send(MSG.MAVLink_heliform_formation_ack_message(
            msg.formation_id, op, result, reason, detail, activation, msg.get_srcSystem(), msg.get_srcComponent()),
            to=address)
