"""The ground-station side of a MAVLink node: one UDP socket, streams out, commands in.

Like PX4 and ArduPilot SITL, a node sends its stream from one UDP socket to configured
endpoints (every vehicle to the shared GCS port 14550, and each to its own API port) and
answers whoever sends to it on the same socket. Bytes that do not parse are counted and
dropped; no packet can raise out of :meth:`GcsLink.receive`. Packets are parsed with the
heliform dialect (common.xml plus the formation messages, ``heliform/mavlink``). With a signing
key (:mod:`heliform.signing`) only frames signed with it are accepted: unsigned frames and bad
signatures (another key, a replay) are dropped and counted apart from malformed bytes; the
verifier's timestamps are saved (``signing_state_path``) before the frames that moved them are acted
on, so a replay after a restart is refused too.

The stream goes to the configured endpoints and to the peers that keep sending HEARTBEATs; what a
peer is sent is bounded by what it sends, and each source has a rate of its own
(:mod:`fcs.gcs_peers`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fcs.gcs_peers import PeerTable
from heliform.link.datagrams import parse_datagram
from heliform.link.endpoints import Udp
from heliform.link.frames import pack_message
from heliform.mavlink import heliform_dialect as mavlink
from heliform.signing import (
    VerifyingParser,
    load_signing_state,
    save_signing_state,
    signing_timestamp,
    verifier_signing,
)

__all__ = ["FLOOD_PAUSE_S", "READ_BUDGET", "RECEIVE_BUDGET", "GcsLink"]

RECEIVE_BUDGET = 32  # datagrams parsed per call of GcsLink.receive (one pass of the service loop)
#: Datagrams read per call at most, parsed or not: a source over its rate is dropped unparsed
#: (cheap), so it cannot use up the parse budget of the others.
READ_BUDGET = 8 * RECEIVE_BUDGET
#: After a call that used the whole budget, wall seconds the socket is left alone (:attr:`GcsLink.resume_at`):
#: a flood gets at most RECEIVE_BUDGET / FLOOD_PAUSE_S = 8,000 datagrams/s of the node's time.
FLOOD_PAUSE_S = 0.004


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
        Where the stream goes (always, whatever they send).
    signing_key : bytes, optional
        Accept only frames signed with it.
    signing_state_path : path, optional
        With a key: where the verifier's timestamps are kept across restarts (loaded here; raises
        :class:`heliform.signing.SigningStateError` for a file that is not one).
    clock : callable
        Monotonic seconds (the peer table's clock; a test's own clock in tests).
    """

    def __init__(self, system_id: int, bind_host: str, endpoints: list[tuple[str, int]], bind_port: int = 0,
                 signing_key: bytes | None = None, signing_state_path: Path | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.system_id = system_id
        self._signing = verifier_signing(signing_key) if signing_key is not None else None
        self._state_path = signing_state_path if self._signing is not None else None
        if self._state_path is not None:
            load_signing_state(self._state_path, self._signing)
        self._saved_goodsig = 0
        self.sock = Udp(bind_host, bind_port, bind=True).open()
        self.endpoints = list(dict.fromkeys(endpoints))
        self._endpoint_set = frozenset(self.endpoints)
        self.peers = PeerTable(clock, self._parser)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.counters = GcsCounters()
        self.resume_at = 0.0  # time.monotonic() before which the socket is not waited on (a flood)
        self.last_gcs_heartbeat = 0.0

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, msg, to: tuple[str, int] | None = None) -> None:
        """Send to one address, or to every endpoint and every subscribed peer (:mod:`fcs.gcs_peers`).

        What goes to an address that is not an endpoint is paid from its credit; without enough
        of it the message is withheld (counted in ``peers.counters.withheld``). Every message
        takes the next MAVLink sequence number (one frame, the same bytes to every address): two
        HEARTBEATs of the same state are two frames, which a recorder that drops repeats
        (:mod:`gcs_tools.fleet.hub`) keeps, and a client can count lost frames.
        """
        data = pack_message(self.mav, msg)
        if to is not None:
            targets = [to]
        else:
            targets = [*self.endpoints, *(a for a in self.peers.subscribers() if a not in self._endpoint_set)]
        for address in targets:
            if address not in self._endpoint_set and not self.peers.spend(address, len(data)):
                continue
            try:
                self.sock.sendto(data, address)
                self.counters.sent += 1
            except OSError:
                self.counters.send_errors += 1

    def receive(self) -> list[tuple[object, tuple[str, int]]]:
        """The messages of at most ``RECEIVE_BUDGET`` datagrams that arrived, with their senders' addresses.

        The budget bounds the time one call takes: a flood on the GCS port waits in the socket
        buffer (the kernel drops what overflows it) instead of starving the plant link. A source
        over its rate is dropped unparsed (at most ``READ_BUDGET`` datagrams are read a call). A
        call that used either budget sets :attr:`resume_at` ``FLOOD_PAUSE_S`` ahead: the loop does
        not wait on the socket until then, so a flood cannot take all of the node's CPU either.
        With signing, the verifier's timestamps are saved before the messages are returned.
        """
        out: list[tuple[object, tuple[str, int]]] = []
        parsed = reads = 0
        while parsed < RECEIVE_BUDGET and reads < READ_BUDGET:
            reads += 1
            try:
                data, address = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                continue
            peer = self.peers.admit(address, limited=address not in self._endpoint_set)
            if peer is None:  # over its rate: dropped unparsed
                continue
            parsed += 1
            self._parse(data, address, peer, out)
        else:
            self.resume_at = time.monotonic() + FLOOD_PAUSE_S
        if self._state_path is not None and self._signing.goodsig_count != self._saved_goodsig:
            self.save_signing_state()
        return out

    def _parse(self, data: bytes, address: tuple[str, int], peer, out: list) -> None:
        """The messages of one datagram from ``peer`` into ``out``; what is refused is counted."""
        parser = peer.parser
        if self._signing is not None:  # the clock a new stream's timestamp is judged against
            self._signing.timestamp = max(self._signing.timestamp, signing_timestamp())
        messages, broken = parse_datagram(parser, data)  # a torn frame must not eat the next datagram
        self.counters.malformed += broken
        valid = heartbeats = 0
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
            valid += 1
            heartbeats += msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT
            out.append((msg, address))
        if valid:
            self.peers.credit(peer, len(data), heartbeats)

    def save_signing_state(self, durable: bool = False) -> None:
        """Write the verifier's timestamps to the state file (if there is one)."""
        if self._state_path is None:
            return
        save_signing_state(self._state_path, self._signing, durable=durable)
        self._saved_goodsig = self._signing.goodsig_count

    def _parser(self) -> mavlink.MAVLink:
        if self._signing is None:
            parser = mavlink.MAVLink(None)
        else:
            parser = VerifyingParser(None)
            parser.signing = self._signing  # one state for every sender: replays from a new address fail too
        parser.robust_parsing = True
        return parser

    def close(self) -> None:
        if self._state_path is not None:
            self.save_signing_state(durable=True)
        self.sock.close()
