"""Every MAVLink sender numbers its frames: the sequence byte advances by one a frame, modulo 256.

Ground stations count lost packets from the gaps in it (QGroundControl's link statistics, MAVSDK,
MAVProxy's ``link`` command), and a relay that drops repeated frames (``gcs_tools/fleet/hub.py``,
which takes a frame equal to one of the last 64 for a copy) would drop a vehicle's HEARTBEATs,
identical but for this byte.
"""

from __future__ import annotations

import socket

import pytest

from fcs.gcs_link import GcsLink
from gcs_tools.station.link import StationLink
from heliform.mavlink import heliform_dialect as mavlink

N = 300  # more than one wrap of the byte


def heard_sequence(sock: socket.socket, n: int) -> list[int]:
    parser = mavlink.MAVLink(None)
    seqs = []
    while len(seqs) < n:
        data, _ = sock.recvfrom(65536)
        seqs += [m.get_seq() for m in parser.parse_buffer(data) or []]
    return seqs


def vehicle_sends(sock: socket.socket) -> None:
    """A vehicle's GCS link streaming to ``sock``, a configured endpoint."""
    link = GcsLink(1, "127.0.0.1", [sock.getsockname()])
    try:
        for _ in range(N):
            link.send(mavlink.MAVLink_heartbeat_message(4, 12, 0, 0, 3, 3))
    finally:
        link.close()


def station_sends(sock: socket.socket) -> None:
    """``heli-gcs``'s link commanding the vehicle ``sock`` stands for (it heard its HEARTBEAT)."""
    station = StationLink(listen=("127.0.0.1", 0))
    try:
        vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        sock.sendto(mavlink.MAVLink_heartbeat_message(4, 12, 0, 0, 3, 3).pack(vehicle), station.sock.getsockname())
        station.pump(0.5)
        for _ in range(N):
            station.send(1, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    finally:
        station.close()


@pytest.mark.parametrize("send", [vehicle_sends, station_sends], ids=["vehicle GCS link", "ground station"])
def test_consecutive_frames_carry_consecutive_sequence_numbers(send) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(5.0)
        send(sock)
        seqs = heard_sequence(sock, N)
    assert seqs == [k % 256 for k in range(N)]
