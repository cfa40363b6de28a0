"""What the ground station knows of each node, and what a vehicle answers to a request.

:class:`VehicleState` is one row of the station's table (:class:`gcs_tools.station.link.StationLink`),
kept from the node's latest messages; its :meth:`~VehicleState.snapshot` is a row of
``heli-gcs status --json`` and of the web view. :class:`Answer` is one vehicle's answer to a
command, a parameter write, a formation or a path.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import DEFAULT_LEADER_SYSTEM_ID, WORLD_SYSTEM_ID
from heliform.px4_mode import main_sub, mode_of_heartbeat

__all__ = ["HEARTBEAT_LOST_S", "LEADER_SYSTEM_ID", "Answer", "FleetUnreachableError", "VehicleState"]

M = mavlink
LEADER_SYSTEM_ID = DEFAULT_LEADER_SYSTEM_ID
HEARTBEAT_LOST_S = 4.5
"""A node is lost after this many wall seconds without a heartbeat (4-5 missed beats at 1 Hz)."""


class FleetUnreachableError(RuntimeError):
    """No node (or not the one asked for) was heard."""


@dataclass
class VehicleState:
    """What the ground station knows of one node (latest values; wall times from ``time.monotonic``).

    Attributes
    ----------
    system_id : int
        MAVLink system id.
    heartbeat : message or None
        Latest HEARTBEAT.
    position_ned_m, velocity_ned_mps : (3,) float or None
        From LOCAL_POSITION_NED, m and m/s, NED from home.
    attitude_rad : (3,) float or None
        Roll, pitch, yaw from ATTITUDE, rad.
    sys_status, formation : message or None
        Latest SYS_STATUS and HELIFORM_FORMATION_STATUS.
    params : dict of str to float
        The latest value of every parameter heard in a PARAM_VALUE (an answer to any ground
        station's read or write that reached this one), by name.
    link_time_us : int
        Newest link-clock time seen from this node, us.
    """

    system_id: int
    address: tuple[str, int] | None = None
    heartbeat: object | None = None
    heartbeat_wall: float = 0.0
    last_wall: float = 0.0
    position_ned_m: list[float] | None = None
    velocity_ned_mps: list[float] | None = None
    attitude_rad: list[float] | None = None
    sys_status: object | None = None
    formation: object | None = None
    link_time_us: int = 0
    link_time_wall: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    texts: list[tuple[float, int, int, str]] = field(default_factory=list)  # wall, id, chunk_seq, text

    @property
    def is_world(self) -> bool:
        """The world process (system 250, which sends no HEARTBEAT to ground stations; or any node whose
        HEARTBEAT says autopilot INVALID), not a vehicle."""
        if self.system_id == WORLD_SYSTEM_ID:
            return True
        return self.heartbeat is not None and self.heartbeat.autopilot == M.MAV_AUTOPILOT_INVALID

    @property
    def is_follower(self) -> bool:
        """A helicopter of the fleet."""
        return self.heartbeat is not None and self.heartbeat.type == M.MAV_TYPE_HELICOPTER

    @property
    def is_leader(self) -> bool:
        return self.system_id == LEADER_SYSTEM_ID and not self.is_world

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        """Flight mode name (heliform's :class:`~heliform.protocol.Mode`, decoded from the PX4 custom_mode by
        :func:`heliform.px4_mode.mode_of_heartbeat`), ``LEADER`` for the virtual leader, ``?`` before a
        heartbeat, ``PX4_<main>_<sub>`` for an encoding no heliform mode has."""
        if self.heartbeat is None:
            return "?"
        if self.is_leader:
            return "LEADER"
        mode = mode_of_heartbeat(self.heartbeat.custom_mode, self.heartbeat.base_mode)
        if mode is None:
            main, sub = main_sub(self.heartbeat.custom_mode)
            return f"PX4_{main}_{sub}"
        return mode.name

    def heartbeat_age_s(self, now: float | None = None) -> float:
        """Wall seconds since the last heartbeat (inf if none)."""
        if self.heartbeat is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self.heartbeat_wall

    def snapshot(self, now: float | None = None) -> dict:
        """The JSON-able view of ``heli-gcs status --json`` (keys documented in docs/protocol.md)."""
        f, s = self.formation, self.sys_status
        age = self.heartbeat_age_s(now)

        def number(value) -> float | None:
            return None if value is None or not math.isfinite(value) else round(float(value), 4)

        return {
            "id": self.system_id,
            "kind": "leader" if self.is_leader else "follower" if self.is_follower else "other",
            "mode": self.mode,
            "armed": self.armed,
            "system_status": None if self.heartbeat is None else int(self.heartbeat.system_status),
            "position_ned_m": None if self.position_ned_m is None else [round(v, 3) for v in self.position_ned_m],
            "velocity_ned_mps": None if self.velocity_ned_mps is None else [round(v, 3) for v in self.velocity_ned_mps],
            "attitude_rad": None if self.attitude_rad is None else [round(v, 4) for v in self.attitude_rad],
            "formation_id": None if f is None else int(f.formation_id),
            "pending_formation_id": None if f is None or not f.pending_id else int(f.pending_id),
            "formation_error_m": None if f is None else number(f.formation_error),
            "consensus_error_m": None if f is None else number(f.consensus_error),
            "outer_disturbance_mps2": None if f is None else number(f.outer_disturbance),
            "inner_disturbance_radps2": None if f is None else number(f.inner_disturbance),
            "slot_ned_m": None if f is None else [round(v, 3) for v in (f.slot_north, f.slot_east, f.slot_down)],
            "neighbours": None if f is None else int(f.neighbours),
            "in_neighbours": None if f is None else [j + 1 for j in range(32) if f.in_neighbours >> j & 1],
            "leader_link": None if f is None else bool(f.leader_link),
            "neighbour_age_max_ms": None if f is None else int(f.neighbour_age_max),
            "formation_flags": None if f is None else int(f.flags),
            "link": {"heartbeat_age_s": None if math.isinf(age) else round(age, 3), "lost": age > HEARTBEAT_LOST_S,
                     "last_message_age_s": round((time.monotonic() if now is None else now) - self.last_wall, 3)},
            "loop_overruns": None if s is None else int(s.errors_count1),
            "load_permille": None if s is None else int(s.load),
            "neighbour_waits_failed": None if s is None else int(s.errors_count2),
            "link_time_s": round(self.link_time_us * 1e-6, 3),
        }


@dataclass(frozen=True)
class Answer:
    """One vehicle's answer to a request: ``accepted``, a MAV_RESULT, and the reason in words."""

    system_id: int
    accepted: bool
    result: int | None  # None: no answer
    text: str = ""
    reason: int = 0
    detail: int = 0

    def describe(self) -> str:
        if self.result is None:
            return f"vehicle {self.system_id}: no answer"
        name = M.enums["MAV_RESULT"][self.result].name.removeprefix("MAV_RESULT_") \
            if self.result in M.enums["MAV_RESULT"] else str(self.result)
        return f"vehicle {self.system_id}: {name}" + (f": {self.text}" if self.text else "")
