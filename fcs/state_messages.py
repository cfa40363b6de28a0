"""The standard state messages of a vehicle, formed from its state: pure functions, no I/O.

What MAVSDK, QGroundControl and MAVProxy read to show a vehicle's state (docs/interop.md section 3):
HOME_POSITION (242), EXTENDED_SYS_STATE (245), GPS_RAW_INT (24), VFR_HUD (74), ALTITUDE (141) and
the sensor and battery fields of SYS_STATUS (1). :class:`fcs.vehicle_telemetry.VehicleTelemetry`
calls these with the follower's state; every position is NED, m, around the fleet's geodetic
origin ``origin = (lat deg, lon deg, alt m AMSL)`` (``[gcs].home_*``, flat earth:
:func:`heliform.geodesy.ned_to_geodetic`); the ground is the plane ``z = 0`` (:mod:`sitl.ground`).

Choices, each what the simulated vehicle can honestly say:

- **Sensors** (SYS_STATUS): a follower flies on the plant's true state, which stands in for its gyro,
  accelerometer, magnetometer, barometer and GNSS; all five are present and enabled, and healthy
  while the plant link is up. ``MAV_SYS_STATUS_PREARM_CHECK`` is set in all three masks and healthy
  when arming would be accepted (:meth:`fcs.modes.ModeMachine.arm`: the plant link is up).
- **Battery**: not modelled, so SYS_STATUS says "unknown" exactly as the spec writes it:
  ``voltage_battery`` UINT16_MAX, ``current_battery`` -1, ``battery_remaining`` -1; no BATTERY_STATUS
  is sent (its only "unknown" is every cell at UINT16_MAX, which MAVSDK sums to 0 V).
- **GNSS** (GPS_RAW_INT): ``fix_type`` and satellites of the sensor profile the position comes from
  (:mod:`heliform.sensor_profiles`); ``h_acc``, ``v_acc``, ``vel_acc`` its 1-sigma noise (white and
  Gauss-Markov parts together), never finer than the message's own resolution (1e-7 deg is 11 mm,
  altitude 1 mm, speed 1 cm/s); ``eph``/``epv`` (dilutions of precision) unknown, UINT16_MAX: a
  simulated fix has no satellite geometry. The flat earth has no geoid: ``alt_ellipsoid`` = ``alt``.
- **Landed state** (EXTENDED_SYS_STATE, :func:`landed_state`): from the mode and the altitude;
  ``vtol_state`` MAV_VTOL_STATE_UNDEFINED, what PX4 sends for a vehicle that is not a VTOL.
- **Airspeed** (VFR_HUD): there is no air-data sensor and no wind estimate, so airspeed is the
  ground speed (still air).
"""

from __future__ import annotations

import math

import numpy as np

from fcs.modes import GROUND_ALT_M
from heliform.geodesy import EARTH_RADIUS_M, ned_to_geodetic
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from heliform.sensor_profiles import GnssProfile

__all__ = [
    "AIRBORNE_M",
    "BATTERY_UNKNOWN",
    "SENSORS",
    "altitude",
    "extended_sys_state",
    "gps_raw_int",
    "home_position",
    "landed_state",
    "sensor_masks",
    "vfr_hud",
]

MSG = mavlink
UINT16_MAX = 65535

#: The SYS_STATUS sensors the plant's true state stands in for.
SENSORS = (MSG.MAV_SYS_STATUS_SENSOR_3D_GYRO | MSG.MAV_SYS_STATUS_SENSOR_3D_ACCEL | MSG.MAV_SYS_STATUS_SENSOR_3D_MAG
           | MSG.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | MSG.MAV_SYS_STATUS_SENSOR_GPS)
#: SYS_STATUS (voltage_battery mV, current_battery cA, battery_remaining %): the spec's "unknown".
BATTERY_UNKNOWN = (UINT16_MAX, -1, -1)
#: Above this altitude (m above the ground) a vehicle that is not flying a mode is still in the air
#: (a forced disarm in flight): the height at which a disarm counts as airborne (fcs.commander).
AIRBORNE_M = 0.2
#: The finest position a GPS_RAW_INT can carry: 1e-7 deg of latitude, m.
LAT_STEP_M = math.radians(1e-7) * EARTH_RADIUS_M


def sensor_masks(plant_up: bool, armable: bool = True) -> tuple[int, int, int]:
    """(present, enabled, health) of SYS_STATUS: :data:`SENSORS` and PREARM_CHECK, healthy while the plant
    link is up; PREARM_CHECK only while arming would also pass its other checks (``armable``: the real-time
    check of :mod:`fcs.realtime_check`)."""
    bits = SENSORS | MSG.MAV_SYS_STATUS_PREARM_CHECK
    if not plant_up:
        return bits, bits, 0
    return bits, bits, bits if armable else bits & ~MSG.MAV_SYS_STATUS_PREARM_CHECK


def landed_state(mode: Mode, altitude_m: float, rtl_phase: str | None = None) -> int:
    """MAV_LANDED_STATE of a vehicle in ``mode`` at ``altitude_m`` (m above the ground).

    On the ground (STANDBY, ARMED) ON_GROUND, or IN_AIR above :data:`AIRBORNE_M` (disarmed in the air);
    TAKEOFF TAKEOFF; LAND, and RTL in its ``"descend"`` phase over home (``rtl_phase``,
    :attr:`fcs.modes.ModeMachine.rtl_phase`), LANDING until below :data:`fcs.modes.GROUND_ALT_M` (the
    height the disarm rule uses), then ON_GROUND (the second before the disarm), as PX4 reports its LAND
    setpoint and then its land detector; every other mode and RTL phase IN_AIR.
    """
    if mode in (Mode.STANDBY, Mode.ARMED):
        return MSG.MAV_LANDED_STATE_IN_AIR if altitude_m > AIRBORNE_M else MSG.MAV_LANDED_STATE_ON_GROUND
    if mode == Mode.TAKEOFF:
        return MSG.MAV_LANDED_STATE_TAKEOFF
    if mode == Mode.LAND or (mode == Mode.RTL and rtl_phase == "descend"):
        return MSG.MAV_LANDED_STATE_ON_GROUND if altitude_m < GROUND_ALT_M else MSG.MAV_LANDED_STATE_LANDING
    return MSG.MAV_LANDED_STATE_IN_AIR


def extended_sys_state(landed: int):
    """EXTENDED_SYS_STATE: not a VTOL (UNDEFINED, as PX4 sends for one), ``landed`` (MAV_LANDED_STATE)."""
    return MSG.MAVLink_extended_sys_state_message(MSG.MAV_VTOL_STATE_UNDEFINED, landed)


def home_position(time_usec: int, home_ned: np.ndarray, yaw_rad: float, origin: tuple[float, float, float]):
    """HOME_POSITION of ``home_ned`` (3,) m NED with heading ``yaw_rad`` (rad): lat/lon/alt from ``origin``,
    x/y/z the local position, ``q`` the heading (level ground), no approach vector (0, as PX4 sends)."""
    lat, lon, alt = ned_to_geodetic(home_ned, *origin)
    half = 0.5 * yaw_rad
    q = [math.cos(half), 0.0, 0.0, math.sin(half)]
    return MSG.MAVLink_home_position_message(
        round(lat * 1e7), round(lon * 1e7), round(alt * 1000), *(float(c) for c in home_ned), q, 0.0, 0.0, 0.0,
        time_usec)


def gps_raw_int(time_usec: int, p_ned: np.ndarray, v_ned: np.ndarray, origin: tuple[float, float, float],
                gnss: GnssProfile):
    """GPS_RAW_INT of a fix at ``p_ned`` (m) moving at ``v_ned`` (m/s, NED), as receiver ``gnss`` reports it."""
    lat, lon, alt = ned_to_geodetic(p_ned, *origin)
    speed = math.hypot(float(v_ned[0]), float(v_ned[1]))
    cog = round(math.degrees(math.atan2(v_ned[1], v_ned[0])) % 360.0 * 100) % 36000 if speed > 0.05 else UINT16_MAX
    h_acc = max(math.hypot(gnss.horizontal_sigma, gnss.horizontal_markov_sigma), LAT_STEP_M)
    v_acc = max(math.hypot(gnss.vertical_sigma, gnss.vertical_markov_sigma), 1e-3)
    vel_acc = max(gnss.velocity_sigma, 0.01)
    alt_mm = round(alt * 1000)
    return MSG.MAVLink_gps_raw_int_message(
        time_usec, gnss.fix_type, round(lat * 1e7), round(lon * 1e7), alt_mm, UINT16_MAX, UINT16_MAX,
        round(speed * 100), cog, gnss.satellites, alt_mm, round(h_acc * 1000), round(v_acc * 1000),
        round(vel_acc * 1000), 0, 0)


def vfr_hud(p_ned: np.ndarray, v_ned: np.ndarray, heading_rad: float, throttle: float, origin_alt_m: float):
    """VFR_HUD: speeds (m/s; airspeed = ground speed, still air), heading (deg), ``throttle`` (main-rotor
    thrust as a fraction of its maximum) in %, altitude AMSL (m) and climb rate (m/s, up)."""
    speed = math.hypot(float(v_ned[0]), float(v_ned[1]))
    heading = round(math.degrees(heading_rad)) % 360
    percent = round(100.0 * min(max(throttle, 0.0), 1.0)) if math.isfinite(throttle) else 0
    return MSG.MAVLink_vfr_hud_message(speed, speed, heading, percent, origin_alt_m - float(p_ned[2]),
                                       0.0 - float(v_ned[2]))


def altitude(time_usec: int, p_ned: np.ndarray, home_ned: np.ndarray | None, origin_alt_m: float):
    """ALTITUDE (m): AMSL (also the monotonic altitude: the true altitude never jumps), local (above the NED
    origin), relative to home (NaN before a home is known), above the terrain and bottom clearance (both the
    height over the flat ground)."""
    above_ground = 0.0 - float(p_ned[2])  # (0.0 - z: no -0.0 on the ground)
    amsl = origin_alt_m + above_ground
    relative = math.nan if home_ned is None else float(home_ned[2]) - float(p_ned[2])
    return MSG.MAVLink_altitude_message(time_usec, amsl, amsl, above_ground, relative, above_ground, above_ground)
