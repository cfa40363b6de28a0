"""The neighbour-state layer on real Zenoh sessions over loopback: a router, two or three clients."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from fcs.neighbours import NeighbourLink, alive_key, leader_key, vehicle_key, zenoh_config
from fcs.state_codec import HEADER, STATUS_ARMED, STATUS_IN_FORMATION, encode_leader, encode_vehicle
from gcs_tools.fleet.router import start_router
from heliform.config import Table
from heliform.fleet import parse_fleet

ROOT = Path(__file__).resolve().parents[2]
TICK = 5_000  # outer period, us
_names = itertools.count()


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def router():
    endpoint = free_endpoint()
    with start_router([endpoint]) as handle:
        yield handle


@pytest.fixture
def links(router):
    """``make(system_id, **kw)`` opens a client link on the router under a fresh prefix."""
    prefix = f"heliform/test{os.getpid()}x{next(_names)}"
    opened: list[NeighbourLink] = []

    def make(system_id: int, **kw) -> NeighbourLink:
        link = NeighbourLink(system_id, prefix=prefix, connect=router.listen, **kw)
        opened.append(link)
        return link

    make.prefix = prefix
    make.router = router
    yield make
    for link in opened:
        link.close()


def handshake(*group: NeighbourLink) -> None:
    """Every link waits for every other's token: then every publisher's samples reach every subscriber
    (a link declares its subscribers before its token)."""
    for link in group:
        assert link.wait_alive([other.system_id for other in group if other is not link], 5.0)


def raw_client(router, prefix: str, sees: int) -> zenoh.Session:
    """A bare Zenoh client (to put hand-made payloads) that has seen process ``sees``'s token."""
    session = zenoh.open(zenoh_config("client", connect=router.listen))
    seen = threading.Event()
    session.liveliness().declare_subscriber(
        alive_key(prefix, sees), lambda s: seen.set() if s.kind == zenoh.SampleKind.PUT else None, history=True
    )
    assert seen.wait(5.0)
    return session


def settle(link: NeighbourLink, arrivals: int, timeout_s: float = 2.0) -> None:
    """Wait until ``link`` has handled ``arrivals`` samples in all (accepted, duplicate, stale or rejected)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        c = link.counters()
        if c.received + c.duplicates + c.conflicts + c.stale + c.rejected_total >= arrivals:
            return
        time.sleep(0.001)
    raise AssertionError(f"{link} handled fewer than {arrivals} samples: {link.counters()}")


def vehicle_state(sender: int, t_us: int) -> np.ndarray:
    """Nine float64s whose last bits matter (thirds, pi, a subnormal-adjacent value, -0.0)."""
    k = t_us / TICK
    return np.array([sender / 3.0, -k * math.pi, -10.0 - k / 7.0, 1e-300 * sender, -0.0, 0.1 * k, 2.0 / 3.0, -k, 1e9])


def leader_state(t_us: int) -> np.ndarray:
    k = t_us / TICK
    return np.array([k / 3.0, 0.0, -12.0, 1.0 / 7.0, 0.0, 0.0, 1e-17, 0.0, 0.0, -math.pi / 2 + k * 1e-9])


def test_three_clients_in_lockstep_get_exactly_the_published_float64_values_for_each_tick(links):
    one, two, leader = links(1), links(2), links(100)
    one.subscribe([2], leader=True)
    two.subscribe([1], leader=True)
    leader.announce()
    handshake(one, two, leader)
    for t in range(0, 20 * TICK, TICK):
        leader.publish(t, leader_state(t))
        one.publish(t, vehicle_state(1, t), STATUS_ARMED)
        two.publish(t, vehicle_state(2, t), STATUS_ARMED | STATUS_IN_FORMATION)
        assert one.wait_for(t, 2.0) and two.wait_for(t, 2.0)
        assert one.neighbour_array([2]).tobytes() == vehicle_state(2, t).tobytes()
        assert two.neighbour_array([1]).tobytes() == vehicle_state(1, t).tobytes()
        assert one.leader_array().tobytes() == leader_state(t).tobytes()
        assert two.leader_array().tobytes() == leader_state(t).tobytes()
    assert one.sample(2).status == STATUS_ARMED | STATUS_IN_FORMATION
    assert one.sample(2).seq == 19
    c = one.counters()
    assert (c.published, c.received, c.duplicates, c.out_of_order, c.stale, c.timeouts) == (20, 40, 0, 0, 0, 0)
    assert c.rejected_total == 0


def test_neighbour_array_rows_follow_the_order_of_the_ids_and_fill_a_given_buffer(links):
    one, two, three = links(1), links(2), links(3)
    one.subscribe([2, 3])
    two.announce()
    three.announce()
    handshake(one, two, three)
    two.publish(0, vehicle_state(2, 0))
    three.publish(0, vehicle_state(3, 0))
    assert one.wait_for(0, 2.0)
    out = np.zeros((2, 9))
    assert one.neighbour_array([3, 2], out=out) is out
    assert out.tobytes() == np.stack([vehicle_state(3, 0), vehicle_state(2, 0)]).tobytes()


def test_an_early_sample_for_the_next_tick_is_kept_for_later_and_not_used_for_this_tick(links):
    one, two = links(1), links(2)
    one.subscribe([2])
    two.announce()
    handshake(one, two)
    two.publish(TICK, vehicle_state(2, TICK))  # t + 1 arrives before t
    deadline = time.monotonic() + 2.0
    while not one.has(2, TICK) and time.monotonic() < deadline:
        time.sleep(0.001)
    assert one.has(2, TICK)
    assert not one.wait_for(0, 0.05)  # the early sample does not answer for t = 0
    assert one.missing() == [2]
    with pytest.raises(LookupError):
        one.neighbour_array([2])
    two.publish(0, vehicle_state(2, 0))
    assert one.wait_for(0, 2.0)
    assert one.neighbour_array([2]).tobytes() == vehicle_state(2, 0).tobytes()
    timeouts = one.counters().timeouts
    assert one.wait_for(TICK, 2.0)  # already buffered: no new publish needed, no wait
    assert one.counters().timeouts == timeouts
    assert one.neighbour_array([2]).tobytes() == vehicle_state(2, TICK).tobytes()
    assert one.counters().out_of_order == 0  # published in sequence order; only the times were reversed


def test_wait_for_times_out_after_300_ms_naming_the_missing_sender(links):
    one, two, three, leader = links(1), links(2), links(3), links(100)
    one.subscribe([2, 3], leader=True)
    for link in (two, three, leader):
        link.announce()
    handshake(one, two, three, leader)
    two.publish(0, vehicle_state(2, 0))
    leader.publish(0, leader_state(0))
    start = time.perf_counter()
    assert not one.wait_for(0, 0.3)
    assert time.perf_counter() - start >= 0.3  # it waited its timeout (exactly when it gives up: test_neighbour_store)
    assert one.missing() == [3]
    assert one.missing(TICK) == [2, 3, 100]
    assert one.counters().timeouts >= 1


def test_wait_for_sleeps_instead_of_spinning_while_it_waits(links):
    one = links(1)
    one.subscribe([2])
    cpu = time.process_time()
    assert not one.wait_for(0, 0.5)
    assert time.process_time() - cpu < 0.05  # CPU seconds of the whole process over 0.5 s of waiting


def test_close_wakes_a_blocked_wait_for_within_100_ms(links):
    one = links(1)
    one.subscribe([2])
    woke: list[tuple[bool, float]] = []

    def wait() -> None:
        answered = one.wait_for(0, 10.0)
        woke.append((answered, time.perf_counter()))

    waiter = threading.Thread(target=wait)
    waiter.start()
    time.sleep(0.1)
    closed_at = time.perf_counter()
    one.close()
    waiter.join(2.0)
    assert woke and woke[0][0] is False
    assert woke[0][1] - closed_at < 0.1
    one.close()  # idempotent
    assert one.closed
    assert not one.wait_for(TICK, 1.0)
    with pytest.raises(RuntimeError):
        one.publish(0, vehicle_state(1, 0))


def test_a_rogue_payload_with_another_sender_id_on_a_vehicle_key_is_rejected_and_counted(links):
    one = links(1)
    one.subscribe([2], leader=True)
    key = vehicle_key(links.prefix, 2)
    rogue = raw_client(links.router, links.prefix, sees=1)
    try:
        rogue.put(key, encode_vehicle(3, 0, 0, vehicle_state(3, 0)))  # claims to be 3 on 2's key
        rogue.put(key, encode_leader(2, 0, 0, leader_state(0)))  # a leader payload on a vehicle key
        rogue.put(key, b"\x00" * 7)
        nan = bytearray(encode_vehicle(2, 0, 0, vehicle_state(2, 0)))
        nan[HEADER.size : HEADER.size + 8] = np.float64(math.nan).tobytes()
        rogue.put(key, bytes(nan))
        rogue.put(leader_key(links.prefix), encode_leader(7, 0, 0, leader_state(0)))  # not the leader's id
        rogue.put(key, encode_vehicle(2, 0, 0, vehicle_state(2, 0)))  # then a genuine one, same path
        settle(one, 6)
        assert not one.wait_for(0, 0.1)
        assert one.missing() == [100]
    finally:
        rogue.close()
    c = one.counters()
    assert c.rejected == {"length": 1, "magic": 0, "version": 0, "kind": 1, "sender": 2, "status": 0, "nonfinite": 1}
    assert c.received == 1
    assert one.neighbour_array([2]).tobytes() == vehicle_state(2, 0).tobytes()


def test_duplicates_out_of_order_stale_and_conflicting_samples_are_counted_and_the_first_for_a_time_stays(links):
    one = links(1)
    one.subscribe([2])
    key = vehicle_key(links.prefix, 2)
    raw = raw_client(links.router, links.prefix, sees=1)
    try:
        raw.put(key, encode_vehicle(2, 5, TICK, vehicle_state(2, TICK)))
        raw.put(key, encode_vehicle(2, 5, TICK, vehicle_state(2, TICK)))  # same seq: duplicate
        raw.put(key, encode_vehicle(2, 3, 0, vehicle_state(2, 0)))  # older seq, new time: kept, out of order
        raw.put(key, encode_vehicle(2, 6, TICK, vehicle_state(2, 99)))  # a different one for TICK: conflict
        settle(one, 4)
        assert one.wait_for(0, 2.0)
        assert one.wait_for(TICK, 2.0)
        assert one.neighbour_array([2]).tobytes() == vehicle_state(2, TICK).tobytes()  # the first for TICK
        raw.put(key, encode_vehicle(2, 7, 0, vehicle_state(2, 0)))  # for a time already passed: stale
        raw.put(key, encode_vehicle(2, 8, 2 * TICK, vehicle_state(2, 2 * TICK)))
        assert one.wait_for(2 * TICK, 2.0)
        settle(one, 6)
    finally:
        raw.close()
    c = one.counters()
    assert (c.received, c.duplicates, c.conflicts, c.out_of_order, c.stale) == (3, 1, 1, 1, 1)
    assert one.take_conflicts() == [(2, TICK)]
    with pytest.raises(ValueError):
        one.wait_for(TICK, 0.1)  # time runs forward


def test_a_full_buffer_evicts_the_oldest_time_first(links):
    one, two = links(1, buffer_len=3), links(2)
    one.subscribe([2])
    two.announce()
    handshake(one, two)
    for k in range(5):
        two.publish(k * TICK, vehicle_state(2, k * TICK))
    deadline = time.monotonic() + 2.0
    while not one.has(2, 4 * TICK) and time.monotonic() < deadline:  # no wait_for: nothing is stale yet
        time.sleep(0.001)
    assert [one.has(2, k * TICK) for k in range(5)] == [False, False, True, True, True]
    assert one.counters().evicted == 2


def test_latest_gives_the_newest_sample_and_an_age_that_grows(links):
    one, two, leader = links(1), links(2), links(100)
    one.subscribe([2, 3], leader=True)
    two.announce()
    leader.announce()
    handshake(one, two, leader)
    assert one.latest(2) is None
    two.publish(0, vehicle_state(2, 0))
    two.publish(TICK, vehicle_state(2, TICK))
    leader.publish(TICK, leader_state(TICK))
    deadline = time.monotonic() + 2.0
    def arrived() -> bool:
        newest = one.latest(2)
        return one.latest(100) is not None and newest is not None and newest.sample.t_us == TICK

    while not arrived() and time.monotonic() < deadline:
        time.sleep(0.001)
    first = one.latest(2)
    assert first is not None and first.sample.t_us == TICK and first.age_s < 0.5
    time.sleep(0.1)
    assert one.latest(2).age_s >= first.age_s + 0.09
    states, ages = one.latest_neighbours([2, 3])
    assert states[0].tobytes() == vehicle_state(2, TICK).tobytes()
    assert np.isnan(states[1]).all() and ages[1] == math.inf
    value, age = one.latest_leader()
    assert value.tobytes() == leader_state(TICK).tobytes() and age < 0.5


def test_a_neighbour_that_closes_its_session_is_marked_lost_within_200_ms(links):
    one, two = links(1), links(2)
    one.subscribe([2])
    two.announce()
    assert one.wait_alive([2], 5.0)
    assert one.liveliness()[2].alive and one.liveliness()[2].losses == 0
    start = time.monotonic()
    two.close()
    assert one.wait_lost(2, 2.0)
    state = one.liveliness()[2]
    assert not state.alive and state.losses == 1
    assert state.lost_at_s - start < 0.2


def test_wait_for_gives_up_within_200_ms_when_a_missing_sender_loses_its_token(links):
    one, two = links(1), links(2)
    one.subscribe([2])
    two.announce()
    assert one.wait_alive([2], 5.0)
    threading.Timer(0.3, two.close).start()
    start = time.monotonic()
    assert not one.wait_for(TICK, 10.0, give_up_on_lost=True)
    assert 0.25 < time.monotonic() - start < 0.5  # not the 10 s timeout
    assert one.missing() == [2]


FROZEN_CHILD = """
import sys, time
from fcs.neighbours import NeighbourLink
link = NeighbourLink(2, prefix=sys.argv[1], connect=[sys.argv[2]], lease_ms=1000)
link.announce()
print("up", flush=True)
time.sleep(60)
"""


def test_a_frozen_neighbour_is_marked_lost_about_one_1_s_lease_later_and_under_3_s(links):
    one = links(1)
    one.subscribe([2])
    child = subprocess.Popen(
        [sys.executable, "-c", FROZEN_CHILD, links.prefix, links.router.listen[0]],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert child.stdout.readline().strip() == "up"
        assert one.wait_alive([2], 5.0)
        time.sleep(0.3)  # a few keep-alives
        start = time.monotonic()
        os.kill(child.pid, signal.SIGSTOP)  # the process stops answering; its socket stays open
        assert one.wait_lost(2, 5.0)
        detection = one.liveliness()[2].lost_at_s - start
    finally:
        child.kill()
        child.wait(5)
    assert 0.5 < detection < 3.0, detection  # measured 0.95 s on the development machine


def test_a_restarted_neighbour_is_alive_again_and_its_sequence_restarts_without_out_of_order(links):
    one = links(1)
    one.subscribe([2])
    for k in range(2):
        with links(2) as two:
            two.announce()
            handshake(one, two)
            two.publish(k * TICK, vehicle_state(2, k * TICK))
            assert one.wait_for(k * TICK, 2.0)
        assert one.wait_lost(2, 2.0)
    assert one.liveliness()[2].losses == 2
    assert one.counters().out_of_order == 0


def test_a_router_restart_loses_every_token_at_once_and_the_clients_are_back_within_2_s():
    endpoint = free_endpoint()
    prefix = "heliform/restart"
    router = start_router([endpoint])
    try:
        with (
            NeighbourLink(1, prefix=prefix, connect=[endpoint]) as one,
            NeighbourLink(2, prefix=prefix, connect=[endpoint]) as two,
        ):
            one.subscribe([2])
            two.subscribe([1])
            handshake(one, two)
            start = time.monotonic()
            router.close()
            assert one.wait_lost(2, 2.0) and two.wait_lost(1, 2.0)
            assert one.liveliness()[2].lost_at_s - start < 0.2
            router = start_router([endpoint])
            start = time.monotonic()
            handshake(one, two)  # the clients reconnect by themselves and redeclare everything
            assert time.monotonic() - start < 2.0
            two.publish(0, vehicle_state(2, 0))
            assert one.wait_for(0, 2.0)
            assert one.neighbour_array([2]).tobytes() == vehicle_state(2, 0).tobytes()
    finally:
        router.close()


def test_the_benchmark_prints_one_way_and_round_trip_latencies_as_json():
    result = subprocess.run(
        [sys.executable, "bench/neighbours.py", "--json", "--samples", "100"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    values = json.loads(result.stdout)
    assert values["samples"] == 100 and values["payload_bytes"] == 92
    one_way, round_trip = values["processes"]["one_way_us"], values["processes"]["round_trip_us"]
    assert 0.0 < one_way["median"] <= one_way["p99"] <= one_way["max"]
    assert one_way["median"] < round_trip["median"] < 20_000.0  # well inside a 5 ms outer tick on loopback


def test_two_peers_exchange_states_without_a_router():
    endpoint = free_endpoint()
    prefix = "heliform/peers"
    with (
        NeighbourLink(1, prefix=prefix, mode="peer", listen=[endpoint]) as one,
        NeighbourLink(2, prefix=prefix, mode="peer", connect=[endpoint]) as two,
    ):
        one.subscribe([2])
        two.subscribe([1])
        handshake(one, two)
        two.publish(0, vehicle_state(2, 0))
        one.publish(0, vehicle_state(1, 0))
        assert one.wait_for(0, 2.0) and two.wait_for(0, 2.0)
        assert one.neighbour_array([2]).tobytes() == vehicle_state(2, 0).tobytes()


def test_a_link_built_from_a_fleet_uses_its_prefix_routers_and_leader_id(router):
    text = f"""
    [fleet]
    name = "fleettest"
    scenario = "paper"
    [zenoh]
    connect = ["{router.listen[0]}"]
    [leader]
    system_id = 42
    """
    fleet = parse_fleet(Table.from_text(text, source="FLEET.toml"), ROOT)
    with NeighbourLink(1, fleet) as one, NeighbourLink(42, fleet) as leader:
        assert one.prefix == "heliform/fleettest" and leader.is_leader and not one.is_leader
        one.subscribe([], leader=True)
        leader.announce()
        handshake(one, leader)
        leader.publish(0, leader_state(0))
        assert one.wait_for(0, 2.0)
        assert one.subscribed == [42]
        assert one.leader_array().tobytes() == leader_state(0).tobytes()


def test_a_client_with_no_router_fails_within_its_300_ms_connect_timeout():
    start = time.perf_counter()
    with pytest.raises(zenoh.ZError):
        NeighbourLink(1, prefix="heliform/none", connect=[free_endpoint()], connect_timeout_s=0.3)
    assert 0.25 < time.perf_counter() - start < 1.0


def test_bad_arguments_are_refused_before_any_session_opens():
    with pytest.raises(ValueError):
        NeighbourLink(1, connect=["tcp/127.0.0.1:1"])  # no prefix
    with pytest.raises(ValueError):
        NeighbourLink(1, prefix="heliform/x")  # a client without routers
    with pytest.raises(ValueError):
        NeighbourLink(1, prefix="heliform/x", mode="router", listen=["tcp/127.0.0.1:1"])
    with pytest.raises(ValueError):
        NeighbourLink(0, prefix="heliform/x", connect=["tcp/127.0.0.1:1"])


def test_a_nonfinite_state_is_refused_at_publish_and_the_sequence_number_does_not_move(links):
    one, two = links(1), links(2)
    one.subscribe([2])
    two.subscribe([1])
    handshake(one, two)
    with pytest.raises(ValueError):
        two.publish(0, np.r_[vehicle_state(2, 0)[:8], math.inf])
    with pytest.raises(ValueError):
        two.publish(0, vehicle_state(2, 0)[:8])
    with pytest.raises(ValueError):
        one.subscribe([1])  # itself
    two.publish(0, vehicle_state(2, 0))
    assert one.wait_for(0, 2.0)
    assert one.sample(2).seq == 0
    assert two.counters().published == 1


def test_keys_put_the_variable_parts_last_as_whole_chunks():
    assert vehicle_key("heliform/demo", 3) == "heliform/demo/vehicle/3/state"
    assert leader_key("heliform/demo") == "heliform/demo/leader/state"
    assert alive_key("heliform/demo", 100) == "heliform/demo/alive/100"
    assert alive_key("heliform/demo", "*") == "heliform/demo/alive/*"
