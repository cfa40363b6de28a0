"""A follower's home as the ground sees it: HOME_POSITION (242) on change and on request, MAV_CMD_DO_SET_HOME (179).

The home itself is :attr:`fcs.service.VehicleService.home_ned` (NED, m): the first position the plant
reports, then where the vehicle last armed (PX4's rule), or what ``MAV_CMD_DO_SET_HOME`` set. This
module tells the ground when it changes (one HOME_POSITION to every stream address, the loop pass
after the change), answers a request for it (``MAV_CMD_REQUEST_MESSAGE`` 242,
``MAV_CMD_GET_HOME_POSITION`` 410: :mod:`fcs.node`), and takes ``MAV_CMD_DO_SET_HOME``:

- param1 = 1: home = the current position and heading;
- otherwise param5-7 = latitude, longitude (deg; COMMAND_INT: degE7) and altitude (m AMSL; in
  COMMAND_INT's GLOBAL_RELATIVE_ALT frames, m above the current home), param4 = heading (deg; NaN:
  the current heading).

A home that is not finite, beyond ``GF_MAX_HOR_DIST`` or above ``GF_ALT_MAX`` (:mod:`fcs.envelope`),
or more than :data:`BELOW_GROUND_M` below the ground (RTL would descend into it) is refused (DENIED)
with the reason; before the first state from the plant, TEMPORARILY_REJECTED.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from fcs.envelope import Envelope
from fcs.state_messages import home_position
from heliform.geodesy import geodetic_to_ned
from heliform.mavlink import heliform_dialect as mavlink

if TYPE_CHECKING:
    from fcs.service import VehicleService

__all__ = ["BELOW_GROUND_M", "Home", "home_refusal", "home_target"]

MSG = mavlink
#: A home may lie this far below the flat ground (m): the rounding of an AMSL altitude in mm, with margin.
BELOW_GROUND_M = 0.5
_GLOBAL_FRAMES = {MSG.MAV_FRAME_GLOBAL, MSG.MAV_FRAME_GLOBAL_INT}
_RELATIVE_FRAMES = {MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT, MSG.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}

Result = tuple[int, str]


class Home:
    """The home of ``vehicle``: its HOME_POSITION and MAV_CMD_DO_SET_HOME."""

    def __init__(self, vehicle: VehicleService) -> None:
        self.vehicle = vehicle
        self.yaw_rad = 0.0  # heading at home (rad), taken when the home changes
        self._told: np.ndarray | None = None  # the home array last sent (identity: every change is a new array)

    @property
    def origin(self) -> tuple[float, float, float]:
        """The fleet's geodetic origin: (lat deg, lon deg, alt m AMSL) of NED (0, 0, 0)."""
        f = self.vehicle.fleet
        return f.home_lat_deg, f.home_lon_deg, f.home_alt_m

    def message(self, time_boot_ms: int | None = None):
        """HOME_POSITION now, or None before the first state from the plant."""
        v = self.vehicle
        if v.home_ned is None:
            return None
        # a change not yet told (on_tick tells it to everybody): its heading is the current one
        yaw = self.yaw_rad if v.home_ned is self._told else float(v.x[8])
        return home_position(v.clock_us, v.home_ned, yaw, self.origin)

    def on_tick(self) -> None:
        """Once per loop pass: a home that changed goes to every stream address."""
        home = self.vehicle.home_ned
        if home is not None and home is not self._told:
            self._take(home)
            self.vehicle.gcs.send(home_position(self.vehicle.clock_us, home, self.yaw_rad, self.origin))

    def _take(self, home: np.ndarray, yaw_rad: float | None = None) -> None:
        self._told = home
        self.yaw_rad = float(self.vehicle.x[8]) if yaw_rad is None else yaw_rad

    def do_set_home(self, params: list[float], t: float) -> Result:
        """MAV_CMD_DO_SET_HOME (module docstring); ``t`` (s, link clock) unused, as in every command handler."""
        v = self.vehicle
        if v.last_state_us is None:
            return MSG.MAV_RESULT_TEMPORARILY_REJECTED, "set home refused: no position from the plant yet"
        yaw = params[3]
        heading = math.radians(yaw) if math.isfinite(yaw) else float(v.x[8])
        if params[0] == 1.0:
            home = v.x[0:3].copy()
        else:
            msg, _ = v.command_origin
            frame = msg.frame if msg is not None and msg.get_type() == "COMMAND_INT" else None
            target = home_target(params, frame, self.origin, v.home_ned)
            if isinstance(target, str):
                return MSG.MAV_RESULT_DENIED, f"set home refused: {target}"
            home = target
        refusal = home_refusal(home, v.commander.envelope())
        if refusal is not None:
            return MSG.MAV_RESULT_DENIED, f"set home refused: {refusal}"
        v.home_ned = home
        self._take(home, heading)
        v.gcs.send(home_position(v.clock_us, home, heading, self.origin))
        return MSG.MAV_RESULT_ACCEPTED, ""



def home_target(params: list[float], frame: int | None, origin: tuple[float, float, float],
                home_ned: np.ndarray | None) -> np.ndarray | str:
    """The NED point (m) of MAV_CMD_DO_SET_HOME's params 5-7 around ``origin`` (lat deg, lon deg, alt m AMSL),
    or why there is none.

    ``frame`` None: a COMMAND_LONG (deg, deg, m AMSL); else COMMAND_INT's frame: GLOBAL(_INT) (degE7,
    degE7, m AMSL) or GLOBAL_RELATIVE_ALT(_INT) (degE7, degE7, m above ``home_ned``, the current home).
    """
    lat, lon, alt = params[4], params[5], params[6]
    if frame is not None:
        if frame not in _GLOBAL_FRAMES | _RELATIVE_FRAMES:
            return f"frame {frame}: need GLOBAL or GLOBAL_RELATIVE_ALT"
        lat, lon = lat * 1e-7, lon * 1e-7
        if frame in _RELATIVE_FRAMES:
            if home_ned is None:
                return "no home yet to be relative to"
            alt = origin[2] - float(home_ned[2]) + alt
    if not all(math.isfinite(c) for c in (lat, lon, alt)):
        return "latitude, longitude and altitude must be finite"
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return f"latitude {lat:g}, longitude {lon:g} out of range"
    return np.array(geodetic_to_ned(lat, lon, alt, *origin))


def home_refusal(home_ned: np.ndarray, envelope: Envelope) -> str | None:
    """Why ``home_ned`` (m, NED) cannot be a home, or None: below the ground, or outside ``envelope``
    (its floor aside: a home is on the ground)."""
    if float(home_ned[2]) > BELOW_GROUND_M:
        return f"{float(home_ned[2]):.1f} m below the ground"
    return envelope.refusal(home_ned, floor=False)
