"""The standard state messages (fcs.state_messages) and the home's rules (fcs.home), as numbers: home's
latitude and longitude, the landed state of every mode, SYS_STATUS bits, GPS accuracy from the sensor profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.envelope import Envelope
from fcs.home import home_refusal, home_target
from fcs.state_messages import (
    BATTERY_UNKNOWN,
    SENSORS,
    altitude,
    extended_sys_state,
    gps_raw_int,
    home_position,
    landed_state,
    sensor_masks,
    vfr_hud,
)
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from heliform.sensor_profiles import load_sensor_profile

M = mavlink
ORIGIN = (47.397742, 8.545594, 488.0)  # the default [gcs].home_*
LAT0, LON0 = round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7)


def test_home_10_m_north_20_m_east_reads_898_and_2654_units_of_1e_7_degrees_from_the_origin() -> None:
    # 10 m / 6378137 m in degrees is 898.3e-7; 20 m east at 47.4 deg (cos 0.6769) is 2654.3e-7
    msg = home_position(5_000_000, np.array([10.0, 20.0, -3.0]), 0.0, ORIGIN)
    assert (msg.latitude - LAT0, msg.longitude - LON0) == (898, 2654)
    assert msg.altitude == 491_000  # mm AMSL: 3 m above the origin's 488 m
    assert (msg.x, msg.y, msg.z) == (10.0, 20.0, -3.0)
    assert msg.time_usec == 5_000_000


def test_home_q_is_the_heading_at_home_on_level_ground() -> None:
    msg = home_position(0, np.zeros(3), math.pi / 2, ORIGIN)
    assert list(msg.q) == pytest.approx([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])
    assert (msg.approach_x, msg.approach_y, msg.approach_z) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("mode", "altitude_m", "rtl_phase", "state"), [
    (Mode.STANDBY, 0.0, None, M.MAV_LANDED_STATE_ON_GROUND),
    (Mode.STANDBY, 5.0, None, M.MAV_LANDED_STATE_IN_AIR),  # disarmed in the air (a forced disarm)
    (Mode.ARMED, 0.0, None, M.MAV_LANDED_STATE_ON_GROUND),
    (Mode.TAKEOFF, 0.0, None, M.MAV_LANDED_STATE_TAKEOFF),
    (Mode.TAKEOFF, 4.0, None, M.MAV_LANDED_STATE_TAKEOFF),
    (Mode.HOLD, 4.0, None, M.MAV_LANDED_STATE_IN_AIR),
    (Mode.FORMATION, 10.0, None, M.MAV_LANDED_STATE_IN_AIR),
    (Mode.MISSION, 10.0, None, M.MAV_LANDED_STATE_IN_AIR),
    (Mode.LAND, 3.0, None, M.MAV_LANDED_STATE_LANDING),
    (Mode.LAND, 0.0, None, M.MAV_LANDED_STATE_ON_GROUND),  # touched down, disarming in a second
    (Mode.RTL, 10.0, "climb", M.MAV_LANDED_STATE_IN_AIR),
    (Mode.RTL, 10.0, "return", M.MAV_LANDED_STATE_IN_AIR),
    (Mode.RTL, 10.0, "descend", M.MAV_LANDED_STATE_LANDING),  # from the top of the descent over home
    (Mode.RTL, 0.3, "descend", M.MAV_LANDED_STATE_LANDING),  # slowing for the touchdown: still landing
    (Mode.RTL, 0.0, "descend", M.MAV_LANDED_STATE_ON_GROUND),  # touched down at home, disarming in a second
])
def test_the_landed_state_of_each_mode(mode, altitude_m, rtl_phase, state) -> None:
    assert landed_state(mode, altitude_m, rtl_phase) == state


def test_extended_sys_state_says_no_vtol() -> None:
    msg = extended_sys_state(M.MAV_LANDED_STATE_IN_AIR)
    assert (msg.vtol_state, msg.landed_state) == (M.MAV_VTOL_STATE_UNDEFINED, M.MAV_LANDED_STATE_IN_AIR)


def test_sys_status_sensors_are_the_five_mavsdk_checks_and_prearm_healthy_only_with_the_plant_link() -> None:
    assert SENSORS == (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | M.MAV_SYS_STATUS_SENSOR_GPS) == 0x2F
    present, enabled, health = sensor_masks(True)
    assert present == enabled == health == 0x2F | 0x1000_0000
    assert sensor_masks(False) == (present, enabled, 0)
    assert sensor_masks(True, armable=False) == (present, enabled, 0x2F)  # a real-time loop that cannot keep up
    assert BATTERY_UNKNOWN == (65535, -1, -1)


@pytest.mark.parametrize(("profile", "fix", "h_acc_mm", "v_acc_mm", "vel_acc_mm_s"), [
    ("truth", M.GPS_FIX_TYPE_RTK_FIXED, 11, 1, 10),  # exact: the message's own resolution
    ("rtk", M.GPS_FIX_TYPE_RTK_FIXED, 11, 16, 50),  # hypot(8.5, 4) mm is below the 11 mm step
    ("standard", M.GPS_FIX_TYPE_3D_FIX, 1530, 2550, 100),  # hypot(0.3, 1.5) m, hypot(0.5, 2.5) m
])
def test_gps_fix_type_and_accuracy_are_those_of_the_sensor_profile(profile, fix, h_acc_mm, v_acc_mm,
                                                                    vel_acc_mm_s) -> None:
    gnss = load_sensor_profile(profile).gnss
    msg = gps_raw_int(7, np.array([10.0, 20.0, -3.0]), np.array([0.0, 2.0, 0.0]), ORIGIN, gnss)
    assert (msg.fix_type, msg.h_acc, msg.v_acc, msg.vel_acc) == (fix, h_acc_mm, v_acc_mm, vel_acc_mm_s)
    assert msg.satellites_visible == gnss.satellites
    assert (msg.lat - LAT0, msg.lon - LON0, msg.alt, msg.alt_ellipsoid) == (898, 2654, 491_000, 491_000)
    assert (msg.vel, msg.cog) == (200, 9000)  # 2 m/s east: course 90.00 deg
    assert (msg.eph, msg.epv) == (65535, 65535)  # no satellite geometry: dilution unknown


def test_gps_course_is_unknown_when_standing() -> None:
    msg = gps_raw_int(0, np.zeros(3), np.zeros(3), ORIGIN, load_sensor_profile("truth").gnss)
    assert (msg.vel, msg.cog) == (0, 65535)


def test_vfr_hud_has_ground_speed_heading_throttle_amsl_and_climb() -> None:
    msg = vfr_hud(np.array([0.0, 0.0, -12.0]), np.array([3.0, 4.0, -0.5]), math.radians(-90.0), 0.456, 488.0)
    assert (msg.airspeed, msg.groundspeed) == (5.0, 5.0)
    assert (msg.heading, msg.throttle) == (270, 46)
    assert (msg.alt, msg.climb) == (500.0, 0.5)
    assert vfr_hud(np.zeros(3), np.zeros(3), 0.0, math.nan, 488.0).throttle == 0
    assert vfr_hud(np.zeros(3), np.zeros(3), 0.0, 1.7, 488.0).throttle == 100


def test_altitude_is_amsl_local_relative_to_home_and_over_the_ground() -> None:
    msg = altitude(9, np.array([1.0, 1.0, -12.0]), np.array([0.0, 0.0, -2.0]), 488.0)
    assert (msg.altitude_monotonic, msg.altitude_amsl, msg.altitude_local) == (500.0, 500.0, 12.0)
    assert (msg.altitude_relative, msg.altitude_terrain, msg.bottom_clearance) == (10.0, 12.0, 12.0)
    assert math.isnan(altitude(0, np.zeros(3), None, 488.0).altitude_relative)


# -- MAV_CMD_DO_SET_HOME (fcs.home) --------------------------------------------------------------

def _params(lat: float, lon: float, alt: float) -> list[float]:
    return [0.0, 0.0, 0.0, math.nan, lat, lon, alt]


def test_set_home_by_degrees_and_amsl_altitude_is_the_ned_point() -> None:
    lat = ORIGIN[0] + math.degrees(10.0 / 6_378_137.0)
    p = home_target(_params(lat, ORIGIN[1], 488.0), None, ORIGIN, None)
    assert p == pytest.approx([10.0, 0.0, 0.0], abs=1e-6)


@pytest.mark.parametrize(("frame", "alt", "down_m"), [
    (M.MAV_FRAME_GLOBAL_INT, 490.0, -2.0),  # AMSL
    (M.MAV_FRAME_GLOBAL, 488.0, 0.0),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 1.0, -1.5),  # above the current home, 0.5 m up
])
def test_set_home_as_command_int_takes_degrees_e7_and_its_frames_altitude(frame, alt, down_m) -> None:
    home = np.array([0.0, 0.0, -0.5])
    p = home_target(_params(LAT0 + 898, LON0, alt), frame, ORIGIN, home)
    assert p == pytest.approx([10.0, 0.0, down_m], abs=0.01)


@pytest.mark.parametrize(("params", "frame", "why"), [
    (_params(math.nan, ORIGIN[1], 488.0), None, "must be finite"),
    (_params(ORIGIN[0], ORIGIN[1], math.inf), None, "must be finite"),
    (_params(91.0, 0.0, 488.0), None, "out of range"),
    (_params(LAT0, LON0, 488.0), M.MAV_FRAME_LOCAL_NED, "need GLOBAL"),
])
def test_set_home_refuses_what_is_no_place(params, frame, why) -> None:
    assert why in home_target(params, frame, ORIGIN, np.zeros(3))


@pytest.mark.parametrize(("home", "why"), [
    ([2000.0, 0.0, 0.0], "GF_MAX_HOR_DIST"),
    ([0.0, 0.0, -500.0], "GF_ALT_MAX"),
    ([0.0, 0.0, 3.0], "below the ground"),
    ([0.0, 0.0, 0.4], None),  # millimetre rounding of an AMSL altitude: still the ground
    ([50.0, -20.0, -30.0], None),  # a home on a roof is allowed (RTL lands from above it)
])
def test_a_home_outside_the_envelope_or_under_the_ground_is_refused(home, why) -> None:
    refusal = home_refusal(np.array(home), Envelope())
    assert refusal is None if why is None else why in refusal
