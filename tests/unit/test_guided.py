"""Guided navigation's decoding (fcs.guided): DO_REPOSITION, DO_CHANGE_SPEED, SET_POSITION_TARGET_GLOBAL_INT and the
NaN / frame rules of NAV_TAKEOFF and NAV_LAND, as numbers in and targets or refusals (with their reasons) out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.envelope import Envelope
from fcs.guided import (
    INT32_MAX,
    GeoOrigin,
    GuidedError,
    decode_change_speed,
    decode_global_setpoint,
    decode_reposition,
    position_here,
    reposition_target,
    takeoff_altitude,
)
from heliform.geodesy import ned_to_geodetic
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink
NAN = math.nan
LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
#: the fleet's origin, home 0.2 m above the NED ground (a vehicle on its gear)
ORIGIN = GeoOrigin(LAT0, LON0, ALT0, (3.0, -4.0, -0.2))
CHANGE = M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
HERE = np.array([3.0, -4.0, -10.0])


def _geo(north: float, east: float) -> tuple[float, float]:
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], LAT0, LON0, ALT0)
    return lat, lon


@pytest.mark.parametrize(("frame", "alt", "down"), [
    (None, 498.0, -10.0),  # COMMAND_LONG: AMSL, as QGroundControl sends
    (M.MAV_FRAME_GLOBAL, 498.0, -10.0),
    (M.MAV_FRAME_GLOBAL_INT, 493.0, -5.0),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 10.0, -10.2),  # above home, which is 0.2 m up
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 5.0, -5.2),
])
def test_a_reposition_lands_at_the_ned_point_of_its_frame(frame, alt, down) -> None:
    lat, lon = _geo(25.0, -7.0)
    p5, p6 = (lat, lon) if frame is None else (round(lat * 1e7), round(lon * 1e7))
    rep = decode_reposition([-1.0, CHANGE, 0.0, NAN, p5, p6, alt], frame)
    target = reposition_target(rep, HERE, ORIGIN)
    np.testing.assert_allclose(target, [25.0, -7.0, down], atol=0.02)
    assert rep.change_mode and rep.speed_mps is None and rep.yaw_rad is None


@pytest.mark.parametrize(("params", "frame", "expected"), [
    ([-1.0, CHANGE, 0.0, NAN, NAN, NAN, NAN], None, HERE),  # QGC pause: all unchanged
    ([-1.0, CHANGE, 0.0, NAN, NAN, NAN, 508.0], None, [3.0, -4.0, -20.0]),  # QGC change altitude
    ([-1.0, CHANGE, 0.0, NAN, INT32_MAX, INT32_MAX, 20.0], M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, [3.0, -4.0, -20.2]),
])
def test_nan_coordinates_of_a_reposition_keep_the_unchanged_point(params, frame, expected) -> None:
    rep = decode_reposition(params, frame)
    np.testing.assert_allclose(reposition_target(rep, HERE, ORIGIN), expected, atol=0.02)


def test_an_all_nan_reposition_is_a_pause_and_a_given_altitude_is_not() -> None:
    assert decode_reposition([-1.0, CHANGE, 0.0, NAN, NAN, NAN, NAN], None).pause
    assert not decode_reposition([-1.0, CHANGE, 0.0, NAN, NAN, NAN, 500.0], None).pause
    assert not decode_reposition([-1.0, CHANGE, 0.0, 1.0, NAN, NAN, NAN], None).pause


@pytest.mark.parametrize(("speed", "flags", "yaw", "expected"), [
    (-1.0, 0, NAN, (None, False, None, False)),
    (NAN, NAN, NAN, (None, False, None, False)),
    (3.5, CHANGE, 1.57, (3.5, True, 1.57, False)),
    (0.0, CHANGE | M.MAV_DO_REPOSITION_FLAGS_RELATIVE_YAW, -0.5, (None, True, -0.5, True)),
])
def test_reposition_speed_flags_and_yaw_decode_with_nan_as_default(speed, flags, yaw, expected) -> None:
    rep = decode_reposition([speed, flags, 0.0, yaw, NAN, NAN, NAN], None)
    assert (rep.speed_mps, rep.change_mode, rep.yaw_rad, rep.relative_yaw) == pytest.approx(expected)


@pytest.mark.parametrize(("params", "frame", "reason"), [
    ([-1.0, CHANGE, 0.0, NAN, 47.4, NAN, 500.0], None, "both be given"),
    ([-1.0, CHANGE, 0.0, NAN, 95.0, 8.5, 500.0], None, "outside"),
    ([-1.0, CHANGE, 0.0, math.inf, NAN, NAN, NAN], None, "finite"),
    ([-1.0, CHANGE, 0.0, NAN, NAN, NAN, -math.inf], None, "finite"),
    ([-1.0, 4.0, 0.0, NAN, NAN, NAN, NAN], None, "flags"),
    ([-1.0, 0.5, 0.0, NAN, NAN, NAN, NAN], None, "flags"),
    ([-1.0, math.inf, 0.0, NAN, NAN, NAN, NAN], None, "flags"),
    ([-1.0, CHANGE, 0.0, NAN, 0, 0, 10.0], M.MAV_FRAME_LOCAL_NED, "frame 1 not supported"),
])
def test_a_malformed_reposition_is_refused_with_its_reason(params, frame, reason) -> None:
    with pytest.raises(GuidedError, match=reason):
        decode_reposition(params, frame)


@pytest.mark.parametrize(("params", "speed", "default"), [
    ([1.0, 2.0, -1.0], 2.0, False),  # QGroundControl / MAVSDK: ground speed 2 m/s, no throttle
    ([0.0, 9.5, NAN], 9.5, False),  # airspeed: the horizontal speed too
    ([1.0, -1.0, -1.0], None, False),  # no change
    ([1.0, NAN, -1.0], None, False),
    ([1.0, -2.0, -2.0], None, True),  # back to MPC_XY_CRUISE
])
def test_change_speed_decodes_its_special_values(params, speed, default) -> None:
    change = decode_change_speed([*params, 0.0, 0.0, 0.0, 0.0], 10.0)
    assert (change.speed_mps, change.default) == (speed, default)


@pytest.mark.parametrize(("params", "reason"), [
    ([1.0, 0.0, -1.0], "must be positive"),
    ([1.0, -3.0, -1.0], "must be positive"),
    ([1.0, math.inf, -1.0], "must be positive"),
    ([1.0, 10.5, -1.0], "above MPC_XY_VEL_MAX 10 m/s"),
    ([2.0, 1.0, -1.0], "speed type 2 not supported"),
    ([NAN, 1.0, -1.0], "speed type nan not supported"),
    ([1.0, 2.0, 50.0], "throttle 50 not flown"),
])
def test_a_change_speed_out_of_range_is_refused_naming_why(params, reason) -> None:
    with pytest.raises(GuidedError, match=reason):
        decode_change_speed([*params, 0.0, 0.0, 0.0, 0.0], 10.0)


@pytest.mark.parametrize(("frame", "alt", "down"), [
    (M.MAV_FRAME_GLOBAL_INT, 496.0, -8.0),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 8.0, -8.2),
])
def test_a_global_setpoint_decodes_to_ned(frame, alt, down) -> None:
    lat, lon = _geo(-12.0, 30.0)
    target = decode_global_setpoint(frame, 0b110111111000, round(lat * 1e7), round(lon * 1e7), alt, ORIGIN)
    np.testing.assert_allclose(target, [-12.0, 30.0, down], atol=0.02)


@pytest.mark.parametrize(("frame", "mask", "reason"), [
    (M.MAV_FRAME_LOCAL_NED, 0b110111111000, "frame 1 not supported"),
    (M.MAV_FRAME_GLOBAL_INT, 0b110111111100, "only positions"),
])
def test_a_global_setpoint_in_another_frame_or_without_a_position_is_refused(frame, mask, reason) -> None:
    with pytest.raises(GuidedError, match=reason):
        decode_global_setpoint(frame, mask, 473977420, 85455940, 500.0, ORIGIN)


ENVELOPE = Envelope(alt_min_m=1.0, alt_max_m=120.0)


@pytest.mark.parametrize(("p7", "frame", "altitude"), [
    (NAN, None, 10.2),  # default TKO_ALT_M (10 m) above home
    (0.0, None, 10.2),
    (5.0, None, 5.2),  # heliform's ground station, MAVSDK, MAVProxy: above home
    (498.2, None, 10.2),  # QGroundControl: home AMSL (488.2) + 10 m; only the AMSL reading is inside
    (300.0, None, 300.2),  # neither reading inside: above home, and the ceiling refuses it
    (498.0, M.MAV_FRAME_GLOBAL, 10.0),
    (7.0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 7.2),
])
def test_takeoff_altitude_reads_nan_as_default_and_the_frame_or_range_as_reference(p7, frame, altitude) -> None:
    assert takeoff_altitude(p7, frame, ORIGIN, ENVELOPE, 10.0) == pytest.approx(altitude)


def test_a_takeoff_altitude_both_readings_allow_is_refused_as_ambiguous() -> None:
    low = GeoOrigin(LAT0, LON0, 50.0, (0.0, 0.0, 0.0))  # a home 50 m AMSL: 60 is 60 m up, or 10 m up
    with pytest.raises(GuidedError, match="ambiguous"):
        takeoff_altitude(60.0, None, low, ENVELOPE, 10.0)
    assert takeoff_altitude(60.0, M.MAV_FRAME_GLOBAL_INT, low, ENVELOPE, 10.0) == pytest.approx(10.0)


@pytest.mark.parametrize(("p5", "p6", "frame"), [
    (NAN, NAN, None),
    (0.0, 0.0, None),  # what a ground station fills unused params with
    (*_geo(3.5, -4.0), None),  # 0.5 m away: here
    (INT32_MAX, INT32_MAX, M.MAV_FRAME_GLOBAL_INT),
])
def test_a_takeoff_or_land_position_that_is_here_is_taken(p5, p6, frame) -> None:
    position_here(p5, p6, frame, HERE, ORIGIN, "land")


def test_a_land_position_elsewhere_is_refused_naming_the_distance() -> None:
    lat, lon = _geo(23.0, -4.0)
    with pytest.raises(GuidedError, match=r"land refused: position 20\.0 m away"):
        position_here(lat, lon, None, HERE, ORIGIN, "land")

