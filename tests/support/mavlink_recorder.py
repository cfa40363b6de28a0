"""A raw MAVLink port for the tests that need every frame and a ground station the vehicle hears only when
the test says: real UDP, real MAVLink 2 (pymavlink's common dialect).

Unlike :class:`gcs_tools.station.ground_station.GroundStation` (the product's client, which keeps the
latest state of each node and sends its own HEARTBEAT every second), :class:`MavlinkRecorder` logs
every message it receives and sends nothing but what the test sends: the ground-station failsafe and
the idle-fleet tests depend on that silence, the stream tests on the full log.
"""

from __future__ import annotations

import socket
import time
from collections import defaultdict

from pymavlink.dialects.v20 import common as mavlink


class MavlinkRecorder:
    """Binds a UDP port (a fleet's GCS port, or a vehicle's API port), logs every message received,
    remembers where each system id streams from and sends there only what the test asks."""

    def __init__(self, port: int, system_id: int = 255) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.addresses: dict[int, tuple[str, int]] = {}
        self.log: list[tuple[float, object]] = []
        self.by_type: dict[str, list] = defaultdict(list)

    def close(self) -> None:
        self.sock.close()  # closing twice is harmless

    def pump(self, seconds: float) -> None:
        """Receive for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, address = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.addresses[msg.get_srcSystem()] = address
                self.log.append((time.monotonic(), msg))
                self.by_type[msg.get_type()].append(msg)

    def wait_for(self, predicate, timeout: float):
        """Pump until a received message satisfies ``predicate``; return it (or None)."""
        end = time.monotonic() + timeout
        seen = len(self.log)
        while time.monotonic() < end:
            self.pump(0.05)
            for _, msg in self.log[seen:]:
                if predicate(msg):
                    return msg
            seen = len(self.log)
        return None

    def send(self, system_id: int, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addresses[system_id])

    def command(self, system_id: int, command: int, *params: float, timeout: float = 5.0):
        """COMMAND_LONG with retries (as GCSs do); return the COMMAND_ACK."""
        values = [*params, *([0.0] * (7 - len(params)))]
        for _ in range(3):
            self.send(system_id, mavlink.MAVLink_command_long_message(system_id, 1, command, 0, *values))
            ack = self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == system_id
                                and m.command == command, timeout / 3)
            if ack is not None:
                return ack
        return None

    def statustexts(self, system_id: int) -> list[str]:
        """Texts from ``system_id``, chunked ones (same non-zero id) joined in chunk order."""
        texts: list[str] = []
        chunked: dict[int, dict[int, str]] = {}
        for m in self.by_type["STATUSTEXT"]:
            if m.get_srcSystem() != system_id:
                continue
            if m.id == 0:
                texts.append(m.text)
            else:
                chunked.setdefault(m.id, {})[m.chunk_seq] = m.text
        texts += ["".join(parts[k] for k in sorted(parts)) for parts in chunked.values()]
        return texts
