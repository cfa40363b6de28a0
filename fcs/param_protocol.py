"""The MAVLink parameter protocol of a follower over its :class:`fcs.params.ParamStore`.

PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, each answered with PARAM_VALUE to the
requester (REAL32, the index in :meth:`fcs.params.ParamStore.names`); an unknown name or index
and a refused value get a STATUSTEXT. A parameter set while disarmed takes effect at once (a
fresh controller); while armed the store refuses what must not change in flight. The virtual
leader speaks the same protocol over its :class:`fcs.params.LeaderParamStore` (``armed`` and
``applied`` given by :class:`fcs.leader.LeaderService`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from fcs.params import ParamError
from heliform.mavlink import heliform_dialect as mavlink

if TYPE_CHECKING:
    from fcs.service import VehicleService

__all__ = ["ParamProtocol"]

MSG = mavlink


def _param_name(msg) -> str:
    """``param_id`` of a request as text (pymavlink gives str or bytes)."""
    return msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")


class ParamProtocol:
    """The parameter messages of ``vehicle`` (its :attr:`~fcs.service.VehicleService.params`).

    ``armed()`` says whether the node is armed (default: the follower's modes); ``applied(name, msg, address)``
    runs after a change was accepted (default: a follower's fresh controller while disarmed, the log, the audit).
    """

    def __init__(self, vehicle: VehicleService, armed: Callable[[], bool] | None = None,
                 applied: Callable[[str, object, object], None] | None = None) -> None:
        self.vehicle = vehicle
        self.armed = armed or (lambda: vehicle.modes.armed)
        self.applied = applied or self._follower_applied

    def handlers(self) -> dict[int, object]:
        """Its GCS messages by MAVLink message id (for :meth:`fcs.node.MavlinkNode.handle`)."""
        return {MSG.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self.on_request_list,
                MSG.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self.on_request_read,
                MSG.MAVLINK_MSG_ID_PARAM_SET: self.on_set}

    def on_request_list(self, msg, address) -> None:
        """PARAM_REQUEST_LIST: every parameter, in order."""
        if msg.target_system in (0, self.vehicle.system_id):
            for name in self.vehicle.params.names():
                self.send_value(name, address)

    def on_request_read(self, msg, address) -> None:
        """PARAM_REQUEST_READ: one parameter, by index (>= 0) or by name."""
        v = self.vehicle
        if msg.target_system not in (0, v.system_id):
            return
        name = _param_name(msg)
        names = v.params.names()
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self.send_value(names[msg.param_index], address)
            else:
                v.statustext(f"param read: index {msg.param_index} out of range", MSG.MAV_SEVERITY_WARNING)
        elif name.rstrip("\x00") in names:
            self.send_value(name.rstrip("\x00"), address)
        else:
            v.statustext(f"param read: unknown parameter {name!r}", MSG.MAV_SEVERITY_WARNING)

    def on_set(self, msg, address) -> None:
        """PARAM_SET: the new value (or the refusal), then the parameter's PARAM_VALUE."""
        v = self.vehicle
        if msg.target_system not in (0, v.system_id):
            return
        name = _param_name(msg).rstrip("\x00")
        try:
            v.params.set(name, float(msg.param_value), self.armed())
            self.applied(name, msg, address)
        except ParamError as exc:
            v.statustext(f"param refused: {exc}"[:50], MSG.MAV_SEVERITY_WARNING)
            v.log(f"param refused: {exc}")
        if name in v.params.names():
            self.send_value(name, address)

    def _follower_applied(self, name: str, msg, address) -> None:
        v = self.vehicle
        v.controller = v.new_controller() if not v.modes.armed else v.controller
        v.log(f"param {name} = {v.params.value(name):g}")
        v.audit_event("param", address, msg, name=name, value=v.params.value(name))

    def send_value(self, name: str, address) -> None:
        """PARAM_VALUE of ``name`` to ``address``."""
        v = self.vehicle
        names = v.params.names()
        value = MSG.MAVLink_param_value_message(
            name.encode(), v.params.value(name), MSG.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
        )
        v.gcs.send(value, to=address)
