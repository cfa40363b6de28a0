"""The ground-station side of a MAVLink node: one UDP socket, streams out, commands in.

Like PX4 and ArduPilot SITL, a node sends its stream from one UDP socket to configured
endpoints (every vehicle to the shared GCS port 14550, and each to its own API port) and
answers whoever sends to it on the same socket. Bytes that do not parse are counted and
dropped; no packet can raise out of :meth:`GcsLink.receive`. Packets are parsed with the
heliform dialect (common.xml plus the formation messages, ``heliform/mavlink``). With a signing
key (:mod:`heliform.signing`) only frames signed with it are accepted: unsigned frames and bad
signatures (another key, a replay) are dropped and counted apart from malformed bytes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from heliform.link.endpoints import Udp
from heliform.mavlink import heliform_dialect as mavlink
from heliform.signing import VerifyingParser, signing_timestamp, verifier_signing

__all__ = ["FLOOD_PAUSE_S", "RECEIVE_BUDGET", "GcsLink"]

RECEIVE_BUDGET = 32  # datagrams parsed per call of GcsLink.receive (one pass of the service loop)
#: After a call that used the whole budget, wall seconds the socket is left alone (:attr:`GcsLink.resume_at`):
#: a flood gets at most RECEIVE_BUDGET / FLOOD_PAUSE_S = 8,000 datagrams/s of the node's time.
FLOOD_PAUSE_S = 0.004


def _forget_partial(parser: mavlink.MAVLink) -> None:
    """Drop the bytes of an incomplete frame left in a pymavlink parser (its public buffer state)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink.HEADER_LEN_V1 + 2


@dataclass
class GcsCounters:
    received: int = 0
    malformed: int = 0
    sent: int = 0
    send_errors: int = 0
    unsigned: int = 0  # refused: signing is on and the frame was not signed
    bad_signature: int = 0  # refused: signed with another key, or a replay

    @property
    def refused_signing(self) -> int:
        return self.unsigned + self.bad_signature


class GcsLink:
    """UDP MAVLink endpoint of one node.

    Parameters
    ----------
    system_id : int
        The node's system id (component 1).
    bind_host : str
        Local address to bind (port chosen by the OS unless ``bind_port`` is given).
    endpoints : list of (host, port)
        Where the stream goes.
    """

    def __init__(self, system_id: int, bind_host: str, endpoints: list[tuple[str, int]], bind_port: int = 0,
                 signing_key: bytes | None = None) -> None:
        self.system_id = system_id
        self.sock = Udp(bind_host, bind_port, bind=True).open()
        self.endpoints = list(endpoints)
        self.peers: dict[tuple[str, int], float] = {}  # who talked to us, and when (wall)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self._parsers: dict[tuple[str, int], mavlink.MAVLink] = {}
        self.counters = GcsCounters()
        self.resume_at = 0.0  # time.monotonic() before which the socket is not waited on (a flood)
        self.last_gcs_heartbeat = 0.0
        self._signing = verifier_signing(signing_key) if signing_key is not None else None

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, msg, to: tuple[str, int] | None = None) -> None:
        """Send to one address, or to every endpoint and every peer heard in the last 10 s."""
        data = msg.pack(self.mav)
        if to is not None:
            targets = [to]
        else:
            now = time.monotonic()
            targets = list(dict.fromkeys([*self.endpoints, *(a for a, t in self.peers.items() if now - t < 10.0)]))
        for address in targets:
            try:
                self.sock.sendto(data, address)
                self.counters.sent += 1
            except OSError:
                self.counters.send_errors += 1

    def receive(self) -> list[tuple[object, tuple[str, int]]]:
        """The messages of at most ``RECEIVE_BUDGET`` datagrams that arrived, with their senders' addresses.

        The budget bounds the time one call takes: a flood on the GCS port waits in the socket
        buffer (the kernel drops what overflows it) instead of starving the plant link. A call
        that used the whole budget sets :attr:`resume_at` ``FLOOD_PAUSE_S`` ahead: the loop does
        not wait on the socket until then, so a flood cannot take all of the node's CPU either.
        """
        out = []
        for _ in range(RECEIVE_BUDGET):
            try:
                data, address = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                continue
            parser = self._parsers.get(address)
            if parser is None:
                if len(self._parsers) > 256:
                    self._parsers.clear()
                parser = self._parsers[address] = self._parser()
            if self._signing is not None:  # the clock a new stream's timestamp is judged against
                self._signing.timestamp = max(self._signing.timestamp, signing_timestamp())
            try:
                messages = parser.parse_buffer(data) or []
            except Exception:
                self.counters.malformed += 1
                messages = []
            if parser.buf_len():  # a datagram holds whole frames: a torn one must not eat the next datagram
                self.counters.malformed += 1
                _forget_partial(parser)
            for msg in messages:
                if msg.get_type() == "BAD_DATA":
                    if getattr(msg, "reason", "") == "Invalid signature":
                        frame = bytes(msg.data)
                        signed = len(frame) > 2 and frame[0] == 0xFD and frame[2] & 0x01
                        if signed:
                            self.counters.bad_signature += 1
                        else:
                            self.counters.unsigned += 1
                    else:
                        self.counters.malformed += 1
                    continue
                self.counters.received += 1
                self.peers[address] = time.monotonic()
                out.append((msg, address))
        else:
            self.resume_at = time.monotonic() + FLOOD_PAUSE_S
        return out

    def _parser(self) -> mavlink.MAVLink:
        if self._signing is None:
            parser = mavlink.MAVLink(None)
        else:
            parser = VerifyingParser(None)
            parser.signing = self._signing  # one state for every sender: replays from a new address fail too
        parser.robust_parsing = True
        return parser

    def close(self) -> None:
        self.sock.close()
