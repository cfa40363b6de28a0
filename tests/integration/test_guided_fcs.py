"""Guided navigation of one real heli-fcs against the world (lockstep, loopback): DO_REPOSITION as COMMAND_LONG and
COMMAND_INT, QGroundControl's pause, DO_CHANGE_SPEED, SET_POSITION_TARGET_GLOBAL_INT with its echo, and the
refusals (on the ground, underground, elsewhere) with their reasons."""

from __future__ import annotations

import math
import time

import pytest

from heliform.geodesy import ned_to_geodetic
from heliform.mavlink import heliform_dialect as mavlink
from tests.support.one_vehicle import one_vehicle_fleet

M = mavlink
NAN = math.nan
CHANGE = M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Vehicle 1 on the ground, disarmed, with its ground station and the fleet file's geodetic origin."""
    with one_vehicle_fleet(tmp_path_factory.mktemp("guided"), "guided") as one:
        yield {"gs": one.gs, "fleet": one.fleet}


def _geo(fleet, north: float, east: float, down: float) -> tuple[float, float, float]:
    f = fleet["fleet"]
    return ned_to_geodetic([north, east, down], f.home_lat_deg, f.home_lon_deg, f.home_alt_m)


def _ned(fleet) -> list[float]:
    fleet["gs"].pump(0.1)
    return list(fleet["gs"].vehicles[1].position_ned_m)


def _command_int(fleet, frame: int, command: int, *params, sysid: int = 1) -> object:
    """One COMMAND_INT (p1-p4, x, y, z) to ``sysid``, resent until its COMMAND_ACK; the ACK."""
    gs = fleet["gs"]
    acks = gs.exchange([sysid], lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                       lambda s: gs.send(s, M.MAVLink_command_int_message(s, 1, frame, command, 0, 0, *params)),
                       3, 1.0)
    return acks[sysid]


def _settles_at(fleet, target, within_m: float, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if math.dist(_ned(fleet), target) < within_m:
            return True
    return False


def test_a_reposition_on_the_ground_is_denied_as_not_flying(fleet) -> None:
    gs = fleet["gs"]
    lat, lon, alt = _geo(fleet, 5.0, 0.0, -3.0)
    [answer] = gs.action.command([1], M.MAV_CMD_DO_REPOSITION, -1, CHANGE, 0, NAN, lat, lon, alt)
    assert answer.result == M.MAV_RESULT_DENIED
    assert "not flying" in answer.text


def test_after_takeoff_with_nan_yaw_and_position_the_follower_holds_at_3_m(fleet) -> None:
    gs = fleet["gs"]
    assert gs.action.command([1], M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].accepted
    [answer] = gs.action.command([1], M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, 3.0)
    assert answer.accepted
    assert gs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "takeoff complete" in m.text, 60.0) is not None
    assert -_ned(fleet)[2] == pytest.approx(3.0, abs=0.3)


def test_a_command_int_reposition_relative_to_home_flies_4_m_north_within_0_5_m(fleet) -> None:
    start = _ned(fleet)
    lat, lon, _ = _geo(fleet, start[0] + 4.0, start[1], 0.0)
    ack = _command_int(fleet, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, -1, CHANGE, 0, NAN,
                       round(lat * 1e7), round(lon * 1e7), 4.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert _settles_at(fleet, [start[0] + 4.0, start[1], -4.0], 0.5, 25.0)


def test_an_underground_reposition_is_denied_naming_gf_alt_min(fleet) -> None:
    here = _ned(fleet)
    lat, lon, alt = _geo(fleet, here[0], here[1], 2.0)
    [answer] = fleet["gs"].action.command([1], M.MAV_CMD_DO_REPOSITION, -1, CHANGE, 0, NAN, lat, lon, alt)
    assert answer.result == M.MAV_RESULT_DENIED
    assert "GF_ALT_MIN" in answer.text
    assert -_ned(fleet)[2] > 3.0


def test_change_speed_above_the_limit_is_denied_and_2_m_s_is_accepted(fleet) -> None:
    gs = fleet["gs"]
    [answer] = gs.action.command([1], M.MAV_CMD_DO_CHANGE_SPEED, 1, 50, -1)
    assert answer.result == M.MAV_RESULT_DENIED
    assert "MPC_XY_VEL_MAX" in answer.text
    assert gs.action.command([1], M.MAV_CMD_DO_CHANGE_SPEED, 1, 2, -1)[0].accepted


def test_a_global_setpoint_is_echoed_and_flown_within_0_5_m(fleet) -> None:
    gs = fleet["gs"]
    start = _ned(fleet)
    target = [start[0] - 3.0, start[1] + 2.0, -3.5]
    lat, lon, alt = _geo(fleet, *target)
    setpoint = M.MAVLink_set_position_target_global_int_message(
        0, 1, 1, M.MAV_FRAME_GLOBAL_INT, 0b110111111000, round(lat * 1e7), round(lon * 1e7), alt,
        0, 0, 0, 0, 0, 0, 0, 0)
    gs.send(1, setpoint)
    echo = gs.wait_for(lambda m: m.get_type() == "POSITION_TARGET_GLOBAL_INT" and m.get_srcSystem() == 1, 3.0)
    assert echo is not None
    assert (echo.lat_int, echo.lon_int, echo.alt) == (setpoint.lat_int, setpoint.lon_int, pytest.approx(alt))
    assert _settles_at(fleet, target, 0.5, 25.0)


def test_the_pause_holds_where_the_follower_is(fleet) -> None:
    gs = fleet["gs"]
    start = _ned(fleet)
    lat, lon, alt = _geo(fleet, start[0] + 10.0, start[1], start[2])
    assert gs.action.command([1], M.MAV_CMD_DO_REPOSITION, 1.0, CHANGE, 0, NAN, lat, lon, alt)[0].accepted
    gs.pump(6.0)  # under way, about 2 m along at up to 1 m/s
    [answer] = gs.action.command([1], M.MAV_CMD_DO_REPOSITION, -1, CHANGE, 0, NAN, NAN, NAN, NAN)
    assert answer.accepted
    paused = _ned(fleet)
    gs.pump(5.0)
    assert 0.5 < paused[0] - start[0] < 9.0
    assert math.dist(_ned(fleet), paused) < 0.6


def test_a_landing_elsewhere_is_denied_and_landing_here_is_accepted(fleet) -> None:
    gs = fleet["gs"]
    here = _ned(fleet)
    lat, lon, _ = _geo(fleet, here[0] + 20.0, here[1], 0.0)
    [answer] = gs.action.command([1], M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, lat, lon, 0)
    assert answer.result == M.MAV_RESULT_DENIED
    assert "DO_REPOSITION there first" in answer.text
    assert gs.action.command([1], M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)[0].accepted


def _leader_ned(fleet) -> list[float]:
    fleet["gs"].pump(0.1)
    return list(fleet["gs"].vehicles[fleet["fleet"].leader_system_id].position_ned_m)


def test_a_reposition_of_the_leader_moves_its_reference_6_m_east_and_a_yaw_is_denied(fleet) -> None:
    gs, leader = fleet["gs"], fleet["fleet"].leader_system_id
    start = _leader_ned(fleet)
    lat, lon, alt = _geo(fleet, start[0], start[1] + 6.0, start[2])
    [answer] = gs.action.command([leader], M.MAV_CMD_DO_REPOSITION, 3.0, CHANGE, 0, 1.0, lat, lon, alt)
    assert answer.result == M.MAV_RESULT_DENIED
    assert "heading" in answer.text
    # COMMAND_LONG's float32 latitude resolves ~0.4 m here: the precise route is COMMAND_INT
    ack = _command_int(fleet, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 3.0, CHANGE, 0, NAN,
                       round(lat * 1e7), round(lon * 1e7), alt, sysid=leader)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    target = [start[0], start[1] + 6.0, start[2]]
    end = time.monotonic() + 15.0
    while time.monotonic() < end and math.dist(_leader_ned(fleet), target) > 0.05:
        pass
    assert math.dist(_leader_ned(fleet), target) < 0.05
