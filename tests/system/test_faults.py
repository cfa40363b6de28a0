"""Process faults in a flying fleet (issue 9): real processes on loopback, lockstep, the paper
scenario with its graph (leader -> 1, 1 -> 2, 1 -> 3, 3 -> 4, leader -> 4; docs/theory.md).

- a heli-fcs killed with SIGKILL mid-formation and restarted: the world takes it back, it comes
  up disarmed where its helicopter fell, its out-neighbour keeps it out of the graph until it
  flies in FORMATION again, and then the whole fleet is back in formation;
- the Zenoh router killed and restarted: every vehicle holds while the leader is unreachable and
  resumes the formation when the router is back;
- logs and telemetry logs after SIGKILL of each kind of process are complete and readable.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import sim_time, start_fleet
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.tlog import read_tlog
from gcs_tools.sim.world_record import recording_from_world
from heliform.fleet import load_fleet
from heliform.protocol import Mode
from heliform.px4_mode import ENCODING, custom_mode
from tests.support import ROOT, fleet_ports
from tests.support.fleet_logs import wait_log, wait_sim_time
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink

# fault injection takes minutes of fleets: a tier of its own (`-m faults`), a CI step of its own
pytestmark = pytest.mark.faults



def test_a_killed_and_restarted_flight_controller_rejoins_disarmed_and_the_fleet_reforms(tmp_path: Path) -> None:
    ports = fleet_ports()
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", speed=2.0, on_timeout="drop",
                                  step_timeout_s=1.0, **ports)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    gs = MavlinkRecorder(ports["gcs_port"])
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "45", "--record", str(record)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        wait_sim_time(world, 7.0, gs)  # formed (the error is under 0.02 m from 5.5 s)
        os.killpg(next(r for r in procs.records if r.name == "fcs3").process.pid, signal.SIGKILL)
        wait_log(world, "vehicle 3 dropped", 10, pump=gs)
        fcs4 = next(r for r in procs.records if r.name == "fcs4")
        wait_log(fcs4, "follower(s) 3 lost: flying the remaining graph", 10, pump=gs)

        restarted = procs.start("fcs3-restarted", ["-m", "fcs.cli", "--config", str(fleet_path), "--id", "3"])
        wait_log(world, "vehicle 3 rejoined", 30, pump=gs)
        standby = gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 3
                              and m.system_status == M.MAV_STATE_STANDBY and not m.base_mode & 128, 30)
        assert standby is not None, "the restarted heli-fcs is not up disarmed in STANDBY"
        gs.pump(2.0)  # 4 s of link time on the ground, alive and publishing
        assert "every follower is back" not in fcs4.log_path.read_text(), "taken back while on the ground"

        gs.send(3, M.MAVLink_param_set_message(3, 1, b"TKO_SPEED", 3.0, M.MAV_PARAM_TYPE_REAL32))
        echo = gs.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 3
                           and m.param_id == "TKO_SPEED", 5.0)
        assert echo is not None and echo.param_value == 3.0
        assert gs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert gs.command(3, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 13.0).result == M.MAV_RESULT_ACCEPTED
        hold = gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 3
                           and m.custom_mode == custom_mode(Mode.HOLD), 60)
        assert hold is not None, "the restarted vehicle did not reach HOLD after its takeoff"
        assert "every follower is back" not in fcs4.log_path.read_text(), "taken back while holding after takeoff"
        ack = gs.command(3, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *ENCODING[Mode.FORMATION])
        assert ack.result == M.MAV_RESULT_ACCEPTED
        wait_log(fcs4, "every follower is back: flying the full graph", 20, pump=gs)
        back_at = sim_time(world.log_path)
        wait_sim_time(world, back_at + 12.0, gs)  # then stopped (SIGTERM): the world writes its record
        procs.stop(world)
        assert world.process.returncode == 0, world.log_path.read_text()[-2000:]
    assert "vehicle 3 rejoined" in world.log_path.read_text()
    assert restarted.log_path.exists()
    rec = recording_from_world(fleet, record)
    errors = formation_errors(rec)
    assert rec.t[-1] > back_at + 5.0, f"back at t = {back_at} s, the run ended at {rec.t[-1]} s"
    late = rec.t > rec.t[-1] - 3.0
    assert errors[late].max() < 0.05, errors[late].max(axis=0)  # all four in formation again
    while_out = (rec.t > 9.0) & (rec.t < back_at)
    survivors = [0, 1, 3]
    assert errors[while_out][:, survivors].max() < 0.05, errors[while_out][:, survivors].max(axis=0)
    assert np.isfinite(errors).all()


def test_after_a_router_restart_every_vehicle_that_held_resumes_the_formation(tmp_path: Path) -> None:
    ports = fleet_ports()
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", speed=2.0, on_timeout="fail",
                                  step_timeout_s=5.0, **ports)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    endpoint = fleet.zenoh_router_listen[0]
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "30", "--record", str(record)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        wait_sim_time(world, 7.0)
        router = next(r for r in procs.records if r.name == "router")
        followers = [r for r in procs.records if r.name in ("fcs1", "fcs2", "fcs3", "fcs4")]
        before = [len(r.log_path.read_text(errors="replace")) for r in followers]
        os.killpg(router.process.pid, signal.SIGKILL)
        killed_at = sim_time(world.log_path)
        for r, since in zip(followers, before, strict=True):
            # which loss a vehicle hears of first (the leader's or a follower's liveliness) is a race
            wait_log(r, ": holding", 10, since=since)
        time.sleep(1.0)
        again = procs.start("router-restarted", ["-m", "gcs_tools.fleet.router", "--listen", endpoint])
        procs.wait_for_line(again, "ready: zenoh router", 30.0)
        waits = [wait_log(r, "formation resumed", 20) for r in followers]
        resumed_at = sim_time(world.log_path)
        assert world.process.wait(120) == 0, world.log_path.read_text()[-2000:]
    assert max(waits) < 5.0, f"wall s from the router's ready line to each vehicle's resumption: {waits}"
    rec = recording_from_world(fleet, record)
    errors = formation_errors(rec)
    assert rec.t[-1] > resumed_at + 8.0
    assert errors[(rec.t > 6.0) & (rec.t < killed_at)].max() < 0.02  # formed before the kill
    assert errors[rec.t > rec.t[-1] - 3.0].max() < 0.05, errors[rec.t > rec.t[-1] - 3.0].max(axis=0)


def _pids_of_run(run_dir: Path, router: str = "") -> dict[int, str]:
    """Processes whose command line names this run's directory (or, given, its router's listen
    endpoint): pid -> command line."""
    found = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if (str(run_dir) in cmd or (router and f"--listen {router} " in cmd)) and int(entry) != os.getpid():
                found[int(entry)] = cmd
    return found


_ROLE = {  # the process to kill, found by its command line
    "world": "sitl.cli serve", "fcs2": "--id 2", "leader": "--leader", "router": "gcs_tools.fleet.router",
    "tlog": "gcs_tools.fleet.hub", "launcher": "gcs_tools.cli.fleet up",
}


@pytest.mark.parametrize("victim", list(_ROLE))
def test_after_a_sigkill_of_any_one_process_every_log_is_complete_and_readable(tmp_path: Path, victim: str) -> None:
    out = tmp_path / "run"
    offset = 3200 + 20 * list(_ROLE).index(victim) + random.randrange(0, 10)
    router = f"tcp/127.0.0.1:{7447 + offset}"

    def running() -> dict[int, str]:
        return _pids_of_run(out, router)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--scenario", "paper", "--out", str(out),
         # paced at 1x, so the kill lands mid-run: the first progress line comes 2 wall seconds in, and
         # as fast as possible the run could reach its end before the kill
         "--duration", "5", "--speed", "1", "--port-offset", str(offset), "--no-plots"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        world_log = out / "logs" / "world.log"
        end = time.monotonic() + 120
        while not (world_log.exists() and re.search(r"t = [1-9][\d.]* s", world_log.read_text())):
            assert time.monotonic() < end and launcher.poll() is None, launcher.stdout.read() if launcher.poll() else ""
            time.sleep(0.05)
        pids = [pid for pid, cmd in running().items() if _ROLE[victim] in cmd]
        if victim == "launcher":
            pids = [launcher.pid]
        assert len(pids) == 1, running()
        os.kill(pids[0], signal.SIGKILL)
        launcher.wait(120)
        end = time.monotonic() + 10
        while running() and time.monotonic() < end:
            time.sleep(0.1)
        assert not running(), f"left running: {running()}"
    finally:
        for pid in running():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if launcher.poll() is None:
            launcher.kill()
    logs = sorted((out / "logs").glob("*.log"))
    assert {p.stem for p in logs} >= {"world", "router", "tlog", "leader", "fcs1", "fcs2", "fcs3", "fcs4"}
    for path in logs:
        text = path.read_text()
        assert text and text.endswith("\n"), f"{path.name} ends in a torn line: {text[-200:]!r}"
    assert re.search(r"t = [1-9][\d.]* s", (out / "logs" / "world.log").read_text())
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert len(tlogs) >= 5, [p.name for p in tlogs]  # four followers and the leader at least
    for path in tlogs:
        assert sum(1 for _ in read_tlog(path)) > 0, f"{path.name} has no readable frame"
    if victim == "world":  # every vehicle says it lost its plant link
        for name in ("fcs1", "fcs2", "fcs3", "fcs4", "leader"):
            assert "plant link lost" in (out / "logs" / f"{name}.log").read_text(), name
    if victim != "launcher":
        report = json.loads((out / "report.json").read_text())
        if victim in ("router", "tlog"):  # the fleet flies on without it
            assert report["ended_by"] == "duration", report["ended_by"]
        else:
            assert report["ended_by"] != "duration", report["ended_by"]


def _hostile_chunks(rng: random.Random, mav, t_us: int) -> list[bytes]:
    """What a broken or hostile world might send before the state of ``t_us``."""
    from heliform.hil import encode_odometry

    good = encode_odometry(mav, t_us, [0.0] * 12)
    nan_state = [0.0] * 12
    nan_state[rng.choice([0, 1, 2, 3, 4, 5, 9, 10, 11])] = rng.choice([math.nan, math.inf, -math.inf])
    flipped = bytearray(good)
    flipped[rng.randrange(10, len(flipped))] ^= 1 << rng.randrange(8)
    return [
        rng.randbytes(rng.randrange(1, 300)),                        # noise
        good[: rng.randrange(1, len(good) - 1)],                      # a torn frame (then the next one)
        bytes(flipped),                                               # a bad CRC
        bytes([0xFD, 255, 0, 0, 7, 250, 1, 0x39, 0x30, 0x00]) + rng.randbytes(40),  # claims 255 bytes, unknown id
        encode_odometry(mav, t_us, nan_state),                        # a well-formed state with NaN or inf
        b"".join(encode_odometry(mav, t_us - 2000 * rng.randrange(1, 50), [0.0] * 12)
                 for _ in range(3)) if t_us > 100_000 else b"",      # states from the past
    ]


def encode_odometry_at(mav, t_us: int) -> bytes:
    """A good state: level, at rest on the ground at home."""
    from heliform.hil import encode_odometry

    return encode_odometry(mav, t_us, [0.0] * 12)


def test_a_flight_controller_fed_hostile_bytes_on_its_plant_link_answers_every_good_state_and_counts_the_rest(
        tmp_path: Path) -> None:
    from fcs.neighbours import NeighbourLink
    from gcs_tools.fleet.router import start_router
    from gcs_tools.fleet.up import idle_scenario
    from heliform.link.counters import LinkCounters
    from heliform.link.frames import FrameReader

    ports = fleet_ports()
    scenario = idle_scenario(tmp_path / "idle1.toml", 1)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", str(scenario), name="hostile", **ports)
    fleet = load_fleet(fleet_path)
    rng = random.Random(11)
    mav = mavlink.MAVLink(None, 250, 1)
    listener = socket.create_server(("127.0.0.1", fleet.plant_port(1)))
    gs = MavlinkRecorder(ports["gcs_port"])
    with start_router(fleet.zenoh_router_listen), FleetProcesses(tmp_path) as procs, \
            NeighbourLink(fleet.leader_system_id, fleet) as leader:
        fcs = procs.start("fcs1", ["-m", "fcs.cli", "--config", str(fleet_path), "--id", "1"])
        # the plant link is down until the whole fleet is subscribed: arming is refused, and says why
        assert gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 60) is not None
        ack = gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED
        gs.pump(0.3)
        assert any("plant link" in text for text in gs.statustexts(1)), gs.statustexts(1)
        beat = [m for m in gs.by_type["HEARTBEAT"] if m.get_srcSystem() == 1][-1]
        assert not beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        leader.announce()  # now the vehicle connects to the plant link
        listener.settimeout(60)
        world, _ = listener.accept()
        world.settimeout(5.0)
        world.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as the world does (no Nagle delay)
        reader = FrameReader(LinkCounters())
        answers: list[int] = []
        for k in range(1, 1501):  # 3 s of link time at the inner rate
            t_us = 2000 * k
            for chunk in rng.sample(_hostile_chunks(rng, mav, t_us), 3):
                world.sendall(chunk)
            world.sendall(encode_odometry_at(mav, t_us))
            while not answers or answers[-1] < t_us:
                data = world.recv(65536)
                assert data, f"the flight controller closed the link at t = {t_us} us:\n{fcs.log_path.read_text()}"
                answers += [struct.unpack_from("<Q", payload)[0] for msgid, _, _, payload in reader.feed(data)
                            if msgid == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS]
            if k % 100 == 0:
                gs.pump(0.0)
        assert fcs.process.poll() is None
        gs.pump(1.0)
        world.close()
    listener.close()
    good = [t for t in answers if t % 2000 == 0]
    assert good[-1000:] == [2000 * k for k in range(501, 1501)]  # every good state answered, once, in order
    assert len(set(answers)) == len(answers)
    status = [m for m in gs.by_type["SYS_STATUS"] if m.get_srcSystem() == 1]
    assert status, "no SYS_STATUS from the vehicle"
    assert status[-1].errors_comm >= 1000, status[-1].errors_comm  # the bad chunks, counted


def test_floods_on_a_vehicles_gcs_port_and_on_a_neighbours_zenoh_key_leave_the_formation_flying(
        tmp_path: Path) -> None:
    """Vehicle 2's GCS socket gets datagrams as fast as one thread sends them (garbage, and
    heartbeats of a stranger); vehicle 1's state key gets a stream of random payloads from a
    rogue Zenoh session (no access control: the decoder refuses them). 2 hears 1."""
    import threading

    import zenoh

    from fcs.neighbours import vehicle_key, zenoh_config

    ports = fleet_ports()
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", speed=1.0, on_timeout="fail",
                                  step_timeout_s=2.0, **ports)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    gs = MavlinkRecorder(ports["gcs_port"])
    sent = {"gcs": 0, "zenoh": 0}
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "16", "--record", str(record)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        wait_sim_time(world, 7.0, gs)
        target = gs.addresses[2]
        stop = threading.Event()

        def gcs_flood() -> None:
            rng = random.Random(3)
            stranger = M.MAVLink(None, srcSystem=77, srcComponent=1)
            beat = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(stranger)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                while not stop.is_set():
                    s.sendto(rng.randbytes(rng.randrange(1, 400)) if sent["gcs"] % 2 else beat, target)
                    sent["gcs"] += 1

        def zenoh_flood() -> None:
            rng = random.Random(4)
            with zenoh.open(zenoh_config("client", connect=fleet.zenoh_connect)) as rogue:
                publisher = rogue.declare_publisher(vehicle_key(fleet.key_prefix(), 1))
                while not stop.is_set():
                    publisher.put(rng.randbytes(rng.choice([8, 92, 92, 300])))
                    sent["zenoh"] += 1
                    time.sleep(0.0005)

        flooders = [threading.Thread(target=gcs_flood), threading.Thread(target=zenoh_flood)]
        flood_from = sim_time(world.log_path)
        for f in flooders:
            f.start()
        time.sleep(3.0)
        stop.set()
        for f in flooders:
            f.join(10)
        flood_to = sim_time(world.log_path)
        # after the flood the port serves again (during it, the kernel drops what overflows its buffer)
        answered = gs.command(2, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=3.0)
        # its counts catch up as it works through what was queued: a CI run read 465 refused payloads of 2299
        # in the SYS_STATUS of 1 s after the flood, when locally all are counted by then
        gs.wait_for(lambda m: m.get_type() == "SYS_STATUS" and m.get_srcSystem() == 2 and m.errors_count3 > 500
                    and m.errors_comm > 1000, timeout=6.0)
        assert world.process.wait(120) == 0, world.log_path.read_text()[-2000:]
    status = [m for m in gs.by_type["SYS_STATUS"] if m.get_srcSystem() == 2]
    print(f"flood: sent {sent}, t = {flood_from} .. {flood_to} s; vehicle 2 errors_comm {status[-1].errors_comm}, "
          f"errors_count3 {status[-1].errors_count3}")
    assert answered is not None, "no answer to a command after the flood"
    assert sent["gcs"] > 5000 and sent["zenoh"] > 1000, sent
    assert status[-1].errors_comm > 1000, status[-1].errors_comm  # the garbage datagrams
    assert status[-1].errors_count3 > 500, status[-1].errors_count3  # the rogue payloads, refused
    rec = recording_from_world(fleet, record)
    errors = formation_errors(rec)
    assert flood_to > flood_from, (flood_from, flood_to)  # the clock went on
    assert errors[rec.t > 6.0].max() < 0.02, errors[rec.t > 6.0].max(axis=0)
