"""The world's own MAVLink face to the ground stations: system 250 on the fleet's GCS endpoints.

One UDP socket (its port chosen at the first send) sends the world's announcements as
``STATUSTEXT`` (CRITICAL) to every endpoint; send errors are counted, never raised. A ground
station may answer on it: :meth:`GcsStream.receive` reads what came (the mission gate,
:mod:`sitl.world_gate`). It sends no ``HEARTBEAT``: a ground station
(MAVSDK, QGroundControl) counts every system that heartbeats as a vehicle, and the world is
none (heliform's own station knows system 250 by its id).
"""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink

from heliform.link.frames import pack_message
from heliform.protocol import WORLD_COMPONENT_ID, WORLD_SYSTEM_ID

__all__ = ["CRITICAL", "GcsStream"]

CRITICAL = mavlink.MAV_SEVERITY_CRITICAL


class GcsStream:
    """The world's MAVLink stream to the GCS endpoints.

    Parameters
    ----------
    endpoints : list of (host, port)
        Where every frame goes (``fleet.gcs_addresses``).

    Attributes
    ----------
    tx, errors : int
        Datagrams sent and send errors.
    """

    def __init__(self, endpoints: list) -> None:
        self.endpoints = endpoints
        self.mav = mavlink.MAVLink(None, WORLD_SYSTEM_ID, WORLD_COMPONENT_ID)
        self.tx = 0
        self.errors = 0
        self._sock: socket.socket | None = None

    def open(self) -> None:
        """Create the (non-blocking) UDP socket."""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def statustext(self, text: str) -> None:
        """A CRITICAL STATUSTEXT of ``text`` (the first 50 characters, ASCII)."""
        mav = self.mav
        self.send(pack_message(mav, mav.statustext_encode(CRITICAL, text[:50].encode("ascii", "replace"))))

    def receive(self) -> list[tuple[bytes, tuple]]:
        """Every datagram waiting on the socket, with its sender (never blocks; none before the first send)."""
        out: list[tuple[bytes, tuple]] = []
        if self._sock is None:
            return out
        for _ in range(256):  # a flood must not hold the world's loop
            try:
                out.append(self._sock.recvfrom(65536))
            except BlockingIOError:  # nothing left
                break
            except OSError:  # an ICMP error of an earlier send (an endpoint nobody listens on)
                self.errors += 1
        return out

    def send(self, data: bytes) -> None:
        """Send one frame to every endpoint (nothing before :meth:`open`)."""
        if self._sock is None:
            return
        for addr in self.endpoints:
            try:
                self._sock.sendto(data, addr)
                self.tx += 1
            except OSError:
                self.errors += 1
