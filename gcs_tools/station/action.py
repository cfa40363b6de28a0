"""The station's commands to vehicles: COMMAND_LONG with retries, and the flight actions built on it.

Like MAVSDK's ``action`` plugin: ``gs.action.arm(ids)``, ``takeoff``, ``land``, ``hold``,
``set_mode``; every one is a :meth:`Action.command` (resent until each vehicle's COMMAND_ACK, with
the STATUSTEXT reason on refusal) and returns one :class:`Answer` per vehicle.
"""

from __future__ import annotations

from collections.abc import Sequence

from gcs_tools.station.link import StationLink
from gcs_tools.station.vehicle_state import Answer
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from heliform.px4_mode import ENCODING

__all__ = ["Action"]

M = mavlink


class Action:
    """Commands over a :class:`StationLink` (``GroundStation.action``)."""

    def __init__(self, link: StationLink) -> None:
        self._link = link

    def command(self, system_ids: Sequence[int], command: int, *params: float, retries: int = 3,
                timeout_s: float = 1.0) -> list[Answer]:
        """COMMAND_LONG to each vehicle, resent until its COMMAND_ACK arrives (``retries`` tries of
        ``timeout_s`` each); return every vehicle's answer, with the STATUSTEXT reason on refusal."""
        ids = self._link.require(system_ids)
        since = self._link.request_start()
        acks = self._link.exchange(
            ids, lambda msg: msg.get_type() == "COMMAND_ACK" and msg.command == command,
            lambda sysid: self._link.send_command(sysid, command, *params), retries, timeout_s)
        answers = []
        for sysid in ids:
            ack = acks.get(sysid)
            if ack is None:
                answers.append(Answer(sysid, False, None))
            elif ack.result == M.MAV_RESULT_ACCEPTED:
                answers.append(Answer(sysid, True, ack.result))
            else:
                answers.append(Answer(sysid, False, ack.result, self._link.reason(sysid, since)))
        return answers

    def request(self, system_ids: Sequence[int], message_ids: Sequence[int], timeout_s: float = 1.0) -> None:
        """Ask every vehicle for one of each message now (MAV_CMD_REQUEST_MESSAGE); wait for the acks."""
        for msg_id in message_ids:
            self.command(system_ids, M.MAV_CMD_REQUEST_MESSAGE, msg_id, retries=2, timeout_s=timeout_s / 2)
        self._link.pump(0.05)


    def arm(self, ids: Sequence[int]) -> list[Answer]:
        """Arm the vehicles ``ids`` (MAV_CMD_COMPONENT_ARM_DISARM 1)."""
        return self.command(ids, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, ids: Sequence[int]) -> list[Answer]:
        """Disarm the vehicles ``ids`` (MAV_CMD_COMPONENT_ARM_DISARM 0; refused in flight)."""
        return self.command(ids, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def takeoff(self, ids: Sequence[int], alt_m: float) -> list[Answer]:
        """Take off to ``alt_m`` above home, m (MAV_CMD_NAV_TAKEOFF, param 7; yaw, latitude and longitude
        NaN: keep the heading, here)."""
        nan = float("nan")
        return self.command(ids, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, alt_m)

    def land(self, ids: Sequence[int]) -> list[Answer]:
        """Land where they are, heading kept (MAV_CMD_NAV_LAND, yaw and position NaN; each disarms 1 s after
        touchdown)."""
        nan = float("nan")
        return self.command(ids, M.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, 0)

    def set_mode(self, ids: Sequence[int], mode: Mode) -> list[Answer]:
        """Switch to flight mode ``mode`` (MAV_CMD_DO_SET_MODE with its PX4 main and sub mode,
        :mod:`heliform.px4_mode`)."""
        main, sub = ENCODING[mode]
        return self.command(ids, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def hold(self, ids: Sequence[int]) -> list[Answer]:
        """Switch to HOLD: each holds where it is."""
        return self.set_mode(ids, Mode.HOLD)
