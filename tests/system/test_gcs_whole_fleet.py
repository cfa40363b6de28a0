"""``heli-gcs --all`` is the whole fleet: a vehicle that does not answer makes the command fail, naming it.

An idle fleet of four (router, world, leader, four heli-fcs; real time with a 60 s answer timeout, so
a stopped heli-fcs neither stalls nor ends the others) streams to two GCS ports: the watching ground
station of the test, and the one ``heli-gcs`` listens on, 14550 + K (``--port-offset K``).
``fleet4.toml`` is the fleet's file; ``fleet5.toml`` names a fifth follower that never runs. A
vehicle "slow to answer" is a heli-fcs held with SIGSTOP for the length of one command.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario, start_fleet
from gcs_tools.station.ground_station import GroundStation
from heliform.fleet import load_fleet
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink
FOLLOWERS = [1, 2, 3, 4]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    offset = random.randrange(0, 900)
    watch_port, port_offset = 23000 + offset, 10000 + offset
    cli_port = 14550 + port_offset
    ports = dict(clock="realtime", step_timeout_s=60.0, base_port=21000 + offset, zenoh_port=22000 + offset,
                 gcs_port=cli_port, api_base_port=26000 + offset, extra_gcs_endpoints=(f"udp:127.0.0.1:{watch_port}",))
    path = write_fleet_file(out / "fleet4.toml", str(idle_scenario(out / "idle4.toml", 4)), **ports)
    write_fleet_file(out / "fleet5.toml", str(idle_scenario(out / "idle5.toml", 5)), **ports)
    procs = FleetProcesses(out).__enter__()
    gs = GroundStation(listen=("127.0.0.1", watch_port))
    try:
        start_fleet(procs, load_fleet(path), path, ["--start", "ground"], [])
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (standby(gs) and 100 in gs.vehicles):
            gs.pump(0.2)
        assert standby(gs), "every follower up, plant link connected"
        fcs = {int(r.name[3:]): r.process for r in procs.records if r.name.startswith("fcs")}
        yield {"gs": gs, "out": out, "offset": port_offset, "fcs": fcs}
    finally:
        gs.close()
        procs.stop_all()


def standby(gs: GroundStation) -> bool:
    return all(s in gs.vehicles and gs.vehicles[s].heartbeat is not None
               and gs.vehicles[s].heartbeat.system_status == M.MAV_STATE_STANDBY for s in FOLLOWERS)


def heli_gcs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli.gcs", *args], capture_output=True, text=True,
                          timeout=60)


def armed(gs: GroundStation, seconds: float = 2.5) -> list[int]:
    """The followers armed after ``seconds`` more of telemetry (a heartbeat a second)."""
    gs.pump(seconds)
    return [s for s in FOLLOWERS if gs.vehicles[s].armed]


@contextmanager
def stopped(fleet, sysid: int):
    """Hold follower ``sysid``'s heli-fcs with SIGSTOP; let it go again (SIGCONT) and wait for its heartbeat."""
    pid = fleet["fcs"][sysid].pid
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(1.5)  # its last heartbeat is older than a period
        yield
    finally:
        os.kill(pid, signal.SIGCONT)
        fleet["gs"].pump(2.0)


def disarm_all(fleet) -> None:
    heli_gcs("--port-offset", str(fleet["offset"]), "disarm", "--all")
    assert armed(fleet["gs"]) == []


def test_arm_all_while_a_follower_is_stopped_sends_nothing_and_exits_3_naming_it(fleet) -> None:
    """No fleet file: the followers heard are 1, 3 and 4; 2 is a gap in 1..4, so it is missing."""
    with stopped(fleet, 2):
        run = heli_gcs("--listen", f"127.0.0.1:{14550 + fleet['offset']}", "arm", "--all")
        now_armed = armed(fleet["gs"], 1.5)
    assert run.returncode == 3, (run.stdout, run.stderr)
    assert "follower(s) 2 not heard" in run.stderr and "nothing sent" in run.stderr
    assert run.stdout == "" and now_armed == []


def test_arm_all_of_a_fleet_file_naming_a_fifth_follower_exits_3_naming_5_and_arms_none(fleet) -> None:
    run = heli_gcs("--fleet", str(fleet["out"] / "fleet5.toml"), "arm", "--all")
    assert run.returncode == 3, (run.stdout, run.stderr)
    assert "follower(s) 5 not heard within 5 s: nothing sent (--ids 1,2,3,4 commands the others)" in run.stderr
    assert armed(fleet["gs"]) == []


def test_the_fleet_file_finds_the_stopped_highest_follower_that_discovery_alone_cannot(fleet) -> None:
    with stopped(fleet, 4):
        run = heli_gcs("--fleet", str(fleet["out"] / "fleet4.toml"), "arm", "--all")
        assert armed(fleet["gs"], 1.5) == []
    assert run.returncode == 3 and "follower(s) 4 not heard" in run.stderr


def test_disarm_all_goes_to_the_followers_heard_and_still_exits_3_naming_the_missing(fleet) -> None:
    run = heli_gcs("--fleet", str(fleet["out"] / "fleet5.toml"), "disarm", "--all")
    assert run.returncode == 3, (run.stdout, run.stderr)
    assert [line.split(":")[0] for line in run.stdout.splitlines()] == [f"vehicle {s}" for s in FOLLOWERS]
    assert "follower(s) 5 not heard within 5 s: disarm went to 1, 2, 3, 4 only" in run.stderr


def test_ids_names_a_subset_which_alone_is_commanded(fleet) -> None:
    run = heli_gcs("--fleet", str(fleet["out"] / "fleet5.toml"), "arm", "--ids", "1,3")
    try:
        assert run.returncode == 0, (run.stdout, run.stderr)
        assert run.stdout.splitlines() == ["vehicle 1: ACCEPTED", "vehicle 3: ACCEPTED"]
        assert armed(fleet["gs"]) == [1, 3]
    finally:
        disarm_all(fleet)


def test_arm_all_with_the_whole_fleet_there_arms_all_four_through_the_port_offset(fleet) -> None:
    run = heli_gcs("--port-offset", str(fleet["offset"]), "arm", "--all")
    try:
        assert run.returncode == 0, (run.stdout, run.stderr)
        assert run.stdout.splitlines() == [f"vehicle {s}: ACCEPTED" for s in FOLLOWERS]
        assert armed(fleet["gs"]) == FOLLOWERS
    finally:
        disarm_all(fleet)


@pytest.mark.parametrize(("args", "message"), [
    (["--ids", "6"], "follower(s) 6 not in the fleet"),
    (["--id", "1,2"], "one system id"),
])
def test_ids_outside_the_fleet_file_are_a_usage_error(fleet, args: list[str], message: str) -> None:
    run = heli_gcs("--fleet", str(fleet["out"] / "fleet5.toml"), "arm", *args)
    assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr
