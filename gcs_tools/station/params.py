"""The station's parameter protocol: read the whole list, read one, write one (``GroundStation.param``)."""

from __future__ import annotations

import time

import numpy as np

from gcs_tools.station.link import StationLink
from gcs_tools.station.vehicle_state import Answer, FleetUnreachableError
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["Params"]

M = mavlink


class Params:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET over a :class:`StationLink`."""

    def __init__(self, link: StationLink) -> None:
        self._link = link

    def list_all(self, system_id: int, timeout_s: float = 3.0) -> dict[str, float]:
        """Every parameter of a vehicle (PARAM_REQUEST_LIST, missing indices re-read one by one).

        Raises
        ------
        FleetUnreachableError
            The list did not complete.
        """
        values: dict[int, tuple[str, float]] = {}
        count = [None]

        def listener(msg) -> None:
            if msg.get_type() == "PARAM_VALUE" and msg.get_srcSystem() == system_id:
                values[msg.param_index] = (msg.param_id, float(msg.param_value))
                count[0] = msg.param_count

        self._link.listeners.append(listener)
        try:
            self._link.send(system_id, M.MAVLink_param_request_list_message(system_id, 1))
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and (count[0] is None or len(values) < count[0]):
                self._link.pump(0.05)
                if count[0] is not None and time.monotonic() > end - timeout_s / 2:
                    for index in set(range(count[0])) - set(values):
                        self._link.send(system_id, M.MAVLink_param_request_read_message(system_id, 1, b"", index))
        finally:
            self._link.listeners.remove(listener)
        if count[0] is None or len(values) < count[0]:
            raise FleetUnreachableError(f"vehicle {system_id}: parameter list incomplete "
                                        f"({len(values)} of {count[0] or '?'})")
        return {name: value for name, value in (values[i] for i in sorted(values))}

    def get(self, system_id: int, name: str, timeout_s: float = 2.0) -> float | None:
        """One parameter (PARAM_REQUEST_READ by id, retried); None when the vehicle does not answer."""
        def match(m) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == system_id and m.param_id == name

        for _ in range(3):
            self._link.send(system_id, M.MAVLink_param_request_read_message(system_id, 1, name.encode(), -1))
            reply = self._link.wait_for(match, timeout_s / 3)
            if reply is not None:
                return float(reply.param_value)
        return None

    def set(self, system_id: int, name: str, value: float, timeout_s: float = 2.0) -> Answer:
        """PARAM_SET (retried until the PARAM_VALUE answer); accepted when the value read back is ``value``."""
        since = self._link.request_start()

        def match(m) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == system_id and m.param_id == name

        for _ in range(3):
            self._link.send(system_id, M.MAVLink_param_set_message(system_id, 1, name.encode(), value,
                                                                     M.MAV_PARAM_TYPE_REAL32))
            reply = self._link.wait_for(match, timeout_s / 3)
            if reply is not None:
                if np.float32(reply.param_value) == np.float32(value):
                    return Answer(system_id, True, M.MAV_RESULT_ACCEPTED)
                return Answer(system_id, False, M.MAV_RESULT_DENIED,
                              self._link.reason(system_id, since) or f"value stays {reply.param_value:g}")
        reason = self._link.reason(system_id, since)
        return Answer(system_id, False, M.MAV_RESULT_DENIED if reason else None, reason)
