"""The GCS peer table (fcs.gcs_peers): bounded, pruned on silence, streams only to peers that keep
sending HEARTBEATs, sends bounded by what a peer sent, a datagram rate per source (a test clock)."""

from __future__ import annotations

import pytest

from fcs.gcs_peers import (
    CREDIT_CAP,
    CREDIT_PER_BYTE,
    MAX_PEERS,
    PEER_SILENCE_S,
    SOURCE_BURST,
    SOURCE_RATE_HZ,
    PeerTable,
)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def heartbeat(table: PeerTable, address, nbytes: int = 21) -> None:
    peer = table.admit(address)
    assert peer is not None
    table.credit(peer, nbytes, heartbeats=1)


@pytest.fixture
def table():
    clock = Clock()
    return PeerTable(clock, lambda: None), clock


def test_one_heartbeat_is_no_subscription_and_a_second_one_is(table) -> None:
    table, clock = table
    heartbeat(table, ("127.0.0.9", 1))
    assert table.subscribers() == []
    clock.t += 1.0
    heartbeat(table, ("127.0.0.9", 1))
    assert table.subscribers() == [("127.0.0.9", 1)]


def test_a_subscriber_that_stops_sending_heartbeats_loses_the_stream_and_is_then_forgotten(table) -> None:
    table, clock = table
    for _ in range(3):
        heartbeat(table, ("127.0.0.9", 1))
        clock.t += 1.0
    clock.t += PEER_SILENCE_S
    assert table.subscribers() == []
    table.admit(("127.0.0.8", 1))  # any arrival prunes
    assert ("127.0.0.9", 1) not in table and table.counters.pruned == 1


def test_a_spray_of_one_shot_sources_stays_within_the_cap_and_does_not_push_out_a_subscriber(table) -> None:
    table, clock = table
    gcs = ("127.0.0.2", 14550)
    heartbeat(table, gcs)
    heartbeat(table, gcs)
    for k in range(5000):
        heartbeat(table, (f"127.0.{1 + k // 250}.{1 + k % 250}", 5000))
        if k % 500 == 0:
            clock.t += 0.5
            heartbeat(table, gcs)
    assert len(table) == MAX_PEERS
    assert table.subscribers() == [gcs]
    assert table.counters.evicted == 5000 + 1 - MAX_PEERS


def test_what_a_peer_is_sent_is_paid_from_what_it_sent_and_capped(table) -> None:
    table, _ = table
    address = ("127.0.0.9", 1)
    assert not table.spend(address, 10)  # never heard: nothing
    heartbeat(table, address, nbytes=21)
    assert table.spend(address, 21 * CREDIT_PER_BYTE)
    assert not table.spend(address, 1) and table.counters.withheld == 2
    for _ in range(10_000):
        heartbeat(table, address, nbytes=21)
        table.admit(address)  # keep the rate bucket from emptying: only the credit matters here
        table.get(address).tokens = SOURCE_BURST
    assert table.get(address).credit == CREDIT_CAP


def test_a_source_over_its_rate_is_dropped_unparsed_and_another_source_is_not(table) -> None:
    table, clock = table
    flood, other = ("127.0.0.66", 1), ("127.0.0.2", 1)
    admitted = sum(table.admit(flood) is not None for _ in range(1000))
    assert admitted == SOURCE_BURST and table.counters.rate_limited == 1000 - SOURCE_BURST
    assert table.admit(other) is not None
    clock.t += 0.5
    admitted = sum(table.admit(flood) is not None for _ in range(1000))
    assert admitted == int(0.5 * SOURCE_RATE_HZ)
