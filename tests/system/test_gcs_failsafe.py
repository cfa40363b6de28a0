"""The ground-station link-loss failsafe: the pure decision, and a vehicle in flight that loses its
ground station (real processes, lockstep at 1x, MAVLink on loopback)."""

from __future__ import annotations

import random
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcs.gcs_failsafe import GcsFailsafe
from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario, start_fleet
from heliform.fleet import load_fleet
from heliform.protocol import Mode
from heliform.px4_mode import custom_mode, mode_of_heartbeat
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink


@pytest.mark.parametrize(("events", "expected"), [
    # (now s, last heartbeat s, flying) -> decision; timeout 5 s throughout
    ([(10.0, 0.0, True)], [None]),  # never heard a ground station: nothing to lose
    ([(10.0, 6.0, True)], [None]),  # 4 s of silence
    ([(10.0, 4.0, True), (10.5, 4.0, True)], ["lost", None]),  # once per loss
    ([(10.0, 4.0, False)], [None]),  # on the ground or landing: no failsafe
    ([(10.0, 4.0, True), (11.0, 10.9, True), (20.0, 10.9, True)], ["lost", "regained", "lost"]),
    ([(10.0, 4.0, False), (10.1, 4.0, True)], [None, "lost"]),  # took off while the link was down
])
def test_the_failsafe_trips_once_per_loss_only_in_flight_and_only_after_a_ground_station_was_heard(
        events, expected) -> None:
    failsafe = GcsFailsafe()
    assert [failsafe.check(now, last, 5.0, flying) for now, last, flying in events] == expected


def test_a_vehicle_that_loses_its_ground_station_in_flight_lands_as_configured_and_says_so(tmp_path) -> None:
    offset = random.randrange(0, 900)
    ports = {"base_port": 18000 + offset, "zenoh_port": 19000 + offset, "gcs_port": 20000 + offset,
             "api_base_port": 23000 + offset}  # below the ephemeral range, apart from the other tests' ports
    scenario = idle_scenario(tmp_path / "idle1.toml", 1)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", str(scenario), name="fs", clock="lockstep", speed=1.0,
                                  **ports)
    gs = MavlinkRecorder(ports["gcs_port"])
    watcher = MavlinkRecorder(ports["api_base_port"] + 1)  # the vehicle streams to its API port too
    me = M.MAVLink(None, srcSystem=255, srcComponent=190)

    def beat() -> None:
        gs.sock.sendto(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(me),
                       gs.addresses[1])

    def mode_of(station: MavlinkRecorder) -> Mode | None:
        beats = [m for m in station.by_type["HEARTBEAT"] if m.get_srcSystem() == 1]
        return mode_of_heartbeat(beats[-1].custom_mode, beats[-1].base_mode) if beats else None

    with FleetProcesses(tmp_path) as procs:
        start_fleet(procs, load_fleet(fleet_path), fleet_path, ["--start", "ground"], [])
        # a heartbeat with STANDBY: the plant link is up (before it, arming is refused)
        assert gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                           and m.system_status == M.MAV_STATE_STANDBY, 90.0) is not None
        beat()
        for name, value in (("GCS_FS_ACT", 2.0), ("GCS_FS_TMO", 2.0), ("TKO_SPEED", 2.0)):
            gs.send(1, M.MAVLink_param_set_message(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
            echo = gs.wait_for(lambda m, n=name: m.get_type() == "PARAM_VALUE" and m.param_id == n, 5.0)
            assert echo is not None and echo.param_value == value
        assert gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert gs.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0).result == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 30
        while time.monotonic() < end and mode_of(gs) != Mode.HOLD:
            beat()
            gs.pump(0.5)
        assert mode_of(gs) == Mode.HOLD
        beat()
        silent_since = time.monotonic()
        gs.pump(0.1)
        landing = watcher.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                                   and m.custom_mode == custom_mode(Mode.LAND), 10.0)
        waited = time.monotonic() - silent_since
        assert landing is not None, "the vehicle did not land when its ground station went quiet"
        assert 2.0 <= waited < 3.5  # GCS_FS_TMO 2 s, checked every 0.1 s, heartbeats at 1 Hz
        assert "ground station link lost for 2 s: landing (GCS_FS_ACT 2)" in watcher.statustexts(1)
        beat()
        regained = watcher.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "regained" in m.text, 5.0)
        assert regained is not None and regained.text == "ground station link regained"
        watcher.pump(1.5)
        assert mode_of(watcher) == Mode.LAND  # the failsafe's choice stands until the pilot commands
    gs.close()
    watcher.close()
