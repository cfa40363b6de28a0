"""Guided navigation of a follower: go to, pause, change speed, global setpoints, and the NaN
("unchanged / default") parameters of takeoff and land, as PX4 reads them.

===================================  ==========================================================================
``MAV_CMD_DO_REPOSITION`` (192)      p1 speed m/s (NaN or <= 0: the current guided speed), p2 flags
                                     (``CHANGE_MODE``: switch to HOLD; ``RELATIVE_YAW``), p4 yaw rad (NaN: keep
                                     the heading), p5-p7 latitude, longitude, altitude (NaN: unchanged; all NaN:
                                     pause, hold here). COMMAND_LONG: altitude AMSL (``MAV_FRAME_GLOBAL``, what
                                     QGroundControl sends); COMMAND_INT: its frame (``GLOBAL(_INT)`` AMSL,
                                     ``GLOBAL_RELATIVE_ALT(_INT)`` above home), x/y = degrees * 1e7, ``INT32_MAX``
                                     = unchanged
``MAV_CMD_DO_CHANGE_SPEED`` (178)    p1 speed type (0 air, 1 ground: both the horizontal speed here), p2 m/s (-1 or
                                     NaN: no change, -2: back to ``MPC_XY_CRUISE``), p3 throttle (-1, -2, NaN only)
``SET_POSITION_TARGET_GLOBAL_INT``   as ``SET_POSITION_TARGET_LOCAL_NED``, frames ``GLOBAL(_INT)`` and
(86)                                 ``GLOBAL_RELATIVE_ALT(_INT)``; echoed as ``POSITION_TARGET_GLOBAL_INT`` (87)
``MAV_CMD_NAV_TAKEOFF`` (22)         p4 yaw deg (NaN: keep), p5-p6 NaN or 0: here (elsewhere: refused), p7
                                     altitude (:func:`takeoff_altitude`)
``MAV_CMD_NAV_LAND`` (21)            p4 yaw deg (NaN: keep), p5-p6 NaN or 0: here (elsewhere: refused, fly there
                                     first with ``DO_REPOSITION``)
===================================  ==========================================================================

The decoding functions are pure (numbers in, numbers or a :class:`GuidedError` with the reason out); :class:`Guided`
applies them to a :class:`fcs.service.VehicleService`. Positions are NED metres from the fleet's geodetic origin
(``[gcs] home_*`` of the fleet file, :mod:`heliform.geodesy`); altitudes above the ground are ``-z``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fcs.envelope import Envelope
from fcs.modes import Mode, SmoothMove
from heliform.geodesy import geodetic_to_ned
from heliform.mavlink import heliform_dialect as mavlink

if TYPE_CHECKING:
    from fcs.leader import LeaderService
    from fcs.service import VehicleService

__all__ = [
    "AMSL", "RELATIVE", "GeoOrigin", "Guided", "GuidedError", "Reposition", "SpeedChange", "command_frame",
    "decode_change_speed", "decode_global_setpoint", "decode_reposition", "leader_reposition", "position_here",
    "takeoff_altitude",
]

MSG = mavlink
Result = tuple[int, str]

AMSL = "amsl"
RELATIVE = "relative"
#: The altitude reference of each global frame heliform takes.
ALTITUDE_OF_FRAME = {
    MSG.MAV_FRAME_GLOBAL: AMSL, MSG.MAV_FRAME_GLOBAL_INT: AMSL,
    MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT: RELATIVE, MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: RELATIVE,
}
#: COMMAND_INT's "not given" for x and y (the MAVLink command protocol; PX4 reads it as "current position").
INT32_MAX = 2**31 - 1
#: A takeoff or landing position given this close to where the vehicle is counts as "here", m (horizontal).
HERE_RADIUS_M = 1.0
#: Two readings of one takeoff altitude (above home, AMSL) closer than this are the same target, m.
SAME_ALTITUDE_M = 0.5
REPOSITION_FLAGS = MSG.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE | MSG.MAV_DO_REPOSITION_FLAGS_RELATIVE_YAW
#: Highest speed of a leader move, m/s (the leader's own DO_CHANGE_SPEED limit).
LEADER_SPEED_MAX_MPS = 20.0
#: Modes a reposition with CHANGE_MODE leaves for HOLD (every airborne one); without it, only HOLD takes it.
AIRBORNE = (Mode.TAKEOFF, Mode.HOLD, Mode.FORMATION, Mode.LAND, Mode.RTL, Mode.MISSION)


class GuidedError(ValueError):
    """A guided command or setpoint that is refused; ``str()`` is the reason."""


@dataclass(frozen=True)
class GeoOrigin:
    """The geodetic origin of a vehicle's NED frame and its home.

    Attributes
    ----------
    lat_deg, lon_deg : float
        WGS84 position of NED (0, 0, 0), deg.
    alt_m : float
        AMSL altitude of NED z = 0 (the ground), m.
    home_ned : (3,) float
        Home, m, NED (where the vehicle last armed).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    home_ned: tuple[float, float, float]

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float, altitude: str) -> np.ndarray:
        """NED m of a WGS84 point; ``altitude`` is :data:`AMSL` or :data:`RELATIVE` (to home). NaN stays NaN."""
        north, east, _ = geodetic_to_ned(lat_deg, lon_deg, 0.0, self.lat_deg, self.lon_deg, 0.0)
        down = self.alt_m - alt_m if altitude == AMSL else self.home_ned[2] - alt_m
        return np.array([north, east, down], dtype=float)


def command_frame(msg) -> int | None:
    """The MAV_FRAME of a COMMAND_INT, None for a COMMAND_LONG (or no message)."""
    if msg is None or msg.get_type() != "COMMAND_INT":
        return None
    return int(msg.frame)


def _altitude_reference(frame: int | None, long_default: str) -> str:
    if frame is None:
        return long_default
    if frame not in ALTITUDE_OF_FRAME:
        raise GuidedError(f"frame {frame} not supported: use GLOBAL(_INT) or GLOBAL_RELATIVE_ALT(_INT)")
    return ALTITUDE_OF_FRAME[frame]


def _lat_lon(p5: float, p6: float, frame: int | None) -> tuple[float, float]:
    """Degrees of params 5-6 (COMMAND_INT: int degrees * 1e7, ``INT32_MAX`` = NaN); both NaN or both finite."""
    if frame is not None:
        p5 = math.nan if p5 == INT32_MAX else p5 / 1e7
        p6 = math.nan if p6 == INT32_MAX else p6 / 1e7
    if math.isnan(p5) != math.isnan(p6):
        raise GuidedError("latitude and longitude must both be given or both be NaN")
    if not math.isnan(p5) and not (abs(p5) <= 90.0 and abs(p6) <= 180.0):
        raise GuidedError(f"latitude {p5} / longitude {p6} outside +-90 / +-180 deg")
    return p5, p6


@dataclass(frozen=True)
class Reposition:
    """A decoded MAV_CMD_DO_REPOSITION.

    Attributes
    ----------
    speed_mps : float or None
        Peak speed of this move, m/s; None: the current guided speed.
    change_mode : bool
        ``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE``: switch to HOLD.
    yaw_rad : float or None
        Heading, rad (PX4 reads param 4 in radians, MAVSDK sends radians); None: keep.
    relative_yaw : bool
        ``MAV_DO_REPOSITION_FLAGS_RELATIVE_YAW``: ``yaw_rad`` is relative to the current heading.
    lat_deg, lon_deg, alt_m : float
        Target; NaN: unchanged.
    altitude : str
        :data:`AMSL` or :data:`RELATIVE` (to home).
    """

    speed_mps: float | None
    change_mode: bool
    yaw_rad: float | None
    relative_yaw: bool
    lat_deg: float
    lon_deg: float
    alt_m: float
    altitude: str

    @property
    def pause(self) -> bool:
        """QGroundControl's pause: nothing to change, hold where the vehicle is."""
        return math.isnan(self.lat_deg) and math.isnan(self.alt_m) and self.yaw_rad is None


def decode_reposition(params: list[float], frame: int | None) -> Reposition:
    """The DO_REPOSITION of ``params`` (7 values; COMMAND_INT x/y as sent) with ``frame`` (None: COMMAND_LONG)."""
    altitude = _altitude_reference(frame, AMSL)
    speed, flags, _, yaw, p5, p6, alt = params
    if math.isinf(speed) or math.isinf(yaw) or math.isinf(alt):
        raise GuidedError("speed, yaw and altitude must be finite or NaN")
    flags = 0.0 if math.isnan(flags) else flags
    if not math.isfinite(flags) or flags != int(flags) or int(flags) & ~REPOSITION_FLAGS or flags < 0:
        raise GuidedError(f"flags {flags:g} not in MAV_DO_REPOSITION_FLAGS")
    lat, lon = _lat_lon(p5, p6, frame)
    return Reposition(speed_mps=float(speed) if speed > 0.0 else None,
                      change_mode=bool(int(flags) & MSG.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE),
                      yaw_rad=None if math.isnan(yaw) else float(yaw),
                      relative_yaw=bool(int(flags) & MSG.MAV_DO_REPOSITION_FLAGS_RELATIVE_YAW),
                      lat_deg=lat, lon_deg=lon, alt_m=float(alt), altitude=altitude)


def reposition_target(rep: Reposition, unchanged_ned: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """The NED target (m) of ``rep``: its NaN coordinates are those of ``unchanged_ned``."""
    target = origin.to_ned(rep.lat_deg, rep.lon_deg, rep.alt_m, rep.altitude)
    keep = np.isnan(target)
    target[keep] = np.asarray(unchanged_ned, dtype=float)[keep]
    return target


@dataclass(frozen=True)
class SpeedChange:
    """A decoded MAV_CMD_DO_CHANGE_SPEED: ``speed_mps`` None and ``default`` False mean no change."""

    speed_mps: float | None
    default: bool = False


def decode_change_speed(params: list[float], limit_mps: float) -> SpeedChange:
    """The DO_CHANGE_SPEED of ``params``; refused above ``limit_mps`` (m/s) and for a throttle to set."""
    kind, speed, throttle = params[0], params[1], params[2]
    if math.isnan(kind) or kind not in (MSG.SPEED_TYPE_AIRSPEED, MSG.SPEED_TYPE_GROUNDSPEED):
        raise GuidedError(f"speed type {kind:g} not supported: 0 (air) or 1 (ground), the horizontal speed")
    if not (math.isnan(throttle) or throttle in (-1.0, -2.0)):
        raise GuidedError(f"throttle {throttle:g} not flown: a helicopter in position control sets its own")
    if math.isnan(speed) or speed == -1.0:
        return SpeedChange(None)
    if speed == -2.0:
        return SpeedChange(None, default=True)
    if not math.isfinite(speed) or speed <= 0.0:
        raise GuidedError(f"speed {speed:g} m/s must be positive (or -1 no change, -2 default)")
    if speed > limit_mps:
        raise GuidedError(f"speed {speed:g} m/s above MPC_XY_VEL_MAX {limit_mps:g} m/s")
    return SpeedChange(float(speed))


def decode_global_setpoint(frame: int, type_mask: int, lat_int: int, lon_int: int, alt_m: float,
                           origin: GeoOrigin) -> np.ndarray:
    """NED target (m) of a SET_POSITION_TARGET_GLOBAL_INT: lat/lon degrees * 1e7, altitude per ``frame``."""
    altitude = _altitude_reference(frame, AMSL)
    if type_mask & 0b111:
        raise GuidedError("only positions (latitude, longitude and altitude all set in type_mask)")
    lat, lon = _lat_lon(float(lat_int), float(lon_int), frame)
    if math.isnan(lat) or not math.isfinite(alt_m):
        raise GuidedError("position not finite")
    return origin.to_ned(lat, lon, float(alt_m), altitude)


def takeoff_altitude(p7: float, frame: int | None, origin: GeoOrigin, envelope: Envelope,
                     default_m: float) -> float:
    """Takeoff altitude above the ground (m, ``-z`` NED) of NAV_TAKEOFF's param 7.

    NaN and 0 are ``default_m`` above home. COMMAND_INT: the frame says (AMSL or above home). COMMAND_LONG has no
    frame (the MAVLink spec prefers COMMAND_INT for this reason): param 7 is the height above home (heliform's ground
    station, MAVSDK and MAVProxy send that), unless only its AMSL reading lies inside ``GF_ALT_MIN``..``GF_ALT_MAX``
    (QGroundControl's PX4 plugin sends home AMSL + the height); a value both readings allow, when they differ, is
    refused as ambiguous. A value neither allows is read above home, and the envelope check names the limit.
    """
    if math.isinf(p7):
        raise GuidedError(f"takeoff refused: altitude {p7} is not a number of metres")
    home_alt = -origin.home_ned[2]
    if math.isnan(p7) or p7 == 0.0:
        return home_alt + default_m
    reference = _altitude_reference(frame, RELATIVE)
    above_home, above_sea = home_alt + p7, p7 - origin.alt_m
    if frame is not None:
        return above_sea if reference == AMSL else above_home

    def inside(alt: float) -> bool:
        return envelope.alt_min_m <= alt <= envelope.alt_max_m

    if inside(above_home) and inside(above_sea) and abs(above_home - above_sea) > SAME_ALTITUDE_M:
        raise GuidedError(f"takeoff refused: altitude {p7:g} m is ambiguous ({above_home:g} m above home or "
                          f"{above_sea:g} m as AMSL): send COMMAND_INT with a frame")
    return above_sea if inside(above_sea) and not inside(above_home) else above_home


def position_here(p5: float, p6: float, frame: int | None, here_ned: np.ndarray, origin: GeoOrigin,
                  what: str) -> None:
    """Refuse a takeoff/land position (params 5-6) that is not here; NaN, and 0 0 in a COMMAND_LONG, are here."""
    if frame is None and p5 == 0.0 and p6 == 0.0:
        return  # what a ground station fills unused params with
    lat, lon = _lat_lon(p5, p6, frame)
    if math.isnan(lat):
        return
    there = origin.to_ned(lat, lon, 0.0, AMSL)
    off = math.hypot(there[0] - here_ned[0], there[1] - here_ned[1])
    if off > HERE_RADIUS_M:
        raise GuidedError(f"{what} refused: position {off:.1f} m away; {what} here, or DO_REPOSITION there first")


def yaw_param_rad(p4: float, current_rad: float, what: str) -> float:
    """Heading (rad) of a takeoff/land param 4 in degrees (the spec's unit); NaN keeps ``current_rad``."""
    if math.isnan(p4):
        return current_rad
    if math.isinf(p4):
        raise GuidedError(f"{what} refused: yaw {p4} is not an angle")
    return _wrap(math.radians(p4))


def _prefixed(error: GuidedError, what: str) -> GuidedError:
    text = str(error)
    return error if text.startswith(f"{what} refused") else GuidedError(f"{what} refused: {text}")


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class Guided:
    """The guided commands of one follower, and its guided speed.

    Parameters
    ----------
    vehicle : VehicleService
        The follower flown (modes, state, parameters, envelope via its commander).
    """

    def __init__(self, vehicle: VehicleService) -> None:
        self.vehicle = vehicle
        self._speed_mps: float | None = None  # DO_CHANGE_SPEED's; None: MPC_XY_CRUISE

    @property
    def speed_mps(self) -> float:
        """Peak speed of the next DO_REPOSITION move, m/s."""
        return self._speed_mps if self._speed_mps is not None else self.vehicle.params.service("guided_speed_mps")

    def origin(self) -> GeoOrigin:
        """The vehicle's NED origin and home, now."""
        v = self.vehicle
        f = v.fleet
        home = v.home_ned if v.home_ned is not None else np.zeros(3)
        return GeoOrigin(f.home_lat_deg, f.home_lon_deg, f.home_alt_m, tuple(float(c) for c in home))

    def _envelope(self) -> Envelope:
        return Envelope.from_params(self.vehicle.params.service)

    # -- commands --------------------------------------------------------------------------
    def reposition(self, params: list[float], t: float) -> Result:
        """MAV_CMD_DO_REPOSITION: hold at the target (reached smoothly), or pause (all NaN: hold here)."""
        v = self.vehicle
        try:
            rep = decode_reposition(params, command_frame(v.command_origin[0]))
        except GuidedError as why:
            return MSG.MAV_RESULT_DENIED, f"reposition refused: {why}"
        mode = v.modes.mode
        if mode not in AIRBORNE:
            return MSG.MAV_RESULT_DENIED, "reposition refused: not flying (take off first)"
        if mode != Mode.HOLD and not rep.change_mode:
            return MSG.MAV_RESULT_DENIED, (f"reposition refused in {mode.name}: without "
                                           "MAV_DO_REPOSITION_FLAGS_CHANGE_MODE only HOLD takes it")
        speed = rep.speed_mps if rep.speed_mps is not None else self.speed_mps
        limit = v.params.service("guided_speed_max_mps")
        if speed > limit:
            return MSG.MAV_RESULT_DENIED, f"reposition refused: speed {speed:g} m/s above MPC_XY_VEL_MAX {limit:g} m/s"
        here = np.asarray(v.x[0:3], dtype=float).copy()
        # unchanged coordinates: those of the hold target when holding (QGC's change altitude), else here
        unchanged = v.modes.move.end if mode == Mode.HOLD and v.modes.move is not None else here
        target = here if rep.pause else reposition_target(rep, unchanged, self.origin())
        outside = self._envelope().refusal(target)
        if outside is not None:
            return MSG.MAV_RESULT_DENIED, f"reposition refused: {outside}"
        v.modes.hold(t, here, target, speed)
        v.setpoint = target
        heading = float(v.x[8])
        if rep.yaw_rad is not None:
            heading = _wrap(heading + rep.yaw_rad if rep.relative_yaw else rep.yaw_rad)
        v.heading_hold = heading
        return MSG.MAV_RESULT_ACCEPTED, ""

    def change_speed(self, params: list[float], t: float) -> Result:
        """MAV_CMD_DO_CHANGE_SPEED: the speed of later repositions, and of the one in progress."""
        v = self.vehicle
        try:
            change = decode_change_speed(params, v.params.service("guided_speed_max_mps"))
        except GuidedError as why:
            return MSG.MAV_RESULT_DENIED, f"change speed refused: {why}"
        if change.speed_mps is None and not change.default:
            return MSG.MAV_RESULT_ACCEPTED, ""
        self._speed_mps = change.speed_mps
        move = v.modes.move
        if v.modes.mode == Mode.HOLD and move is not None and not move.done(t):
            v.modes.hold(t, v.x[0:3], move.end, self.speed_mps)  # the rest of the way at the new speed
        return MSG.MAV_RESULT_ACCEPTED, ""

    def check_takeoff(self, params: list[float]) -> tuple[float, float]:
        """NAV_TAKEOFF's (altitude above the ground m, heading rad); raises :class:`GuidedError`."""
        v = self.vehicle
        frame = command_frame(v.command_origin[0])
        origin = self.origin()
        try:
            position_here(params[4], params[5], frame, v.x[0:3], origin, "takeoff")
            heading = yaw_param_rad(params[3], float(v.x[8]), "takeoff")
            altitude = takeoff_altitude(params[6], frame, origin, self._envelope(), v.params.service("takeoff_alt_m"))
        except GuidedError as why:
            raise _prefixed(why, "takeoff") from None
        return altitude, heading

    def check_land(self, params: list[float]) -> float:
        """NAV_LAND's heading (rad), after refusing a landing position other than here; raises :class:`GuidedError`."""
        v = self.vehicle
        try:
            position_here(params[4], params[5], command_frame(v.command_origin[0]), v.x[0:3], self.origin(), "land")
            return yaw_param_rad(params[3], float(v.x[8]), "land")
        except GuidedError as why:
            raise _prefixed(why, "land") from None

    # -- setpoints -------------------------------------------------------------------------
    def on_global_setpoint(self, msg, address) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: as the LOCAL_NED setpoint; echoed as POSITION_TARGET_GLOBAL_INT."""
        v = self.vehicle
        if msg.target_system not in (0, v.system_id):
            return
        try:
            target = decode_global_setpoint(msg.coordinate_frame, msg.type_mask, msg.lat_int, msg.lon_int,
                                            msg.alt, self.origin())
        except GuidedError as why:
            v.statustext(f"setpoint refused: {why}", MSG.MAV_SEVERITY_WARNING)
            return
        if v.commander.fly_setpoint(target, msg, address):  # the LOCAL_NED setpoint's checks and hold
            v.gcs.send(MSG.MAVLink_position_target_global_int_message(
                v.clock_us // 1000, msg.coordinate_frame, msg.type_mask, msg.lat_int, msg.lon_int, msg.alt,
                0, 0, 0, 0, 0, 0, 0, 0))


def leader_reposition(leader: LeaderService, params: list[float], t: float) -> Result:
    """MAV_CMD_DO_REPOSITION on the virtual leader: its reference moves to the target as for a LOCAL_NED setpoint,
    and the formation with it; all NaN: it stops where it is. Its home is the NED origin; its heading stays."""
    try:
        rep = decode_reposition(params, command_frame(leader.command_origin[0]))
    except GuidedError as why:
        return MSG.MAV_RESULT_DENIED, f"leader reposition refused: {why}"
    if rep.yaw_rad is not None:
        return MSG.MAV_RESULT_DENIED, "leader reposition refused: the leader's heading is its path's (send NaN yaw)"
    f = leader.fleet
    now = leader.reference(t)[0:3].copy()
    target = now if rep.pause else reposition_target(rep, now, GeoOrigin(
        f.home_lat_deg, f.home_lon_deg, f.home_alt_m, (0.0, 0.0, 0.0)))
    outside = leader.envelope.refusal(target)
    if outside is not None:
        return MSG.MAV_RESULT_DENIED, f"leader reposition refused: {outside}"
    speed = rep.speed_mps if rep.speed_mps is not None else leader.move_speed_mps
    if speed > LEADER_SPEED_MAX_MPS:
        return MSG.MAV_RESULT_DENIED, f"leader reposition refused: speed {speed:g} m/s not in (0, 20]"
    leader.move = SmoothMove(now, target, t, speed)
    leader.statustext(f"leader: moving to {target.round(2).tolist()}")
    return MSG.MAV_RESULT_ACCEPTED, ""
