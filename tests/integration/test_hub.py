"""The ground-station hub (recorder and relay) and the containers' health probe, on loopback."""

from __future__ import annotations

import contextlib
import random
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet.health import heartbeat_seen, open_ports
from gcs_tools.fleet.hub import CREDIT_PER_BYTE_PER_SYSTEM, Hub, HubSystems
from gcs_tools.fleet.launcher import write_fleet_file
from gcs_tools.sim.tlog import split_frames, tlog_frames
from tests.support import ROOT

SYSTEMS = HubSystems(frozenset({1, 2}), 100)


def frame(system_id: int, msg=None, signed: bool = False, v1: bool = False) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
    if signed:
        mav.signing.secret_key = bytes(32)
        mav.signing.link_id = 1
        mav.signing.sign_outgoing = True
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    return (msg or mavlink.MAVLink_heartbeat_message(4, 0, 128, 4, 4, 3)).pack(mav, force_mavlink1=v1)


def udp() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    return sock


def received(sock: socket.socket, seconds: float) -> list:
    parser = mavlink.MAVLink(None)
    sock.settimeout(seconds)
    found = []
    with contextlib.suppress(TimeoutError):
        while True:
            found += parser.parse_buffer(sock.recv(1000)) or []
    return found


def test_split_frames_finds_mavlink_1_2_and_signed_frames_and_skips_garbage_and_a_torn_tail() -> None:
    a, b, c = frame(1), frame(2, signed=True), frame(3, v1=True)
    assert len(b) == len(a) + 13
    found = list(split_frames(b"\x00junk" + a + b + c + a[:7]))
    assert found == [(1, a), (2, b), (3, c)]


def test_the_hub_writes_one_tlog_per_system_that_pymavlink_reads_with_the_receive_time(tmp_path) -> None:
    with Hub(("127.0.0.1", 0), tmp_path, SYSTEMS) as hub:
        two = frame(1) + frame(1, mavlink.MAVLink_system_time_message(5, 6))
        hub.handle(two, ("127.0.0.1", 9), 1_700_000_000_500_000)
        hub.handle(frame(100), ("127.0.0.1", 10), 1_700_000_001_000_000)
        hub.handle(frame(255), ("127.0.0.1", 11), 1_700_000_002_000_000)
        hub.handle(frame(250), ("127.0.0.1", 12), 1_700_000_003_000_000)
    assert sorted(p.name for p in tmp_path.glob("*.tlog")) == ["gcs_255.tlog", "leader_100.tlog", "vehicle_1.tlog",
                                                                "world_250.tlog"]
    log = mavutil.mavlink_connection(str(tmp_path / "vehicle_1.tlog"))
    first, second = log.recv_match(), log.recv_match()
    assert (first.get_type(), second.get_type(), log.recv_match()) == ("HEARTBEAT", "SYSTEM_TIME", None)
    assert first._timestamp == pytest.approx(1_700_000_000.5) and second.time_boot_ms == 6
    assert tlog_frames(tmp_path / "vehicle_1.tlog") == 2


def test_a_torn_last_entry_is_not_counted_as_a_frame(tmp_path) -> None:
    entry = struct.pack(">Q", 1) + frame(1)
    (tmp_path / "x.tlog").write_bytes(entry * 3 + entry[:-4])
    assert tlog_frames(tmp_path / "x.tlog") == 3


def test_a_repeated_frame_of_a_fleet_system_is_recorded_and_relayed_once(tmp_path) -> None:
    client = udp()
    with Hub(("127.0.0.1", 0), tmp_path, SYSTEMS) as hub:
        for _ in range(2):  # two HEARTBEATs subscribe the client
            hub.handle(frame(255), client.getsockname())
        beat = frame(1)
        for address in (("127.0.0.1", 5000), ("127.0.0.1", 5000), ("10.9.9.9", 5000)):
            hub.handle(beat, address)
        assert hub.logs["vehicle_1"].frames == 1 and hub.logs["vehicle_1"].duplicates == 2
        assert client.recv(1000) == beat
        client.settimeout(0.2)
        with pytest.raises(TimeoutError):
            client.recv(1000)
    client.close()


def test_a_clients_command_goes_to_its_target_node_and_the_nodes_stream_to_the_client(tmp_path) -> None:
    node1, node2, client = udp(), udp(), udp()
    with Hub(("127.0.0.1", 0), tmp_path, SYSTEMS, relay=True) as hub:
        thread = threading.Thread(target=hub.serve, args=(3.0,), daemon=True)
        thread.start()
        node1.sendto(frame(1), hub.listen)
        node2.sendto(frame(2), hub.listen)
        time.sleep(0.2)
        for _ in range(2):  # two HEARTBEATs subscribe the client to the fleet's stream
            client.sendto(frame(255), hub.listen)
        time.sleep(0.2)
        command = mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        client.sendto(frame(255, command), hub.listen)
        assert [m.get_type() for m in received(node2, 0.3)] == ["HEARTBEAT", "HEARTBEAT", "COMMAND_LONG"]
        assert [m.get_type() for m in received(node1, 0.3)] == ["HEARTBEAT"] * 2  # a GCS heartbeat goes to every node
        status = frame(1, mavlink.MAVLink_system_time_message(7, 8))
        node1.sendto(status, hub.listen)
        client.settimeout(2.0)
        assert client.recv(1000) == status
        hub.stop()
        thread.join(2.0)
    for sock in (node1, node2, client):
        sock.close()


def fleet_status(seq: int) -> bytes:
    return frame(1, mavlink.MAVLink_system_time_message(seq, seq))


def test_a_one_shot_source_gets_none_of_the_fleets_stream(tmp_path) -> None:
    client = udp()
    with Hub(("127.0.0.1", 0), tmp_path, SYSTEMS) as hub:
        hub.handle(frame(255), client.getsockname())  # one HEARTBEAT: heard, not subscribed
        for seq in range(10):
            hub.handle(fleet_status(seq), ("127.0.0.1", 5000))
        assert received(client, 0.3) == []
        assert hub.logs["vehicle_1"].frames == 10  # still recorded
    client.close()


def test_the_bytes_a_forged_subscriber_receives_are_bounded_by_what_was_sent_in_its_name(tmp_path) -> None:
    victim = udp()  # the address an attacker forges: two HEARTBEATs "from" it, then the fleet streams
    with Hub(("127.0.0.1", 0), tmp_path, SYSTEMS) as hub:
        sent = 0
        for _ in range(2):
            beat = frame(255)
            hub.handle(beat, victim.getsockname())
            sent += len(beat)
        streamed = 0
        for seq in range(5000):
            status = fleet_status(seq % 250)
            streamed += len(status)
            hub.handle(status, ("127.0.0.1", 5000 + seq % 2))  # two senders: no frame is a repeat of the last 64
        got = sum(len(m.get_msgbuf()) for m in received(victim, 0.5))
    victim.close()
    # SYSTEMS relays four systems (followers 1 and 2, leader 100, world 250): 400 bytes per byte sent
    bound = CREDIT_PER_BYTE_PER_SYSTEM * 4 * sent
    assert 0 < got <= bound < streamed / 4, (got, bound, streamed)
    assert hub.peers.counters.withheld > 4000


def test_five_thousand_distinct_sources_leave_a_heartbeating_client_subscribed_and_the_table_bounded(tmp_path) -> None:
    client = udp()
    with Hub(("127.0.0.1", 0), tmp_path, SYSTEMS) as hub:
        for _ in range(2):
            hub.handle(frame(255), client.getsockname())
        for k in range(5000):
            hub.handle(frame(200), (f"127.{1 + k // 65536}.{(k // 256) % 256}.{k % 256}", 9999))
        hub.handle(fleet_status(1), ("127.0.0.1", 5000))
        assert len(hub.peers) <= 64
        assert hub.peers.counters.evicted >= 5000 - 63
        assert hub.peers.subscribers() == [client.getsockname()]
        assert [m.get_type() for m in received(client, 0.5)] == ["SYSTEM_TIME"]
    client.close()


def test_the_hub_process_says_ready_and_writes_its_summary_on_sigterm(tmp_path) -> None:
    port = random.randrange(21000, 22000)
    process = subprocess.Popen([sys.executable, "-m", "gcs_tools.fleet.hub", "--listen", f"udp:127.0.0.1:{port}",
                                "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, cwd=ROOT)
    assert process.stdout.readline().startswith("ready")
    sock = udp()
    sock.sendto(frame(7), ("127.0.0.1", port))
    time.sleep(0.3)
    process.terminate()
    assert process.wait(10) == 0
    sock.close()
    import json

    summary = json.loads((tmp_path / "hub_summary.json").read_text())
    assert summary["logs"]["vehicle_7"]["frames"] == 1


def test_the_health_probe_sees_this_namespaces_listening_tcp_and_bound_udp_ports() -> None:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    bound = udp()
    connected = socket.socket()
    connected.bind(("127.0.0.1", 0))  # bound, not listening: not counted as tcp
    try:
        assert listener.getsockname()[1] in open_ports("tcp")
        assert connected.getsockname()[1] not in open_ports("tcp")
        assert bound.getsockname()[1] in open_ports("udp")
    finally:
        for sock in (listener, bound, connected):
            sock.close()


def test_the_heartbeat_probe_is_healthy_only_when_the_right_system_sends_a_heartbeat() -> None:
    port = random.randrange(22000, 23000)
    stop = threading.Event()

    def node(system_id: int) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        while not stop.is_set():
            sock.sendto(frame(system_id), ("127.0.0.1", port))
            time.sleep(0.1)
        sock.close()

    thread = threading.Thread(target=node, args=(3,), daemon=True)
    thread.start()
    try:
        assert heartbeat_seen(port, 3, 2.0) is None
        started = time.monotonic()
        reason = heartbeat_seen(port, 4, 0.5)
        assert "no HEARTBEAT from system 4" in reason and time.monotonic() - started < 1.0
    finally:
        stop.set()
        thread.join()


def test_the_probe_command_exits_1_with_the_reason_for_a_world_that_does_not_listen(tmp_path, run_cli) -> None:
    fleet = write_fleet_file(tmp_path / "fleet.toml", "paper", base_port=random.randrange(20000, 21000))
    result = run_cli("gcs_tools.fleet.health", "--role", "world", "--config", str(fleet))
    assert result.returncode == 1 and "unhealthy: world: world tcp ports not open" in result.stdout
    result = run_cli("gcs_tools.fleet.health", "--role", "fcs", "--config", str(fleet))
    assert result.returncode == 2 and "needs --id" in result.stderr
