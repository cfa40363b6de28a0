"""The SITL fleet as a ground station sees it: real processes, real MAVLink, real Zenoh, loopback.

An idle fleet (on the ground, disarmed, lockstep paced at 1x real time) is started once per
module: the router, the world, the virtual leader and four heli-fcs. The tests then talk to it
over UDP as QGroundControl would.
"""

from __future__ import annotations

import math
import random
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcs.params import PARAMS
from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from heliform.fleet import load_fleet
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink


def start_idle_fleet(out: Path, offset: int) -> tuple[FleetProcesses, Path]:
    fleet = write_fleet_file(out / "fleet.toml", "paper", clock="lockstep", speed=1.0, base_port=20000 + offset,
                             zenoh_port=21000 + offset, gcs_port=22000 + offset, api_base_port=23000 + offset,
                             on_timeout="fail", step_timeout_s=5.0)
    procs = FleetProcesses(out).__enter__()
    start_fleet(procs, load_fleet(fleet), fleet, ["--start", "ground"], [])
    return procs, fleet


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    out = tmp_path_factory.mktemp("idle")
    offset = random.randrange(0, 900)
    procs, fleet_path = start_idle_fleet(out, offset)
    gs = MavlinkRecorder(22000 + offset)
    state = {"gs": gs, "procs": procs, "out": out, "offset": offset, "fleet": fleet_path}
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not {1, 2, 3, 4, 100} <= set(gs.addresses):
            gs.pump(0.2)
        yield state
    finally:
        state["gs"].close()
        state["procs"].stop_all()


def heartbeats(gs: MavlinkRecorder, system_id: int) -> list:
    return [m for m in gs.by_type["HEARTBEAT"] if m.get_srcSystem() == system_id]


def test_every_vehicle_sends_a_helicopter_heartbeat_with_its_id(fleet) -> None:
    gs = fleet["gs"]
    def standby(sysid: int) -> bool:  # plant link up (STANDBY, not UNINIT), heard twice
        beats = heartbeats(gs, sysid)
        return len(beats) >= 2 and beats[-1].system_status == M.MAV_STATE_STANDBY

    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(standby(s) for s in (1, 2, 3, 4)):
        gs.pump(0.2)
    for sysid in (1, 2, 3, 4):
        beats = heartbeats(gs, sysid)
        assert len(beats) >= 2, f"vehicle {sysid}: {len(beats)} heartbeats"
        assert beats[-1].type == M.MAV_TYPE_HELICOPTER and beats[-1].autopilot == M.MAV_AUTOPILOT_PX4
        assert beats[-1].custom_mode == 4 << 16 | 1 << 24  # PX4 AUTO.READY (heliform.px4_mode)
        assert beats[-1].system_status == M.MAV_STATE_STANDBY
        assert not beats[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert heartbeats(gs, 100), "the virtual leader is addressable too"


def test_the_vehicles_telemetry_is_phased_so_they_do_not_all_send_after_the_same_state(fleet) -> None:
    # ATTITUDE (10 Hz) is stream 2: phase 2.5 ms x id + 2 ms (fcs.node.STREAM_PHASE_*); it goes
    # out after the first state at or after that, and states come at 0, 2, 4, 5, 6, 8 ms of every
    # 10 (the inner and outer ticks): 4.5 -> 5, 7.0 -> 8, 9.5 -> 10 ms past each 100 ms
    gs = fleet["gs"]
    start = len(gs.by_type["ATTITUDE"])

    def stamps_of(sysid: int) -> list[int]:
        return [m.time_boot_ms for m in gs.by_type["ATTITUDE"][start:] if m.get_srcSystem() == sysid][1:]

    # at least 1.5 wall s, and 9 ATTITUDE each (the heartbeat, on the wall clock, says STANDBY as soon as the
    # plant link is up: the world may have stepped only a little of simulated time yet)
    gs.pump(1.5)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and min(len(stamps_of(s)) for s in (1, 2, 3)) < 9:
        gs.pump(0.2)
    for sysid, offset_ms in ((1, 5), (2, 8), (3, 10)):
        stamps = stamps_of(sysid)
        assert len(stamps) >= 8, f"vehicle {sysid}: {len(stamps)} ATTITUDE"
        assert {t % 100 for t in stamps} == {offset_ms}, (sysid, stamps)
        assert set(np.diff(stamps)) == {100}, (sysid, stamps)


def test_parameter_list_returns_every_parameter_once_with_its_count(fleet) -> None:
    gs = fleet["gs"]
    seen_before = len(gs.by_type["PARAM_VALUE"])
    gs.send(2, M.MAVLink_param_request_list_message(2, 1))
    gs.pump(2.0)
    values = [m for m in gs.by_type["PARAM_VALUE"][seen_before:] if m.get_srcSystem() == 2]
    names = {m.param_id for m in values}
    assert len(names) == len(PARAMS)
    assert {m.param_count for m in values} == {len(PARAMS)}
    assert sorted(m.param_index for m in values) == list(range(len(PARAMS)))


def test_commands_get_one_ack_each_and_refusals_say_why(fleet) -> None:
    gs = fleet["gs"]
    ack = gs.command(3, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    assert ack.result == M.MAV_RESULT_DENIED  # not armed
    ack = gs.command(3, 31999)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    ack = gs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    for altitude in (-5.0, math.inf):  # NaN is the MAVLink "default" (TKO_ALT_M): it would take off
        ack = gs.command(3, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude)
        assert ack.result == M.MAV_RESULT_DENIED
    gs.pump(0.5)
    texts = gs.statustexts(3)
    assert any("not armed" in t for t in texts)
    assert any("not supported" in t for t in texts)
    assert any("positive number" in t for t in texts)
    ack = gs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED


def test_message_interval_sets_the_attitude_rate_on_the_link_clock(fleet) -> None:
    gs = fleet["gs"]
    ack = gs.command(4, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    start = len(gs.by_type["ATTITUDE"])
    gs.pump(2.0)
    stamps = [m.time_boot_ms for m in gs.by_type["ATTITUDE"][start:] if m.get_srcSystem() == 4]
    assert len(stamps) > 20
    assert np.median(np.diff(stamps)) == pytest.approx(20, abs=1)
    ack = gs.command(4, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 500)
    assert ack.result == M.MAV_RESULT_DENIED


def test_param_set_out_of_range_is_refused_and_the_value_kept(fleet) -> None:
    gs = fleet["gs"]
    gs.send(1, M.MAVLink_param_set_message(1, 1, b"OO_K2", -3.0, M.MAV_PARAM_TYPE_REAL32))
    reply = gs.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 1
                        and m.param_id == "OO_K2", 3.0)
    assert reply is not None and reply.param_value == pytest.approx(1.0)
    gs.pump(0.3)
    assert any("outside" in t for t in gs.statustexts(1))


def test_a_takeoff_speed_parameter_changes_the_climb_and_the_vehicle_takes_off_and_lands(fleet) -> None:
    gs = fleet["gs"]
    gs.send(1, M.MAVLink_param_set_message(1, 1, b"TKO_SPEED", 2.0, M.MAV_PARAM_TYPE_REAL32))
    reply = gs.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 1
                        and m.param_id == "TKO_SPEED", 3.0)
    assert reply.param_value == pytest.approx(2.0)
    for sysid in (1, 2):
        assert gs.command(sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert gs.command(sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0).result == M.MAV_RESULT_ACCEPTED
    start = len(gs.by_type["LOCAL_POSITION_NED"])
    gs.pump(9.0)
    samples = gs.by_type["LOCAL_POSITION_NED"][start:]
    climb = {s: max(-m.vz for m in samples if m.get_srcSystem() == s) for s in (1, 2)}
    height = {s: -[m.z for m in samples if m.get_srcSystem() == s][-1] for s in (1, 2)}
    assert climb[1] == pytest.approx(2.0, rel=0.15)
    assert climb[2] == pytest.approx(1.0, rel=0.15)
    assert height[1] == pytest.approx(6.0, abs=0.2)
    assert gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_DENIED  # airborne
    for sysid in (1, 2):
        assert gs.command(sysid, M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    # 6.5 m at a 0.7 m/s peak takes 17.4 s of simulated time, plus 1 s on the ground
    landed = gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                         and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 60.0)
    assert landed is not None, "vehicle 1 landed and disarmed itself"
    assert (fleet["out"] / "params" / "vehicle_1.json").read_text().count("TKO_SPEED") == 1


def test_mode_requests_in_px4_encoding_are_refused_with_the_mode_named_on_the_ground(fleet) -> None:
    gs = fleet["gs"]
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gs.command(3, M.MAV_CMD_DO_SET_MODE, custom, 5, 0).result == M.MAV_RESULT_UNSUPPORTED  # ACRO
    assert gs.command(3, M.MAV_CMD_DO_SET_MODE, custom, 4, 8).result == M.MAV_RESULT_UNSUPPORTED  # FOLLOW_TARGET
    assert gs.command(3, M.MAV_CMD_DO_SET_MODE, custom, 4, 3).result == M.MAV_RESULT_DENIED  # HOLD, not flying
    assert gs.command(3, M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_SAFE_RECOVERY).result == \
        M.MAV_RESULT_DENIED  # RTL, not flying
    assert gs.command(3, M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_ORBIT).result == M.MAV_RESULT_UNSUPPORTED
    gs.send(3, M.MAVLink_set_mode_message(3, custom, 4 << 16 | 3 << 24))  # SET_MODE HOLD: no ack, a text
    gs.pump(1.0)
    texts = gs.statustexts(3)
    assert "set mode ACRO: not a mode this vehicle flies" in texts
    assert "set mode AUTO.FOLLOW_TARGET: not a mode this vehicle flies" in texts
    assert texts.count("hold refused: not flying (take off first)") >= 2  # DO_SET_MODE and SET_MODE
    assert "return refused: not flying (on the ground)" in texts
    assert "set standard mode MAV_STANDARD_MODE_ORBIT: not a mode this vehicle flies" in texts
    beat = heartbeats(gs, 3)[-1]
    assert (beat.autopilot, beat.custom_mode) == (M.MAV_AUTOPILOT_PX4, 4 << 16 | 1 << 24)  # AUTO.READY


def test_return_to_launch_climbs_flies_home_lands_there_and_disarms(fleet) -> None:
    gs = fleet["gs"]
    home = [m for m in gs.by_type["LOCAL_POSITION_NED"] if m.get_srcSystem() == 4][-1]
    assert gs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert gs.command(4, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == M.MAV_RESULT_ACCEPTED
    gs.pump(6.0)
    target = (home.x + 4.0, home.y, -2.0)
    gs.send(4, M.MAVLink_set_position_target_local_ned_message(0, 4, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                               *target, 0, 0, 0, 0, 0, 0, 0, 0))
    gs.pump(8.0)  # 4 m at TKO_SPEED 1 m/s peak: 7.5 s
    start = len(gs.by_type["LOCAL_POSITION_NED"])
    states_from = len(gs.by_type["EXTENDED_SYS_STATE"])
    assert gs.command(4, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    landed = gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 4
                         and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 60.0)
    assert landed is not None, "vehicle 4 came home, landed and disarmed itself"
    gs.pump(1.5)  # one EXTENDED_SYS_STATE after the disarm
    states = [m.landed_state for m in gs.by_type["EXTENDED_SYS_STATE"][states_from:] if m.get_srcSystem() == 4]
    sequence = [s for k, s in enumerate(states) if k == 0 or states[k - 1] != s]
    # PX4's: LANDING from the start of the descent over home (its LAND setpoint), never IN_AIR again
    assert sequence == [M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_LANDING, M.MAV_LANDED_STATE_ON_GROUND]
    assert 4 << 16 | 5 << 24 in {m.custom_mode for m in heartbeats(gs, 4)}  # AUTO.RTL on the way
    track = [m for m in gs.by_type["LOCAL_POSITION_NED"][start:] if m.get_srcSystem() == 4]
    assert max(-m.z for m in track) == pytest.approx(5.0, abs=0.3)  # RTL_RETURN_ALT 5 m (it was at 2 m)
    assert math.hypot(track[-1].x - home.x, track[-1].y - home.y) < 0.5 and -track[-1].z < 0.1
    assert "landed at home: disarmed" in gs.statustexts(4)


def test_a_changed_parameter_survives_a_restart_of_the_fleet(fleet) -> None:
    """Runs after the takeoff test, which set TKO_SPEED = 2 on vehicle 1: stop every process,
    start the fleet again on the same folder, and read the parameter back over MAVLink."""
    fleet["procs"].stop_all()
    fleet["gs"].close()
    procs, _ = start_idle_fleet(fleet["out"], fleet["offset"])
    fleet["procs"] = procs  # the fixture's teardown stops these
    gs = MavlinkRecorder(22000 + fleet["offset"])
    fleet["gs"] = gs
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not {1, 2} <= set(gs.addresses):  # both are asked below
        gs.pump(0.2)
    gs.send(1, M.MAVLink_param_request_read_message(1, 1, b"TKO_SPEED", -1))
    reply = gs.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 1
                        and m.param_id == "TKO_SPEED", 5.0)
    assert reply is not None and reply.param_value == pytest.approx(2.0)
    gs.send(2, M.MAVLink_param_request_read_message(2, 1, b"TKO_SPEED", -1))
    other = gs.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 2
                        and m.param_id == "TKO_SPEED", 5.0)
    assert other is not None and other.param_value == pytest.approx(1.0)  # per vehicle
