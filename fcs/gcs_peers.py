"""Who a node's GCS socket answers, and how much: the bounded peer table (pure; the clock is injected).

A node streams its telemetry to its configured endpoints (``[gcs] endpoints`` and its API port)
and to the peers that keep talking to it, as MAVLink routing does: a peer is *subscribed* while
it keeps sending HEARTBEATs (at least :data:`SUBSCRIBE_HEARTBEATS` of them, the last one less
than :data:`PEER_SILENCE_S` ago). A peer that sent one datagram is not subscribed; it gets only
what is addressed to it (its COMMAND_ACK, a PARAM_VALUE, a TIMESYNC).

Everything sent to a peer that is not a configured endpoint is paid from its *credit*: each
datagram of valid MAVLink it sends earns :data:`CREDIT_PER_BYTE` bytes per byte (at most
:data:`CREDIT_CAP` held), so the bytes a peer receives are at most ``CREDIT_PER_BYTE`` times the
bytes it sent: the node is no amplifier for a forged source address.

Each source also has a token bucket of datagrams (:data:`SOURCE_RATE_HZ`, burst
:data:`SOURCE_BURST`): what it sends beyond that is dropped before it is parsed, so one source
cannot use up the receive budget the others share (the configured endpoints have no rate: they
are the operator's own stations). The table holds at most :data:`MAX_PEERS`
sources; a source silent for :data:`PEER_SILENCE_S` is pruned, and a new source takes the place
of the one heard least recently, unsubscribed sources first (a spray of one-shot sources cannot
push out a ground station that keeps sending HEARTBEATs).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["CREDIT_CAP", "CREDIT_PER_BYTE", "MAX_PEERS", "PEER_SILENCE_S", "SOURCE_BURST", "SOURCE_RATE_HZ",
           "SUBSCRIBE_HEARTBEATS", "Peer", "PeerTable"]

#: Sources the table holds at most.
MAX_PEERS = 64
#: Wall seconds after a source's last datagram (for the stream: its last HEARTBEAT) it is forgotten.
PEER_SILENCE_S = 5.0
#: HEARTBEATs a source must have sent (the last within PEER_SILENCE_S) to get the telemetry stream.
SUBSCRIBE_HEARTBEATS = 2
#: Bytes a source may be sent per byte of valid MAVLink it sent (a 21-byte GCS HEARTBEAT a
#: second buys 2,100 bytes a second, more than the default streams' ~1.3 kB/s).
CREDIT_PER_BYTE = 100
#: Credit a source may hold at most, bytes (a full PARAM_REQUEST_LIST answer is ~1.7 kB).
CREDIT_CAP = 16_384
#: Datagrams per second one source may have parsed, and the burst it may send at once.
SOURCE_RATE_HZ = 100.0
SOURCE_BURST = 100.0


@dataclass
class Peer:
    """One source address: when it was heard, its HEARTBEATs, its credit and its rate bucket."""

    heard_at: float
    heartbeat_at: float = -1e18
    heartbeats: int = 0
    credit: float = 0.0
    tokens: float = SOURCE_BURST
    tokens_at: float = 0.0
    received_bytes: int = 0
    sent_bytes: int = 0
    parser: Any = field(default=None, repr=False)

    def subscribed(self, now: float) -> bool:
        """Whether the telemetry stream goes to this source at ``now`` (s)."""
        return self.heartbeats >= SUBSCRIBE_HEARTBEATS and now - self.heartbeat_at < PEER_SILENCE_S


@dataclass
class PeerCounters:
    rate_limited: int = 0  # datagrams dropped unparsed: their source was over its rate
    withheld: int = 0  # messages not sent to a peer: out of credit
    evicted: int = 0  # sources pushed out of a full table
    pruned: int = 0  # sources forgotten after PEER_SILENCE_S of silence


class PeerTable:
    """The sources a node's GCS socket has heard, bounded (see the module docstring).

    Parameters
    ----------
    clock : callable
        Seconds, monotonic (``time.monotonic`` in a node; a test's own clock in tests).
    new_parser : callable
        Makes the MAVLink parser of a new source (one per source: a datagram's torn frame must
        not join another source's bytes).
    credit_per_byte, credit_cap : float
        Bytes a source may be sent per byte it sent, and the credit it may hold (bytes); a relay
        for a whole fleet (:mod:`gcs_tools.fleet.hub`) scales both with the systems it relays.
    """

    def __init__(self, clock: Callable[[], float], new_parser: Callable[[], Any],
                 credit_per_byte: float = CREDIT_PER_BYTE, credit_cap: float = CREDIT_CAP) -> None:
        self.clock = clock
        self._new_parser = new_parser
        self.credit_per_byte = float(credit_per_byte)
        self.credit_cap = float(credit_cap)
        self._peers: OrderedDict[tuple[str, int], Peer] = OrderedDict()  # least recently heard first
        self.counters = PeerCounters()
        self._next_prune = 0.0

    def __len__(self) -> int:
        return len(self._peers)

    def __contains__(self, address: object) -> bool:
        return address in self._peers

    def get(self, address: tuple[str, int]) -> Peer | None:
        return self._peers.get(address)

    def admit(self, address: tuple[str, int], limited: bool = True) -> Peer | None:
        """The source of a datagram that just arrived, or None when it is over its rate (drop it unparsed).

        ``limited=False``: no rate for this source (a configured endpoint: the operator's own station)."""
        now = self.clock()
        self._prune(now)
        peer = self._peers.get(address)
        if peer is None:
            if len(self._peers) >= MAX_PEERS:
                self._evict(now)
            peer = self._peers[address] = Peer(heard_at=now, tokens_at=now, parser=self._new_parser())
        else:
            self._peers.move_to_end(address)
        peer.heard_at = now
        peer.tokens = min(SOURCE_BURST, peer.tokens + (now - peer.tokens_at) * SOURCE_RATE_HZ)
        peer.tokens_at = now
        if peer.tokens < 1.0 and limited:
            self.counters.rate_limited += 1
            return None
        peer.tokens = max(0.0, peer.tokens - 1.0)
        return peer

    def credit(self, peer: Peer, nbytes: int, heartbeats: int) -> None:
        """A datagram of ``nbytes`` from ``peer`` held valid MAVLink, ``heartbeats`` of it HEARTBEATs."""
        peer.received_bytes += nbytes
        peer.credit = min(self.credit_cap, peer.credit + self.credit_per_byte * nbytes)
        if heartbeats:
            peer.heartbeats += heartbeats
            peer.heartbeat_at = self.clock()

    def subscribers(self) -> list[tuple[str, int]]:
        """The sources the stream goes to now."""
        now = self.clock()
        return [a for a, p in self._peers.items() if p.subscribed(now)]

    def spend(self, address: tuple[str, int], nbytes: int) -> bool:
        """Pay ``nbytes`` to send to ``address`` from its credit; False (counted): do not send."""
        peer = self._peers.get(address)
        if peer is None or peer.credit < nbytes:
            self.counters.withheld += 1
            return False
        peer.credit -= nbytes
        peer.sent_bytes += nbytes
        return True

    def _prune(self, now: float) -> None:
        if now < self._next_prune:
            return
        self._next_prune = now + 0.5
        while self._peers:
            address, peer = next(iter(self._peers.items()))
            if now - peer.heard_at < PEER_SILENCE_S:
                break
            del self._peers[address]
            self.counters.pruned += 1

    def _evict(self, now: float) -> None:
        victim = next((a for a, p in self._peers.items() if not p.subscribed(now)), None)
        if victim is None:
            victim = next(iter(self._peers))
        del self._peers[victim]
        self.counters.evicted += 1
