"""A vehicle's GCS port is no amplifier: heartbeats from thousands of sources (127.0.x.y, loopback
only), one-shot peers and a flooding source, against a real GcsLink and a real heli-fcs (lockstep,
MAVLink on loopback). Attacker traffic is bounded: 5,000 datagrams, paced."""

from __future__ import annotations

import select
import socket
import time

import pytest

from fcs.gcs_link import RECEIVE_BUDGET, GcsLink
from fcs.gcs_peers import CREDIT_PER_BYTE, MAX_PEERS
from heliform.mavlink import heliform_dialect as mavlink
from tests.support.one_vehicle import one_vehicle_fleet

M = mavlink
GCS = M.MAVLink(None, srcSystem=255, srcComponent=190)
HEARTBEAT = bytes(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(GCS))
SOURCES = 5000


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def drain(sock: socket.socket, quiet_s: float = 0.2) -> int:
    """Bytes that arrive on ``sock`` until it has been quiet for ``quiet_s``."""
    total = 0
    while select.select([sock], [], [], quiet_s)[0]:
        total += len(sock.recv(65536))
    return total


def one_second_of_stream(node: M.MAVLink) -> list:
    """The default streams' messages of one second (10 + 10 + 5 + 1 + 1 messages)."""
    out = [M.MAVLink_heartbeat_message(M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_GENERIC, 0, 0, 3, 3),
           M.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0)]
    out += [M.MAVLink_attitude_message(k, 0.01, 0.02, 1.0, 0.0, 0.0, 0.0) for k in range(10)]
    out += [M.MAVLink_local_position_ned_message(k, 1.0, 2.0, -10.0, 0.1, 0.1, 0.0) for k in range(10)]
    out += [M.MAVLink_global_position_int_message(k, 473977420, 85455940, 498000, 10000, 1, 1, 0, 9000)
            for k in range(5)]
    return out


def spray(target: tuple[str, int], count: int = SOURCES, port: int = 5000) -> None:
    """One HEARTBEAT from each of ``count`` distinct loopback addresses 127.0.x.y, about 3,500 a second."""
    for k in range(count):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((f"127.0.{1 + k // 250}.{1 + k % 250}", port))
            s.sendto(HEARTBEAT, target)
        if k % 100 == 99:
            time.sleep(0.028)


@pytest.fixture
def link():
    clock = Clock()
    link = GcsLink(1, "127.0.0.1", [], clock=clock)
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in peers:
        s.bind(("127.0.0.1", 0))
    yield link, clock, peers
    for s in peers:
        s.close()
    link.close()


def receive_all(link: GcsLink) -> list:
    out = []
    while select.select([link.sock], [], [], 0.2)[0]:
        batch = link.receive()
        if not batch:
            break
        out += batch
    return out


def test_a_one_shot_heartbeat_gets_no_stream_and_a_peer_that_keeps_beating_gets_it_for_a_bounded_ratio(link):
    link, clock, (steady, one_shot) = link
    stream = one_second_of_stream(link.mav)
    one_shot.sendto(HEARTBEAT, link.local_address)
    sent = got_steady = got_one_shot = 0
    for _ in range(20):  # 20 s of the test clock: a HEARTBEAT a second from the steady peer
        steady.sendto(HEARTBEAT, link.local_address)
        sent += len(HEARTBEAT)
        receive_all(link)
        for msg in stream:
            link.send(msg)
        clock.t += 1.0
        got_steady += drain(steady, 0.05)  # read as it comes: the socket buffer holds ~300 datagrams
        got_one_shot += drain(one_shot, 0.0)
    per_second = sum(len(m.pack(M.MAVLink(None, 1, 1))) for m in stream)
    assert got_one_shot == 0
    assert got_steady == 19 * per_second  # every second after its second HEARTBEAT, whole
    assert got_steady <= CREDIT_PER_BYTE * sent
    print(f"stream {per_second} B/s; steady peer sent {sent} B, got {got_steady} B: "
          f"ratio {got_steady / sent:.1f} (bound {CREDIT_PER_BYTE})")


def test_a_one_shot_command_gets_its_answer_and_no_more_than_its_credit(link):
    link, _, (_, one_shot) = link
    command = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 1, 0, 0, 0, 0, 0, 0).pack(GCS)
    one_shot.sendto(command, link.local_address)
    [(msg, address)] = receive_all(link)
    ack = M.MAVLink_command_ack_message(msg.command, 0, 0, 0, 255, 190)
    big = M.MAVLink_statustext_message(4, b"x" * 50)
    for _ in range(200):  # a handler that would answer 200 times: only the credit gets through
        link.send(ack, to=address)
        link.send(big, to=address)
    assert 0 < drain(one_shot) <= CREDIT_PER_BYTE * len(command)
    assert link.peers.counters.withheld > 0


def test_5000_heartbeat_sources_leave_a_bounded_table_and_a_steady_peer_still_served(link):
    link, clock, (steady, _) = link
    for _ in range(2):
        steady.sendto(HEARTBEAT, link.local_address)
        receive_all(link)
    for first in range(0, SOURCES, 500):  # in batches the link reads between
        spray(link.local_address, 500, port=5000 + first // 500)
        receive_all(link)
        steady.sendto(HEARTBEAT, link.local_address)
        receive_all(link)
        clock.t += 0.1
    assert len(link.peers) <= MAX_PEERS
    assert link.peers.subscribers() == [steady.getsockname()]
    drain(steady)
    link.send(M.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0))
    assert drain(steady) > 0


def test_a_flooding_source_over_its_rate_does_not_use_up_the_parse_budget_of_another(link):
    link, _, (flood, other) = link
    for _ in range(3 * RECEIVE_BUDGET + 100):  # burst: 100, then over its rate
        flood.sendto(HEARTBEAT, link.local_address)
    other.sendto(HEARTBEAT, link.local_address)
    heard = receive_all(link)
    assert other.getsockname() in {address for _, address in heard}
    assert link.peers.counters.rate_limited > 0


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    with one_vehicle_fleet(tmp_path_factory.mktemp("peers"), "peers") as one:
        yield one.gs, one.procs


def test_a_vehicle_survives_5000_heartbeat_sources_and_a_one_shot_peer_gets_nothing(vehicle) -> None:
    gs, procs = vehicle
    address = gs.vehicles[1].address
    spray(address)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as one_shot:
        one_shot.bind(("127.0.0.1", 0))
        one_shot.sendto(HEARTBEAT, address)
        got = 0
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            gs.pump(0.05)
            if select.select([one_shot], [], [], 0)[0]:
                got += len(one_shot.recv(65536))
    assert got == 0
    [ack] = gs.action.command([1], M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
    assert ack.result == M.MAV_RESULT_ACCEPTED  # the vehicle answers
    assert all(r.process.poll() is None for r in procs.records)  # the world and the vehicle fly on
    assert gs.vehicles[1].heartbeat_age_s() < 1.5
