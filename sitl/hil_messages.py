"""The world's messages to the controller on a HIL link: ``HIL_SENSOR``, ``HIL_GPS``, ``HIL_STATE_QUATERNION``.

Stamped with ``time_usec`` = simulated time (us). Frames: positions and velocities NED, attitude
the body (FRD) -> NED quaternion ``(w, x, y, z)``, rates and sensors body FRD. Packed with the
generated class's own ``struct`` layout and CRC extra (:func:`heliform.link.frames.encode_frame`:
about 3 us instead of pymavlink's 25 us, byte-identical, tests compare). ``ODOMETRY`` is
:func:`heliform.hil.encode_odometry` (the controller's end decodes it too).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from heliform.kinematics import euler_to_quaternion, rotation
from heliform.link.frames import encode_frame

__all__ = [
    "MAG_NED_GAUSS",
    "MSG_HIL_GPS",
    "MSG_HIL_SENSOR",
    "MSG_HIL_STATE_QUATERNION",
    "Home",
    "encode_hil_gps",
    "encode_hil_gps_fix",
    "encode_hil_sensor",
    "encode_hil_sensor_reading",
    "encode_hil_state_quaternion",
    "isa_pressure_hpa",
    "ned_to_geodetic",
    "specific_force_body",
]

#: The fixed earth magnetic field, gauss, NED (about that of the default home, Zurich).
MAG_NED_GAUSS = (0.21523, 0.00771, 0.42741)
#: Sphere radius of the flat-earth conversion, m (WGS-84 equatorial radius).
EARTH_RADIUS_M = 6378137.0
#: HIL_SENSOR fields_updated: accel 0x7, gyro 0x38, mag 0x1C0, abs pressure 0x200,
#: pressure altitude 0x800, temperature 0x1000.
HIL_SENSOR_FIELDS = 0x7 | 0x38 | 0x1C0 | 0x200 | 0x800 | 0x1000

MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
_SENSOR = mavlink.MAVLink_hil_sensor_message
_GPS = mavlink.MAVLink_hil_gps_message
_STATE = mavlink.MAVLink_hil_state_quaternion_message


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the NED frame (the fleet's ``[gcs]`` home fields).

    Attributes
    ----------
    lat_deg, lon_deg : float
        WGS-84 latitude and longitude of ``p_ned = 0``, degrees.
    alt_m : float
        Altitude above mean sea level of ``p_ned = 0``, m (``z_ned = 0`` is the ground).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0



def _int(value: float, lo: int, hi: int) -> int:
    """Round and clamp to an integer field; a non-finite value becomes 0."""
    if not math.isfinite(value):
        return 0
    return int(min(hi, max(lo, round(value))))


def specific_force_body(x: Sequence[float], a_ned: Sequence[float], g: float, out33: np.ndarray
                        ) -> tuple[float, float, float]:
    """What an accelerometer reads: ``R^T (a_ned - g e3)``, m/s^2, body FRD.

    Parameters
    ----------
    x : (12,) float
        State; the attitude ``x[6:9]`` is used.
    a_ned : (3,) float
        True acceleration, m/s^2, NED (zero for a vehicle resting on the ground).
    g : float
        Gravity, m/s^2.
    out33 : (3, 3) float
        Scratch, written with R (body -> NED).
    """
    rotation(x[6], x[7], x[8], out33)
    R = out33.tolist()
    ax, ay, az = a_ned[0], a_ned[1], a_ned[2] - g
    return (
        R[0][0] * ax + R[1][0] * ay + R[2][0] * az,
        R[0][1] * ax + R[1][1] * ay + R[2][1] * az,
        R[0][2] * ax + R[1][2] * ay + R[2][2] * az,
    )


def isa_pressure_hpa(altitude_m: float) -> float:
    """Static pressure of the ISA troposphere at an altitude above mean sea level, hPa."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_m) ** 5.25588


def ned_to_geodetic(north_m: float, east_m: float, down_m: float, home: Home) -> tuple[float, float, float]:
    """Flat-earth conversion of a NED position to ``(lat deg, lon deg, alt m MSL)`` around ``home``."""
    lat = home.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_m - down_m


def encode_hil_sensor(mav: mavlink.MAVLink, t_us: int, x: Sequence[float], a_ned: Sequence[float],
                      home: Home, g: float, scratch33: np.ndarray) -> bytes:
    """``HIL_SENSOR``: accelerometer (specific force), gyro, magnetometer, barometer; body FRD.

    Parameters
    ----------
    a_ned : (3,) float
        True acceleration, m/s^2, NED.
    home : Home
        ``home.alt_m - z`` is the pressure altitude, m.
    g : float
        Gravity, m/s^2.
    scratch33 : (3, 3) float
        Scratch for the rotation.
    """
    f = specific_force_body(x, a_ned, g, scratch33)
    R = scratch33.tolist()
    mn, me, md = MAG_NED_GAUSS
    mag = [R[0][k] * mn + R[1][k] * me + R[2][k] * md for k in range(3)]
    h = home.alt_m - x[2]
    payload = _SENSOR.unpacker.pack(
        t_us, f[0], f[1], f[2], x[9], x[10], x[11], mag[0], mag[1], mag[2],
        isa_pressure_hpa(h), 0.0, h, 15.0 - 0.0065 * h, HIL_SENSOR_FIELDS, 0,
    )
    return encode_frame(mav, _SENSOR.id, _SENSOR.crc_extra, payload)


def encode_hil_gps(mav: mavlink.MAVLink, t_us: int, x: Sequence[float], home: Home) -> bytes:
    """``HIL_GPS``: 3D fix, lat/lon 1e-7 deg, alt mm MSL, NED velocity cm/s (flat earth)."""
    lat, lon, alt = ned_to_geodetic(x[0], x[1], x[2], home)
    vn, ve, vd = 100.0 * x[3], 100.0 * x[4], 100.0 * x[5]
    cog = math.degrees(math.atan2(ve, vn)) % 360.0 if math.isfinite(vn + ve) else 0.0
    # wire order: time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type, satellites, id, yaw
    payload = _GPS.unpacker.pack(
        t_us, _int(lat * 1e7, -(2**31), 2**31 - 1), _int(lon * 1e7, -(2**31), 2**31 - 1),
        _int(alt * 1000.0, -(2**31), 2**31 - 1), 100, 100, _int(math.hypot(vn, ve), 0, 65534),
        _int(vn, -32768, 32767), _int(ve, -32768, 32767), _int(vd, -32768, 32767),
        _int(100.0 * cog, 0, 35999), 3, 10, 0, 0,
    )
    return encode_frame(mav, _GPS.id, _GPS.crc_extra, payload)


def encode_hil_state_quaternion(mav: mavlink.MAVLink, t_us: int, x: Sequence[float], a_ned: Sequence[float],
                                home: Home, g: float, scratch33: np.ndarray) -> bytes:
    """``HIL_STATE_QUATERNION``: PX4-style ground truth (attitude, rates, lat/lon/alt, cm/s, mG)."""
    q = euler_to_quaternion(x[6], x[7], x[8])
    lat, lon, alt = ned_to_geodetic(x[0], x[1], x[2], home)
    f = specific_force_body(x, a_ned, g, scratch33)
    speed = 100.0 * math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
    mg = 1000.0 / g
    payload = _STATE.unpacker.pack(
        t_us, *q, x[9], x[10], x[11],
        _int(lat * 1e7, -(2**31), 2**31 - 1), _int(lon * 1e7, -(2**31), 2**31 - 1),
        _int(alt * 1000.0, -(2**31), 2**31 - 1),
        _int(100.0 * x[3], -32768, 32767), _int(100.0 * x[4], -32768, 32767), _int(100.0 * x[5], -32768, 32767),
        _int(speed, 0, 65535), _int(speed, 0, 65535),
        _int(f[0] * mg, -32768, 32767), _int(f[1] * mg, -32768, 32767), _int(f[2] * mg, -32768, 32767),
    )
    return encode_frame(mav, _STATE.id, _STATE.crc_extra, payload)



#: HIL_SENSOR fields_updated of the modelled sensors: accel and gyro every sample, mag and baro on their periods.
HIL_SENSOR_IMU_FIELDS = 0x7 | 0x38
HIL_SENSOR_MAG_FIELDS = 0x1C0
HIL_SENSOR_BARO_FIELDS = 0x200 | 0x800 | 0x1000
#: HIL_GPS eph/epv "unknown" (UINT16_MAX).
_UNKNOWN_DOP = 65535


def encode_hil_sensor_reading(mav: mavlink.MAVLink, t_us: int, accel: Sequence[float], gyro: Sequence[float],
                              mag: Sequence[float] | None, baro_m: float | None, home: Home) -> bytes:
    """``HIL_SENSOR`` of modelled sensors (:class:`sitl.sensors.SensorReading`), as PX4's HIL takes it.

    Parameters
    ----------
    t_us : int
        ``time_usec``: the sample time on the sensors' clock, us.
    accel, gyro : (3,) float
        Specific force m/s^2 and rate rad/s, body FRD (fields_updated bits 0-5).
    mag : (3,) float or None
        Field, gauss, FRD (bits 6-8), or None when the magnetometer took no sample.
    baro_m : float or None
        Barometric altitude above home, m: sent as ``pressure_alt = home.alt_m + baro_m`` (m MSL),
        ``abs_pressure`` its ISA pressure (hPa) and a standard-atmosphere temperature (bits 9, 11,
        12); None when the baro took no sample.
    """
    fields = HIL_SENSOR_IMU_FIELDS
    mx = my = mz = 0.0
    if mag is not None:
        mx, my, mz = float(mag[0]), float(mag[1]), float(mag[2])
        fields |= HIL_SENSOR_MAG_FIELDS
    pressure = alt = temperature = 0.0
    if baro_m is not None:
        alt = home.alt_m + float(baro_m)
        pressure, temperature = isa_pressure_hpa(alt), 15.0 - 0.0065 * alt
        fields |= HIL_SENSOR_BARO_FIELDS
    payload = _SENSOR.unpacker.pack(
        t_us, float(accel[0]), float(accel[1]), float(accel[2]), float(gyro[0]), float(gyro[1]), float(gyro[2]),
        mx, my, mz, pressure, 0.0, alt, temperature, fields, 0,
    )
    return encode_frame(mav, _SENSOR.id, _SENSOR.crc_extra, payload)


def encode_hil_gps_fix(mav: mavlink.MAVLink, t_us: int, p_ned: Sequence[float], v_ned: Sequence[float],
                       eph_m: float, epv_m: float, fix_type: int, satellites: int, home: Home) -> bytes:
    """``HIL_GPS`` of a modelled fix (:class:`sitl.sensors.GnssFix`), as PX4's HIL takes it.

    ``time_usec`` is the delivery time ``t_us`` on the sensors' clock (PX4 stamps a fix when it
    arrives and subtracts its ``EKF2_GPS_DELAY``); lat/lon 1e-7 deg, alt mm MSL (flat earth around
    ``home``), eph/epv cm (at least 1), vel/vn/ve/vd cm/s, cog cdeg.
    """
    lat, lon, alt = ned_to_geodetic(float(p_ned[0]), float(p_ned[1]), float(p_ned[2]), home)
    vn, ve, vd = 100.0 * float(v_ned[0]), 100.0 * float(v_ned[1]), 100.0 * float(v_ned[2])
    cog = math.degrees(math.atan2(ve, vn)) % 360.0 if math.isfinite(vn + ve) else 0.0
    eph = _int(100.0 * eph_m, 1, _UNKNOWN_DOP - 1) if math.isfinite(eph_m) else _UNKNOWN_DOP
    epv = _int(100.0 * epv_m, 1, _UNKNOWN_DOP - 1) if math.isfinite(epv_m) else _UNKNOWN_DOP
    payload = _GPS.unpacker.pack(
        t_us, _int(lat * 1e7, -(2**31), 2**31 - 1), _int(lon * 1e7, -(2**31), 2**31 - 1),
        _int(alt * 1000.0, -(2**31), 2**31 - 1), eph, epv, _int(math.hypot(vn, ve), 0, 65534),
        _int(vn, -32768, 32767), _int(ve, -32768, 32767), _int(vd, -32768, 32767),
        _int(100.0 * cog, 0, 35999), int(fix_type), min(int(satellites), 255), 0, 0,
    )
    return encode_frame(mav, _GPS.id, _GPS.crc_extra, payload)
