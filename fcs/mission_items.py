"""Mission items as data: what a MISSION_ITEM(_INT) carries, what heliform flies of it, and the file it persists in.

A :class:`MissionItem` keeps the fields of ``MISSION_ITEM_INT`` exactly as they were uploaded (frame, command,
params, ``x``/``y`` as integers, ``z`` as a float), so a download returns what was uploaded. A legacy
``MISSION_ITEM`` (float ``x``/``y``) is stored in the integer form: degrees x 1e7 in the global frames, metres x
1e4 in ``MAV_FRAME_LOCAL_NED`` (MAVLink's MISSION_ITEM_INT convention), rounded.

:func:`mission_step` reads one item into a :class:`MissionStep` (what to fly, in NED metres around the fleet's
geodetic origin, :mod:`heliform.geodesy`), checking it against the envelope (:class:`fcs.envelope.Envelope`); a
refusal is a :class:`MissionItemError` with the ``MAV_MISSION_RESULT`` and a reason naming the item.

=================  ================================================  =========================================
command            frames                                            step
=================  ================================================  =========================================
NAV_WAYPOINT 16    GLOBAL 0, GLOBAL_INT 5 (z AMSL, m);               go to the point, hold ``param1`` s
                   GLOBAL_RELATIVE_ALT 3, _INT 6 (z above home, m);
                   LOCAL_NED 1 (x, y north, east x 1e-4 m; z down)
NAV_LOITER_TIME 19 as WAYPOINT                                       go to the point, hold ``param1`` s
NAV_TAKEOFF 22     as WAYPOINT                                       climb straight up to the item's altitude
NAV_LAND 21        as WAYPOINT (altitude ignored)                    go to the point, land (the node decides)
NAV_RETURN_TO...   any of the above, or MISSION 2                    return to where the mission started
DO_CHANGE_SPEED    any of the above, or MISSION 2                    ``param2`` m/s from here on (-1, NaN: same)
=================  ================================================  =========================================

In a global frame ``x = y = 0`` means "here" (the horizontal position when the step begins) for TAKEOFF, LAND and
LOITER_TIME, as for commands whose latitude and longitude are NaN. Item 0, a WAYPOINT in an absolute global frame
at ground level (below ``GF_ALT_MIN``), is the home row that QGC WPL files carry (MAVProxy's ``wp load`` sends it):
stored and downloaded, not flown (:attr:`StepKind.HOME`).
"""

from __future__ import annotations

import json
import math
from dataclasses import astuple, dataclass
from enum import Enum
from pathlib import Path

from fcs.envelope import Envelope
from heliform.atomic import write_json_atomic
from heliform.geodesy import geodetic_to_ned
from heliform.mavlink import heliform_dialect as mavlink

__all__ = [
    "GLOBAL_FRAMES", "MAX_HOLD_S", "MAX_SPEED_MPS", "MissionItem", "MissionItemError", "MissionStep", "Origin",
    "StepKind", "load_mission", "mission_step", "save_mission",
]

M = mavlink
#: Frames whose x, y are latitude, longitude (deg x 1e7), and whether z is above home (else AMSL).
GLOBAL_FRAMES = {M.MAV_FRAME_GLOBAL: False, M.MAV_FRAME_GLOBAL_INT: False,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT: True, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True}
POSITION_FRAMES = frozenset([*GLOBAL_FRAMES, M.MAV_FRAME_LOCAL_NED])
POSITION_COMMANDS = frozenset([M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_TAKEOFF,
                               M.MAV_CMD_NAV_LAND])
OTHER_COMMANDS = frozenset([M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_CHANGE_SPEED])
MAX_HOLD_S = 3600.0
"""Longest hold (WAYPOINT param1, LOITER_TIME param1), s."""
MAX_SPEED_MPS = 20.0
"""Fastest DO_CHANGE_SPEED, m/s (the leader's speed limit)."""


class MissionItemError(ValueError):
    """A mission item refused: ``result`` (MAV_MISSION_RESULT) and the reason (``str()``, naming the item)."""

    def __init__(self, result: int, reason: str) -> None:
        super().__init__(reason)
        self.result = result


@dataclass(frozen=True)
class MissionItem:
    """One item as uploaded (the fields of MISSION_ITEM_INT; mission type 0)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, msg) -> MissionItem:
        """The item of a MISSION_ITEM_INT, or of a legacy MISSION_ITEM (float x, y: scaled and rounded)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4 if msg.frame == M.MAV_FRAME_LOCAL_NED else 1.0
            x, y = (round(v * scale) if math.isfinite(v) else 0 for v in (x, y))
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                   float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), int(x), int(y),
                   float(msg.z))

    def message(self, target_system: int, target_component: int):
        """This item as the MISSION_ITEM_INT of a download."""
        return M.MAVLink_mission_item_int_message(target_system, target_component, *astuple(self),
                                                  M.MAV_MISSION_TYPE_MISSION)


class StepKind(Enum):
    """What one item makes the vehicle (or the leader's reference) do."""

    WAYPOINT = "waypoint"  # go to the point, then hold hold_s
    TAKEOFF = "takeoff"  # climb straight up to the point's altitude
    LAND = "land"  # go to the point (horizontally), then land
    RTL = "rtl"  # return to where the mission started
    SPEED = "speed"  # change the speed of the moves that follow
    HOME = "home"  # the home row of a QGC WPL file: nothing


@dataclass(frozen=True)
class MissionStep:
    """One item read for flying.

    Attributes
    ----------
    seq : int
        The item's index (MISSION_CURRENT, MISSION_ITEM_REACHED).
    kind : StepKind
        What it does.
    target_ned_m : (3,) tuple of float
        Where (NED, m, around the fleet's origin); north and east NaN: here. Unused by RTL and SPEED.
    hold_s : float
        Time to stay at the point, s (WAYPOINT, LOITER_TIME).
    speed_mps : float
        SPEED: the new speed, m/s; NaN: unchanged.
    """

    seq: int
    kind: StepKind
    target_ned_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    hold_s: float = 0.0
    speed_mps: float = math.nan


@dataclass(frozen=True)
class Origin:
    """The fleet's geodetic origin (NED (0, 0, 0)): ``lat_deg``, ``lon_deg``, ``alt_m`` AMSL (the fleet file's home)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def _position(item: MissionItem, origin: Origin) -> tuple[float, float, float]:
    """The item's point in NED (m); north and east NaN when a global item gives x = y = 0 ("here")."""
    if item.frame == M.MAV_FRAME_LOCAL_NED:
        return item.x * 1e-4, item.y * 1e-4, item.z
    relative = GLOBAL_FRAMES[item.frame]
    alt_amsl = origin.alt_m + item.z if relative else item.z
    if item.x == 0 and item.y == 0:
        return math.nan, math.nan, origin.alt_m - alt_amsl
    return geodetic_to_ned(item.x * 1e-7, item.y * 1e-7, alt_amsl, origin.lat_deg, origin.lon_deg, origin.alt_m)


def _hold(item: MissionItem, what: str) -> float:
    hold = item.param1
    if math.isnan(hold):
        return 0.0
    if not 0.0 <= hold <= MAX_HOLD_S:
        raise MissionItemError(M.MAV_MISSION_INVALID_PARAM1,
                               f"mission item {item.seq}: {what} time {hold:g} s not in [0, {MAX_HOLD_S:g}]")
    return float(hold)


def mission_step(item: MissionItem, origin: Origin, envelope: Envelope) -> MissionStep:
    """What item ``item`` flies, checked (frame, command, parameters, the point against ``envelope``).

    Raises
    ------
    MissionItemError
        UNSUPPORTED (a command heliform does not fly), UNSUPPORTED_FRAME, INVALID_PARAM1/2 (a hold or speed out of
        range), INVALID (a point that is not finite or outside the envelope); the reason names the item.
    """
    seq = item.seq
    if item.command not in POSITION_COMMANDS | OTHER_COMMANDS:
        raise MissionItemError(M.MAV_MISSION_UNSUPPORTED, f"mission item {seq}: command {item.command} not supported")
    if item.command in OTHER_COMMANDS:
        if item.frame not in POSITION_FRAMES | {M.MAV_FRAME_MISSION}:
            raise MissionItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"mission item {seq}: frame {item.frame}")
        if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return MissionStep(seq, StepKind.RTL)
        speed = item.param2
        if math.isnan(speed) or speed == -1.0:
            return MissionStep(seq, StepKind.SPEED)
        if not 0.0 < speed <= MAX_SPEED_MPS:
            raise MissionItemError(M.MAV_MISSION_INVALID_PARAM2,
                                   f"mission item {seq}: speed {speed:g} m/s not in (0, {MAX_SPEED_MPS:g}]")
        return MissionStep(seq, StepKind.SPEED, speed_mps=float(speed))
    if item.frame not in POSITION_FRAMES:
        raise MissionItemError(M.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"mission item {seq}: frame {item.frame}, need GLOBAL, GLOBAL_RELATIVE_ALT or LOCAL_NED")
    if not math.isfinite(item.z):
        raise MissionItemError(M.MAV_MISSION_INVALID, f"mission item {seq}: altitude not finite")
    here_allowed = item.command != M.MAV_CMD_NAV_WAYPOINT and item.frame in GLOBAL_FRAMES
    if item.frame in GLOBAL_FRAMES and item.x == 0 and item.y == 0 and not here_allowed:
        raise MissionItemError(M.MAV_MISSION_INVALID, f"mission item {seq}: waypoint at latitude 0, longitude 0")
    if item.frame in GLOBAL_FRAMES and not (abs(item.x) <= 90e7 and abs(item.y) <= 180e7):
        raise MissionItemError(M.MAV_MISSION_INVALID, f"mission item {seq}: latitude or longitude out of range")
    p = _position(item, origin)
    check = (0.0 if math.isnan(p[0]) else p[0], 0.0 if math.isnan(p[1]) else p[1], p[2])
    if (seq == 0 and item.command == M.MAV_CMD_NAV_WAYPOINT and not GLOBAL_FRAMES.get(item.frame, True)
            and -p[2] < envelope.alt_min_m and envelope.refusal(check, floor=False) is None):
        return MissionStep(seq, StepKind.HOME, p)
    land = item.command == M.MAV_CMD_NAV_LAND
    if land:  # the landing altitude is the ground's: only the horizontal point is checked
        check = (check[0], check[1], -max(envelope.alt_min_m, 0.0))
    outside = envelope.refusal(check)
    if outside is not None:
        raise MissionItemError(M.MAV_MISSION_INVALID, f"mission item {seq}: {outside}")
    if land:
        return MissionStep(seq, StepKind.LAND, p)
    if item.command == M.MAV_CMD_NAV_TAKEOFF:
        return MissionStep(seq, StepKind.TAKEOFF, p)
    what = "hold" if item.command == M.MAV_CMD_NAV_WAYPOINT else "loiter"
    return MissionStep(seq, StepKind.WAYPOINT, p, hold_s=_hold(item, what))


# -- persistence (a JSON next to the parameter files) ------------------------------------------------------
def save_mission(path: Path, items: list[MissionItem]) -> None:
    """Write ``items`` to ``path`` atomically (NaN params as null)."""
    write_json_atomic(path, {"mission_type": 0, "items": [list(astuple(i)) for i in items]})


def load_mission(path: Path, check=None) -> tuple[list[MissionItem], list[str]]:
    """The mission of ``path`` (none: ``[]``) and what was wrong with it; ``check(item)`` (raising
    :class:`MissionItemError`) refuses a stored mission the envelope no longer allows. Never raises."""
    if not path.exists():
        return [], []
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
        rows = data["items"]
        items = [MissionItem(int(r[0]), int(r[1]), int(r[2]), int(r[3]), int(r[4]),
                             *(math.nan if v is None else float(v) for v in r[5:9]), int(r[9]), int(r[10]),
                             math.nan if r[11] is None else float(r[11])) for r in rows]
        if [i.seq for i in items] != list(range(len(items))):
            raise ValueError("items out of sequence")
        for item in items:
            if check is not None:
                check(item)
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, IndexError) as exc:
        return [], [f"mission file {path}: refused ({exc}): no mission"]
    return items, []
