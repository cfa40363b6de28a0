"""The virtual leader's path, as the station sets it (``GroundStation.leader_path``).

A target to go to (SET_POSITION_TARGET_LOCAL_NED, echoed), a waypoint path (the mission
protocol), its speed and start, or one of the dialect's built-in paths (circle, figure eight).
Each goes to the leader heard (:meth:`StationLink.leader`, raising
:class:`FleetUnreachableError` when it is not) and returns its answer(s).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from gcs_tools.station.action import Action
from gcs_tools.station.link import StationLink
from gcs_tools.station.vehicle_state import Answer
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["LeaderPath"]

M = mavlink


class LeaderPath:
    """Paths of the virtual leader over a :class:`StationLink`; its commands through ``action``."""

    def __init__(self, link: StationLink, action: Action) -> None:
        self._link = link
        self._action = action

    def set_speed(self, speed_mps: float) -> list[Answer]:
        """The leader's ground speed along its path, m/s (MAV_CMD_DO_CHANGE_SPEED)."""
        return self._action.command([self._link.leader().system_id], M.MAV_CMD_DO_CHANGE_SPEED, 1, speed_mps, -1)

    def start(self, last: int) -> list[Answer]:
        """Fly the uploaded path from waypoint 0 to waypoint ``last`` (MAV_CMD_MISSION_START)."""
        return self._action.command([self._link.leader().system_id], M.MAV_CMD_MISSION_START, 0, last)

    def circle(self, radius_m: float, speed_mps: float, ramp_s: float) -> list[Answer]:
        """Circle of ``radius_m`` at ``speed_mps``, reached over ``ramp_s`` (MAV_CMD_HELIFORM_LEADER_CIRCLE)."""
        return self._action.command([self._link.leader().system_id], M.MAV_CMD_HELIFORM_LEADER_CIRCLE,
                                    radius_m, speed_mps, ramp_s)

    def figure8(self, a_m: float, b_m: float, speed_mps: float, ramp_s: float) -> list[Answer]:
        """Figure eight, ``a_m`` north half-width and ``b_m`` east lobe width, m, ``speed_mps`` at the crossing
        (MAV_CMD_HELIFORM_LEADER_FIGURE8)."""
        return self._action.command([self._link.leader().system_id], M.MAV_CMD_HELIFORM_LEADER_FIGURE8,
                                    a_m, b_m, speed_mps, ramp_s)

    def goto(self, target_ned_m: Sequence[float], timeout_s: float = 2.0) -> Answer:
        """SET_POSITION_TARGET_LOCAL_NED to the leader; accepted when it echoes POSITION_TARGET_LOCAL_NED."""
        leader = self._link.leader().system_id
        since = self._link.request_start()
        msg = M.MAVLink_set_position_target_local_ned_message(
            0, leader, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, *map(float, target_ned_m), 0, 0, 0, 0, 0, 0, 0, 0)

        def echo(m) -> bool:
            return (m.get_type() == "POSITION_TARGET_LOCAL_NED" and m.get_srcSystem() == leader
                    and np.allclose([m.x, m.y, m.z], target_ned_m, atol=1e-3))

        for _ in range(3):
            self._link.send(leader, msg)
            if self._link.wait_for(echo, timeout_s / 3) is not None:
                return Answer(leader, True, M.MAV_RESULT_ACCEPTED)
        reason = self._link.reason(leader, since)
        return Answer(leader, False, M.MAV_RESULT_DENIED if reason else None, reason)

    def upload(self, waypoints_ned_m: np.ndarray, timeout_s: float = 1.0, retries: int = 3) -> Answer:
        """Upload waypoints (m, NED) to the leader with the mission protocol (MISSION_COUNT, then one
        MISSION_ITEM_INT per MISSION_REQUEST_INT, until MISSION_ACK); retried when the leader falls silent."""
        leader = self._link.leader().system_id
        since = self._link.request_start()
        points = np.asarray(waypoints_ned_m, dtype=float)
        inbox: list = []

        def listener(msg) -> None:
            if msg.get_srcSystem() == leader and msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                                        "MISSION_ACK"):
                inbox.append(msg)

        def item(seq: int):
            n, e, d = points[seq]
            return M.MAVLink_mission_item_int_message(leader, 1, seq, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT,
                                                      int(seq == 0), 1, 0, 0, 0, 0, round(n * 1e4), round(e * 1e4),
                                                      float(d))

        self._link.listeners.append(listener)
        try:
            last_sent = None
            silent = 0
            self._link.send(leader, M.MAVLink_mission_count_message(leader, 1, len(points)))
            while silent < retries:
                end = time.monotonic() + timeout_s
                while not inbox and time.monotonic() < end:
                    self._link.pump(0.02)
                if not inbox:
                    silent += 1
                    if last_sent is None:
                        self._link.send(leader, M.MAVLink_mission_count_message(leader, 1, len(points)))
                    else:
                        self._link.send(leader, item(last_sent))
                    continue
                msg = inbox.pop(0)
                silent = 0
                if msg.get_type() == "MISSION_ACK":
                    if msg.type == M.MAV_MISSION_ACCEPTED:
                        return Answer(leader, True, M.MAV_RESULT_ACCEPTED)
                    name = M.enums["MAV_MISSION_RESULT"][msg.type].name if msg.type in M.enums["MAV_MISSION_RESULT"] \
                        else str(msg.type)
                    reason = self._link.reason(leader, since)
                    return Answer(leader, False, M.MAV_RESULT_DENIED, f"{name}: {reason}" if reason else name)
                if 0 <= msg.seq < len(points):
                    last_sent = msg.seq
                    self._link.send(leader, item(msg.seq))
        finally:
            self._link.listeners.remove(listener)
        return Answer(leader, False, None)
