"""heli-gcs against an idle fleet of four: real processes, real MAVLink (heliform dialect), loopback.

The fleet (router, world, leader, four heli-fcs; lockstep at 1x real time) streams to two GCS
ports: one for the ground station of the test (:class:`gcs_tools.station.ground_station.GroundStation`,
which watches), one for the ``heli-gcs`` subprocesses under test. Tests run in file order: the
refusals on the ground first, then takeoff, formations, a shape change and the leader's circle.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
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
    out = tmp_path_factory.mktemp("gcs")
    offset = random.randrange(0, 900)
    watch_port, cli_port = 26000 + offset, 27000 + offset
    scenario = idle_scenario(out / "idle4.toml", 4)
    path = write_fleet_file(out / "fleet.toml", str(scenario), clock="lockstep", speed=1.0, base_port=24000 + offset,
                            zenoh_port=25000 + offset, gcs_port=watch_port, api_base_port=28000 + offset,
                            on_timeout="fail", step_timeout_s=5.0)
    text = path.read_text().replace(f'endpoints = ["udp:127.0.0.1:{watch_port}"]',
                                    f'endpoints = ["udp:127.0.0.1:{watch_port}", "udp:127.0.0.1:{cli_port}"]')
    path.write_text(text)
    procs = FleetProcesses(out).__enter__()
    gs = GroundStation(listen=("127.0.0.1", watch_port))
    try:
        start_fleet(procs, load_fleet(path), path, ["--start", "ground"], [])

        def standby() -> bool:
            return all(s in gs.vehicles and gs.vehicles[s].heartbeat is not None
                       and gs.vehicles[s].heartbeat.system_status == M.MAV_STATE_STANDBY for s in FOLLOWERS)

        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (standby() and 100 in gs.vehicles):
            gs.pump(0.2)
        assert standby(), "every follower up, plant link connected"
        yield {"gs": gs, "cli_port": cli_port, "out": out}
    finally:
        gs.close()
        procs.stop_all()


def heli_gcs(fleet, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "gcs_tools.cli.gcs", "--listen", f"127.0.0.1:{fleet['cli_port']}", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def watch(gs: GroundStation, seconds: float) -> None:
    gs.pump(seconds)


def formation_of(gs: GroundStation, sysid: int):
    return gs.vehicles[sysid].formation


def test_heli_gcs_status_once_json_lists_four_followers_and_the_leader_with_their_fields(fleet) -> None:
    run = heli_gcs(fleet, "status", "--once", "--json")
    assert run.returncode == 0, run.stderr
    rows = json.loads(run.stdout)
    followers = [r for r in rows if r["kind"] == "follower"]
    assert [r["id"] for r in followers] == FOLLOWERS
    assert [r["id"] for r in rows if r["kind"] == "leader"] == [100]
    for r in followers:
        assert r["mode"] == "STANDBY" and r["armed"] is False
        assert r["position_ned_m"][2] == pytest.approx(0.0, abs=0.05)  # on the ground
        assert r["formation_id"] == 0
        assert r["formation_error_m"] == pytest.approx(10.0, abs=0.1)  # 10 m below its slot
        assert r["link"]["lost"] is False
        assert isinstance(r["neighbours"], int) and isinstance(r["loop_overruns"], int)
    assert [r["neighbours"] for r in followers] == [0, 0, 1, 1]  # the idle fleet's tree
    assert [r["leader_link"] for r in followers] == [True, True, False, False]


@pytest.mark.skipif(shutil.which("mavproxy.py") is None and not os.environ.get("CI"),
                    reason="MAVProxy not installed (pip install -e '.[interop]'); under CI it must be")
def test_mavproxy_lists_every_vehicle_and_arms_and_disarms_one(fleet, tmp_path) -> None:
    """A standard ground station sees the fleet: MAVProxy, driven through its standard input."""
    script = "sleep 6; echo 'vehicle 2'; sleep 1; echo 'arm throttle'; sleep 3; echo disarm; sleep 3; echo exit"
    mavproxy = subprocess.Popen([shutil.which("mavproxy.py"), f"--master=udpin:127.0.0.1:{fleet['cli_port']}"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                cwd=tmp_path)
    feeder = subprocess.Popen(["sh", "-c", script], stdout=mavproxy.stdin)
    gs = fleet["gs"]
    armed_seen = False
    deadline = time.monotonic() + 40
    fed = None  # when the script ended: MAVProxy has 3 s more to answer its last command and exit
    while mavproxy.poll() is None and time.monotonic() < (deadline if fed is None else min(deadline, fed + 3.0)):
        gs.pump(0.2)
        armed_seen |= gs.vehicles[2].armed
        if fed is None and feeder.poll() is not None:
            fed = time.monotonic()
    feeder.wait(5)
    if mavproxy.poll() is None:
        mavproxy.kill()
    output = mavproxy.communicate(timeout=10)[0]
    for sysid in (*FOLLOWERS, 100):
        assert f"Detected vehicle {sysid}:1" in output
    assert output.count("COMPONENT_ARM_DISARM: ACCEPTED") == 2
    assert armed_seen and not gs.vehicles[2].armed


def test_the_formation_status_stream_arrives_at_4_hz_of_link_time_and_its_rate_can_be_changed(fleet) -> None:
    gs = fleet["gs"]
    stamps: dict[int, list[int]] = {1: [], 2: []}

    def record(msg) -> None:
        if msg.get_type() == "HELIFORM_FORMATION_STATUS" and msg.get_srcSystem() in stamps:
            stamps[msg.get_srcSystem()].append(msg.time_usec)

    def collect(sysid: int, count: int) -> list[int]:  # on the link clock, however fast the fleet runs
        stamps[sysid].clear()
        deadline = time.monotonic() + 20.0
        while len(stamps[sysid]) < count and time.monotonic() < deadline:
            gs.pump(0.1)
        return stamps[sysid]

    gs.listeners.append(record)
    try:
        assert np.median(np.diff(collect(1, 8))) == 250_000
        (answer,) = gs.action.command([2], M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS,
                                      50_000)
        assert answer.accepted
        assert np.median(np.diff(collect(2, 20))) == 50_000
        (answer,) = gs.action.command([2], M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS,
                                      0)
        assert answer.accepted
    finally:
        gs.listeners.remove(record)


def test_a_command_refused_by_a_vehicle_prints_its_reason_and_exits_1(fleet) -> None:
    run = heli_gcs(fleet, "takeoff", "--alt", "5", "--id", "1")
    assert run.returncode == 1
    assert "vehicle 1: DENIED: takeoff refused: not armed" in run.stdout


def test_a_formation_with_duplicate_slots_is_refused_by_every_vehicle_and_nothing_changes(fleet) -> None:
    gs = fleet["gs"]
    slots = np.array([[0.0, -4.0, 0.0], [0.0, 4.0, 0.0], [0.0, 4.2, 0.0], [-4.0, 0.0, 0.0]])
    masks, links = [0, 0, 1, 2], [True, True, False, False]
    activation = gs.link_time_us() + 2_000_000
    answers = gs.formation.set(FOLLOWERS, slots, masks, links, activation, 3.0, formation_id=500)
    assert [a.accepted for a in answers] == [False] * 4
    assert {a.reason for a in answers} == {M.HELIFORM_FORMATION_REASON_DUPLICATE_SLOTS}
    assert {a.detail for a in answers} == {0b0110}  # vehicles 2 and 3
    assert all("closer than 0.5 m" in a.text for a in answers), [a.text for a in answers]
    watch(gs, 0.6)
    for sysid in FOLLOWERS:
        status = formation_of(gs, sysid)
        assert status.formation_id == 0 and status.pending_id == 0


def test_a_graph_with_an_unreachable_follower_is_refused_by_every_vehicle_with_its_reason(fleet, tmp_path) -> None:
    graph = tmp_path / "broken.toml"  # 3 and 4 hear only each other: unreachable from the leader
    graph.write_text("[graph]\nadjacency = [[0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]]\n"
                     "leader = [1, 0, 0, 0]\n")
    local = heli_gcs(fleet, "formation", "set", "--shape", "line", "--graph", str(graph))
    assert local.returncode == 2 and "cannot be reached from the leader" in local.stderr
    run = heli_gcs(fleet, "formation", "set", "--shape", "line", "--graph", str(graph), "--no-check")
    assert run.returncode == 1
    for sysid in FOLLOWERS:
        assert f"vehicle {sysid}: DENIED: NO_SPANNING_TREE: " in run.stdout
    assert "vehicles 3, 4 unreachable from the leader" in run.stdout
    gs = fleet["gs"]
    watch(gs, 0.6)
    for sysid in FOLLOWERS:
        status = formation_of(gs, sysid)
        assert status.formation_id == 0 and status.pending_id == 0 and status.in_neighbours == [0, 0, 1, 2][sysid - 1]


def test_a_client_written_from_the_protocol_document_alone_sets_a_formation(fleet) -> None:
    """Raw UDP and the generated dialect classes, following docs/protocol.md "Sequence" step by step:
    the same slots as now (read from the status stream), the graph changed to a chain."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", fleet["cli_port"]))
    sock.settimeout(0.05)
    me, parser = M.MAVLink(None, srcSystem=254, srcComponent=190), M.MAVLink(None)
    addresses: dict[int, tuple[str, int]] = {}
    status: dict[int, object] = {}
    acks: dict[int, object] = {}

    def receive(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, address = sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in parser.parse_buffer(data) or []:
                addresses[msg.get_srcSystem()] = address
                if msg.get_type() == "HELIFORM_FORMATION_STATUS":
                    status[msg.get_srcSystem()] = msg
                elif msg.get_type() == "HELIFORM_FORMATION_ACK" and msg.formation_id == 77:
                    acks[msg.get_srcSystem()] = msg

    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not set(FOLLOWERS) <= set(status):
            receive(0.2)
        slots = [(status[v].slot_north, status[v].slot_east, status[v].slot_down) for v in FOLLOWERS]
        chain = [(0, 1), (0b0001, 0), (0b0010, 0), (0b0100, 0)]  # (in_neighbours, leader_link)
        activation = max(s.time_usec for s in status.values()) + 1_500_000
        for target in FOLLOWERS:
            for vid in FOLLOWERS:
                row = M.MAVLink_heliform_formation_slot_message(target, 1, 77, vid, 4, *slots[vid - 1], *chain[vid - 1])
                sock.sendto(row.pack(me), addresses[target])
            commit = M.MAVLink_heliform_formation_commit_message(target, 1, 77, 4, 100, activation, 2.0)
            sock.sendto(commit.pack(me), addresses[target])
        receive(0.5)
        assert sorted(acks) == FOLLOWERS
        for ack in acks.values():
            assert (ack.result, ack.reason, ack.op) == (M.MAV_RESULT_ACCEPTED, 0, M.HELIFORM_FORMATION_OP_COMMIT)
            assert ack.activation_time_usec == activation and ack.target_system == 254
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not all(status[v].formation_id == 77 for v in FOLLOWERS):
            receive(0.2)
        for v in FOLLOWERS:
            assert status[v].formation_id == 77 and status[v].time_usec >= activation
            assert (status[v].in_neighbours, status[v].leader_link) == chain[v - 1]
    finally:
        sock.close()


def test_arm_and_takeoff_through_heli_gcs_reach_10_m_within_10_s(fleet) -> None:
    assert heli_gcs(fleet, "param", "set", "TKO_SPEED", "3", "--all").returncode == 0
    assert heli_gcs(fleet, "arm", "--all").returncode == 0
    gs = fleet["gs"]
    ground = {s: np.array(gs.vehicles[s].position_ned_m) for s in FOLLOWERS}
    run = heli_gcs(fleet, "takeoff", "--alt", "10", "--all")
    assert run.returncode == 0 and run.stdout.count("ACCEPTED") == 4
    start = gs.link_time_us()
    # 10 m at a 3 m/s peak: 6.25 s of simulated time
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and gs.link_time_us() - start < 10_000_000:
        gs.pump(0.2)
    for sysid in FOLLOWERS:
        v = gs.vehicles[sysid]
        assert -v.position_ned_m[2] == pytest.approx(10.0, abs=0.15), sysid
        assert v.position_ned_m[0:2] == pytest.approx(ground[sysid][0:2], abs=0.1)  # straight up, whatever the slot
        assert v.mode == "HOLD" and v.armed


def test_formation_set_wedge_is_acknowledged_by_every_vehicle_and_the_error_converges(fleet) -> None:
    gs = fleet["gs"]
    assert heli_gcs(fleet, "mode", "FORMATION", "--all").returncode == 0
    gs.pump(1.0)  # the vehicles hover over their slots: entering FORMATION moves nothing
    assert max(formation_of(gs, s).formation_error for s in FOLLOWERS) < 0.1
    run = heli_gcs(fleet, "formation", "set", "--shape", "wedge", "--spacing", "4", "--at", "+1", "--transition", "4")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "accepted by all 4 followers" in run.stdout
    fid = int(run.stdout.split("formation ")[1].split()[0])
    start = gs.link_time_us()
    worst = 0.0
    while gs.link_time_us() - start < 8_000_000:
        gs.pump(0.25)
        worst = max(worst, *(formation_of(gs, s).formation_error for s in FOLLOWERS))
    for k, sysid in enumerate(FOLLOWERS):
        status = formation_of(gs, sysid)
        assert status.formation_id == fid
        assert status.formation_error < 0.1, (sysid, status.formation_error)
        rank = k // 2 + 1
        assert [status.slot_north, status.slot_east] == pytest.approx([-4 * rank, (-1) ** (k + 1) * 4 * rank])
        assert status.mode == 4
    # the slots moved smoothly (quintic over 4 s, up to 8.2 m: 3.9 m/s peak) and the vehicles followed
    # them on the chain graph the previous test put in force (measured: 0.77 m at worst)
    assert worst < 1.2
    run = heli_gcs(fleet, "status", "--once", "--json")
    rows = [r for r in json.loads(run.stdout) if r["kind"] == "follower"]
    assert all(r["formation_error_m"] < 0.1 for r in rows)


def test_a_shape_change_mid_flight_and_a_leader_circle_keep_the_formation(fleet) -> None:
    gs = fleet["gs"]
    run = heli_gcs(fleet, "formation", "set", "--shape", "square", "--spacing", "5", "--graph", "star",
                   "--at", "+1", "--transition", "3")
    assert run.returncode == 0, run.stdout + run.stderr
    run = heli_gcs(fleet, "leader", "circle", "--radius", "6", "--speed", "1", "--ramp", "3")
    assert run.returncode == 0 and "vehicle 100: ACCEPTED" in run.stdout
    start_leader = list(gs.vehicles[100].position_ned_m)
    start = gs.link_time_us()
    while gs.link_time_us() - start < 8_000_000:
        gs.pump(0.25)
    moved = np.linalg.norm(np.subtract(gs.vehicles[100].position_ned_m, start_leader))
    assert moved > 2.0
    for sysid in FOLLOWERS:
        status = formation_of(gs, sysid)
        assert status.leader_link == 1 and status.neighbours == 0  # the star graph is in force
        assert status.formation_error < 0.3, (sysid, status.formation_error)


def test_heli_gcs_says_the_fleet_is_unreachable_and_exits_3(tmp_path: Path) -> None:
    port = 29000 + random.randrange(0, 900)
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli.gcs", "--listen", f"127.0.0.1:{port}", "--wait", "0.5",
                          "arm", "--all"], capture_output=True, text=True, timeout=30)
    assert run.returncode == 3 and "fleet unreachable" in run.stderr


def test_leader_path_uploads_a_mission_and_the_leader_reports_every_waypoint(fleet, tmp_path) -> None:
    gs = fleet["gs"]
    path = tmp_path / "path.toml"
    p = [round(float(v), 2) for v in gs.vehicles[100].position_ned_m]
    path.write_text(f"[path]\nspeed_mps = 2.0\nwaypoints_ned_m = [[{p[0] + 2}, {p[1]}, -10.0]]\n")
    moving = heli_gcs(fleet, "leader", "path", str(path))  # the leader is still on its circle
    assert moving.returncode == 1 and "TEMPORARILY_REJECTED: mission start refused: leader moving" in moving.stdout
    gs.pump(0.5)  # drain what arrived while heli-gcs ran: the leader's position now
    stop = heli_gcs(fleet, "leader", "goto", "--", *(str(round(float(v), 2)) for v in gs.vehicles[100].position_ned_m))
    assert stop.returncode == 0, stop.stdout + stop.stderr
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and np.linalg.norm(gs.vehicles[100].velocity_ned_mps) > 0.01:
        gs.pump(0.2)
    p = [round(float(v), 2) for v in gs.vehicles[100].position_ned_m]
    points = [[p[0] + 2.0, p[1], -10.0], [p[0] + 2.0, p[1] + 2.0, -10.0]]
    path.write_text(f"[path]\nspeed_mps = 2.0\nwaypoints_ned_m = {points}\n")
    run = heli_gcs(fleet, "leader", "path", str(path))
    assert run.returncode == 0, run.stdout + run.stderr
    assert "waypoint 1/2 reached" in run.stdout and "waypoint 2/2 reached" in run.stdout
    gs.pump(0.3)
    assert np.linalg.norm(np.subtract(gs.vehicles[100].position_ned_m, points[-1])) < 0.01
    bad = tmp_path / "bad.toml"
    bad.write_text("[path]\nspeed_mps = -1\nwaypoints_ned_m = [[0, 0, -10]]\n")
    run = heli_gcs(fleet, "leader", "path", str(bad))
    assert run.returncode == 2 and f"{bad}:2: path.speed_mps" in run.stderr
