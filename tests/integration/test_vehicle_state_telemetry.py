"""Identity, home, landed state, health and GNSS of real heli-fcs processes, as a raw ground station reads them.

An idle fleet of four (on the ground, disarmed, lockstep at 1x real time: the router, the world, the leader and
four heli-fcs) once per module; the tests talk to it over UDP with pymavlink's common dialect, in file order
(vehicle 1 flies last).
"""

from __future__ import annotations

import math
import random
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from heliform.fleet import load_fleet
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink
NODES = (1, 2, 3, 4, 100)


@pytest.fixture(scope="module")
def gs(tmp_path_factory):
    out = tmp_path_factory.mktemp("state")
    offset = random.randrange(0, 900)
    path = write_fleet_file(out / "fleet.toml", "paper", clock="lockstep", speed=1.0, base_port=24000 + offset,
                            zenoh_port=25000 + offset, gcs_port=26000 + offset, api_base_port=27000 + offset,
                            on_timeout="fail", step_timeout_s=5.0)
    procs = FleetProcesses(out).__enter__()
    recorder = MavlinkRecorder(26000 + offset)
    try:
        start_fleet(procs, load_fleet(path), path, ["--start", "ground"], [])
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not set(NODES) <= set(recorder.addresses):
            recorder.pump(0.2)
        recorder.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 4, 30.0)
        yield recorder
    finally:
        recorder.close()
        procs.stop_all()


def _from(gs, kind: str, sysid: int, since: int = 0) -> list:
    return [m for m in gs.by_type[kind][since:] if m.get_srcSystem() == sysid]


def _link_s(gs, sysid: int, since: int) -> float:
    """Link-clock seconds ``sysid``'s ATTITUDE stream (10 Hz, time_boot_ms) covered since index ``since``:
    the streams run on the link clock, which a busy machine slows against the wall clock."""
    stamps = [m.time_boot_ms for m in _from(gs, "ATTITUDE", sysid, since)]
    return (stamps[-1] - stamps[0]) / 1000.0 if len(stamps) > 1 else 0.0


def _pump_link_time(gs, sysid: int, since: int, link_s: float, timeout: float = 60.0) -> float:
    """Listen until ``sysid``'s link clock covered ``link_s`` seconds since ATTITUDE index ``since`` (however
    slowly a busy machine runs the fleet, at most ``timeout`` wall s); return the link seconds covered."""
    end = time.monotonic() + timeout
    while _link_s(gs, sysid, since) < link_s and time.monotonic() < end:
        gs.pump(0.1)
    return _link_s(gs, sysid, since)


def _request(gs, sysid: int, command: int, *params: float, kind: str):
    """Send ``command``; return (its ACK, the first ``kind`` message from ``sysid`` after it, or None)."""
    since = len(gs.by_type[kind])
    ack = gs.command(sysid, command, *params)
    gs.wait_for(lambda m: m.get_type() == kind and m.get_srcSystem() == sysid, 1.0)
    got = _from(gs, kind, sysid, since)
    return ack, got[0] if got else None


def test_every_node_answers_both_version_requests_with_the_same_unique_uid(gs) -> None:
    uids = {}
    for sysid in NODES:
        ack, first = _request(gs, sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                              kind="AUTOPILOT_VERSION")
        ack2, second = _request(gs, sysid, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, kind="AUTOPILOT_VERSION")
        assert ack.result == ack2.result == M.MAV_RESULT_ACCEPTED
        assert first.uid == second.uid and list(first.uid2) == list(second.uid2)
        assert first.flight_sw_version >> 8 == 0x010F00  # PX4 1.15.0's interface
        assert first.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert first.capabilities & M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        uids[sysid] = first.uid
    assert len(set(uids.values())) == len(NODES)


def test_home_on_request_is_where_the_follower_stands(gs) -> None:
    for sysid in (1, 2, 3, 4):
        ack, home = _request(gs, sysid, M.MAV_CMD_GET_HOME_POSITION, kind="HOME_POSITION")
        assert ack.result == M.MAV_RESULT_ACCEPTED
        here = _from(gs, "GLOBAL_POSITION_INT", sysid)[-1]
        local = _from(gs, "LOCAL_POSITION_NED", sysid)[-1]
        assert (home.latitude, home.longitude, home.altitude) == (here.lat, here.lon, here.alt)
        assert (home.x, home.y) == pytest.approx((local.x, local.y), abs=1e-4)
        ack, again = _request(gs, sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION,
                              kind="HOME_POSITION")
        assert ack.result == M.MAV_RESULT_ACCEPTED and again.latitude == home.latitude


def test_the_leader_has_no_home_and_says_so_in_the_ack_only(gs) -> None:
    texts = len(gs.statustexts(100))
    ack = gs.command(100, M.MAV_CMD_GET_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_DENIED
    gs.pump(0.5)
    assert len(gs.statustexts(100)) == texts


def test_polling_refusals_get_their_ack_and_no_statustext_a_pilots_refusal_still_does(gs) -> None:
    before = len(gs.statustexts(2))
    polls = [(M.MAV_CMD_REQUEST_MESSAGE, 9999), (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_FLIGHT_INFORMATION),
             (M.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1), (M.MAV_CMD_REQUEST_FLIGHT_INFORMATION, 1)]
    for _ in range(3):  # as clients repeat them
        for command, param1 in polls:
            ack = gs.command(2, command, param1, 1_000_000)
            assert ack.result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED), command
    gs.pump(0.5)
    assert gs.statustexts(2)[before:] == []
    ack = gs.command(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)  # a pilot's command: not armed
    assert ack.result == M.MAV_RESULT_DENIED
    gs.pump(0.5)
    assert any("not armed" in t for t in gs.statustexts(2)[before:])


def test_message_interval_is_reported_and_the_new_streams_can_be_set(gs) -> None:
    ack, interval = _request(gs, 3, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                             kind="MESSAGE_INTERVAL")
    assert ack.result == M.MAV_RESULT_ACCEPTED and interval.interval_us == 200_000
    ack = gs.command(3, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION, 500_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    since, clock = len(gs.by_type["HOME_POSITION"]), len(gs.by_type["ATTITUDE"])
    link_s = _pump_link_time(gs, 3, clock, 2.0)
    assert link_s >= 2.0
    assert abs(len(_from(gs, "HOME_POSITION", 3, since)) - 2.0 * link_s) <= 1.5  # 2 Hz of link time
    assert gs.command(3, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION, 0).result == 0
    _, off = _request(gs, 3, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION,
                      kind="MESSAGE_INTERVAL")
    assert off.interval_us == -1  # by default only on change and on request


def test_on_the_ground_the_streams_say_ready_healthy_on_the_ground_with_an_rtk_fix(gs) -> None:
    start = {kind: len(gs.by_type[kind]) for kind in ("EXTENDED_SYS_STATE", "GPS_RAW_INT", "VFR_HUD", "ALTITUDE")}
    clock = len(gs.by_type["ATTITUDE"])
    link_s = _pump_link_time(gs, 4, clock, 2.0)
    assert link_s >= 2.0
    counts = {kind: len(_from(gs, kind, 4, n)) for kind, n in start.items()}
    # 1 Hz, 5 Hz, 4 Hz, 4 Hz of link time
    for kind, hz in (("EXTENDED_SYS_STATE", 1.0), ("GPS_RAW_INT", 5.0), ("VFR_HUD", 4.0), ("ALTITUDE", 4.0)):
        assert abs(counts[kind] - hz * link_s) <= 2.0, (kind, counts[kind], link_s)
    assert _from(gs, "EXTENDED_SYS_STATE", 4)[-1].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    gps = _from(gs, "GPS_RAW_INT", 4)[-1]
    here = _from(gs, "GLOBAL_POSITION_INT", 4)[-1]
    assert gps.fix_type == M.GPS_FIX_TYPE_RTK_FIXED and (gps.lat, gps.lon) == (here.lat, here.lon)
    status = _from(gs, "SYS_STATUS", 4)[-1]
    wanted = 0x2F | M.MAV_SYS_STATUS_PREARM_CHECK  # gyro, accel, mag, baro, GPS; arming would be accepted
    assert status.onboard_control_sensors_present & wanted == wanted
    assert status.onboard_control_sensors_health & wanted == wanted
    assert (status.voltage_battery, status.current_battery, status.battery_remaining) == (65535, -1, -1)
    assert _from(gs, "ALTITUDE", 4)[-1].altitude_relative == pytest.approx(0.0, abs=0.01)


def _command_int(gs, sysid: int, command: int, frame: int, lat_e7: int, lon_e7: int, alt: float):
    """COMMAND_INT (the route for exact coordinates: COMMAND_LONG's float32 degrees are 0.4 m apart); its ACK."""
    gs.send(sysid, M.MAVLink_command_int_message(sysid, 1, frame, command, 0, 0, 0, 0, 0, math.nan,
                                                 lat_e7, lon_e7, alt))
    return gs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == sysid
                       and m.command == command, 2.0)


def test_set_home_moves_it_tells_every_ground_station_and_refuses_a_home_beyond_the_fence(gs) -> None:
    _, home = _request(gs, 2, M.MAV_CMD_GET_HOME_POSITION, kind="HOME_POSITION")
    since = len(gs.by_type["HOME_POSITION"])
    ack = _command_int(gs, 2, M.MAV_CMD_DO_SET_HOME, M.MAV_FRAME_GLOBAL_INT, home.latitude + 898, home.longitude,
                       home.altitude * 1e-3)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gs.pump(0.3)
    moved = _from(gs, "HOME_POSITION", 2, since)[0]
    assert abs(moved.latitude - home.latitude - 898) <= 1 and abs(moved.longitude - home.longitude) <= 1  # rounding
    assert moved.altitude == home.altitude
    assert (moved.x - home.x, moved.y - home.y) == pytest.approx((10.0, 0.0), abs=0.01)  # 898e-7 deg is 10 m
    lat = home.latitude * 1e-7 + math.degrees(20.0 / 6_378_137.0)
    ack = gs.command(2, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, math.nan, lat, home.longitude * 1e-7, home.altitude * 1e-3)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    _, long_route = _request(gs, 2, M.MAV_CMD_GET_HOME_POSITION, kind="HOME_POSITION")
    assert long_route.x - home.x == pytest.approx(20.0, abs=0.5)  # within float32's 3.8e-6 deg at 47 deg
    texts = len(gs.statustexts(2))
    far = home.latitude * 1e-7 + math.degrees(5000.0 / 6_378_137.0)
    ack = gs.command(2, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, math.nan, far, home.longitude * 1e-7, home.altitude * 1e-3)
    assert ack.result == M.MAV_RESULT_DENIED
    ack = gs.command(2, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, math.nan, math.nan, math.nan)
    assert ack.result == M.MAV_RESULT_DENIED
    gs.pump(0.3)
    said = gs.statustexts(2)[texts:]
    assert any("GF_MAX_HOR_DIST" in t for t in said) and any("finite" in t for t in said)
    assert gs.command(2, M.MAV_CMD_DO_SET_HOME, 1).result == M.MAV_RESULT_ACCEPTED  # back where it stands
    _, back = _request(gs, 2, M.MAV_CMD_GET_HOME_POSITION, kind="HOME_POSITION")
    assert back.latitude == home.latitude


def test_a_flight_reads_takeoff_in_air_landing_then_on_ground_and_arming_sends_the_home(gs) -> None:
    since = {kind: len(gs.by_type[kind]) for kind in ("EXTENDED_SYS_STATE", "HOME_POSITION")}
    gs.pump(1.1)  # one EXTENDED_SYS_STATE on the ground first
    assert gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    gs.pump(0.3)
    assert len(_from(gs, "HOME_POSITION", 1, since["HOME_POSITION"])) == 1  # told at arming, unasked
    assert gs.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0).result == M.MAV_RESULT_ACCEPTED
    gs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.get_srcSystem() == 1 and "takeoff complete" in m.text,
                20.0)
    gs.pump(1.5)
    assert gs.command(1, M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    landed = gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                         and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 40.0)
    assert landed is not None
    gs.pump(1.5)
    states = [m.landed_state for m in _from(gs, "EXTENDED_SYS_STATE", 1, since["EXTENDED_SYS_STATE"])]
    sequence = [s for k, s in enumerate(states) if k == 0 or states[k - 1] != s]
    assert sequence == [M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR,
                        M.MAV_LANDED_STATE_LANDING, M.MAV_LANDED_STATE_ON_GROUND]
