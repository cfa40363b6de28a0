"""The mission gate's rules as pure code (``sitl.world_gate``, ``gcs_tools.missions.world_gate``):
the time a RUN_UNTIL asks for, a gate that only opens (a resent or late command changes nothing),
and a hold that ends the run as a named stall after ``GATE_STALL_S`` wall seconds.

The world's GCS face here has no socket (``GcsStream`` before ``open``: sends go nowhere, nothing
is received); datagrams a ground station would send are handed to the gate as its socket would.
"""

from __future__ import annotations

import math

import pytest

from gcs_tools.missions.world_gate import gate_time_us
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import WORLD_CMD_RUN_UNTIL, WORLD_SYSTEM_ID
from sitl.world_gate import GATE_STALL_S, WorldGate, run_until_us
from sitl.world_gcs import GcsStream

station = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def run_until(seconds: float, micro: float, target: int = WORLD_SYSTEM_ID):
    return mavlink.MAVLink_command_long_message(target, 1, WORLD_CMD_RUN_UNTIL, 0, seconds, micro, 0, 0, 0, 0, 0)


class Datagrams(GcsStream):
    """The world's GCS face, its socket replaced by a queue of (bytes, sender) the test fills."""

    def __init__(self) -> None:
        super().__init__([("127.0.0.1", 14550)])
        self.waiting: list[tuple[bytes, tuple]] = []

    def receive(self) -> list[tuple[bytes, tuple]]:
        out, self.waiting = self.waiting, []
        return out


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize(("param1", "param2", "us"), [
    (0.0, 0.0, 0),
    (12.0, 500_000.0, 12_500_000),
    (3.0, 999_999.0, 3_999_000),  # whole milliseconds: the microseconds below one are dropped
    (1.0, 1_500.0, 1_001_000),
])
def test_run_until_asks_for_whole_seconds_plus_microseconds_in_whole_milliseconds(param1, param2, us) -> None:
    assert run_until_us(param1, param2) == us


@pytest.mark.parametrize(("param1", "param2"), [
    (-1.0, 0.0), (1.5, 0.0), (1.0, -1.0), (1.0, 1e6), (1.0, 0.5), (math.nan, 0.0), (1.0, math.inf),
])
def test_run_until_with_a_negative_fractional_or_not_finite_parameter_asks_for_nothing(param1, param2) -> None:
    assert run_until_us(param1, param2) is None


def test_the_ground_station_rounds_a_gate_time_up_to_the_whole_millisecond() -> None:
    assert [gate_time_us(t) for t in (0, 1000, 1001, 1_999.6, 12_500_000.4, 12_500_001)] == [
        0, 1000, 2000, 2000, 12_500_000, 12_501_000]


def test_a_fresh_gate_holds_the_world_before_the_states_of_t_0() -> None:
    gate = WorldGate(Datagrams())
    assert gate.until_us == 0 and gate.blocks(0) and gate.blocks(2000)


def test_the_gate_only_opens_a_resent_or_older_run_until_changes_nothing() -> None:
    gate = WorldGate(Datagrams())
    gate.handle(run_until(5.0, 0.0))
    assert gate.until_us == 5_000_000
    assert not gate.blocks(4_998_000) and gate.blocks(5_000_000)
    gate.handle(run_until(5.0, 0.0))  # resent (its ACK was lost)
    gate.handle(run_until(3.0, 0.0))  # late, from before
    assert gate.until_us == 5_000_000
    gate.handle(run_until(5.0, 100_000.0))
    assert gate.until_us == 5_100_000 and gate.ignored == 0


def test_a_run_until_for_another_system_or_with_bad_parameters_leaves_the_gate_shut() -> None:
    gate = WorldGate(Datagrams())
    gate.handle(run_until(5.0, 0.0, target=1))
    gate.handle(run_until(-5.0, 0.0))
    gate.handle(run_until(5.0, math.nan))
    gate.handle(mavlink.MAVLink_command_long_message(WORLD_SYSTEM_ID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                     1, 0, 0, 0, 0, 0, 0))
    assert gate.until_us == 0 and gate.ignored == 2


def test_the_gate_reads_run_until_from_datagrams_and_counts_garbage_without_raising() -> None:
    gcs = Datagrams()
    gate = WorldGate(gcs)
    gcs.waiting = [(b"garbage, not a frame", ("127.0.0.1", 14550)),
                   (run_until(2.0, 250_000.0).pack(station), ("127.0.0.1", 14550))]
    gate.serve()
    assert gate.until_us == 2_250_000 and gate.malformed == 1


def test_a_hold_ends_when_a_ground_station_opens_the_gate_after_3_wall_s() -> None:
    gcs, clock = Datagrams(), FakeClock()
    gate = WorldGate(gcs, stall_s=GATE_STALL_S)

    def poll(_timeout_s: float) -> None:  # the world serving its links for a wall millisecond
        clock.now += 0.001
        if clock.now >= 103.0 and not gcs.waiting:
            gcs.waiting.append((run_until(1.0, 0.0).pack(station), ("127.0.0.1", 14550)))

    assert gate.hold(0, poll, lambda: False, clock=clock) is None
    assert gate.until_us == 1_000_000 and gate.holds == 1
    assert gate.hold_s == pytest.approx(3.0, abs=0.002)


def test_a_gate_nobody_opens_ends_the_run_after_120_wall_s_named_as_a_stall_with_its_time() -> None:
    clock = FakeClock()
    gate = WorldGate(Datagrams())

    def poll(_timeout_s: float) -> None:
        clock.now += 0.25

    why = gate.hold(7_500_000, poll, lambda: False, clock=clock)
    assert GATE_STALL_S == 120.0
    assert why == "mission gate: held at t=7.500 s for 120 wall s without a ground station letting it run (stalled)"
    assert gate.hold_s == pytest.approx(120.0, abs=0.25)


def test_a_world_stopped_while_held_ends_the_hold_without_a_stall() -> None:
    clock = FakeClock()
    gate = WorldGate(Datagrams())
    stop = {"now": False}

    def poll(_timeout_s: float) -> None:
        clock.now += 1.0
        stop["now"] = clock.now >= 110.0

    assert gate.hold(0, poll, lambda: stop["now"], clock=clock) is None
    assert gate.blocks(0)  # still shut: the caller sees the world stopping


def test_a_torn_frame_costs_only_its_own_datagram_and_the_next_run_until_is_taken() -> None:
    gcs = Datagrams()
    gate = WorldGate(gcs)
    whole = run_until(2.0, 250_000.0).pack(station)
    gcs.waiting = [(whole[:20], ("127.0.0.1", 14550)),  # a datagram cut short on its way
                   (run_until(3.0, 0.0).pack(station), ("127.0.0.1", 14550))]
    gate.serve()
    assert gate.until_us == 3_000_000 and gate.malformed == 1
