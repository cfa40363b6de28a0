"""A slow machine makes a lockstep run slower, never makes it fail: the rules of its waits.

The world's connect wait (``sitl.world_connect.ConnectWait``), the followers-ready wait and a
mission's silent-fleet rule (``gcs_tools.missions.deadline``, ``MissionRunner.silence``) run here on
injected clocks: the world of these tests runs at a tenth of real time, with controllers that
connect 40 wall seconds apart (the old rule gave up 30 s after the start), without waiting a second.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from gcs_tools.missions.deadline import STALL_S, LinkDeadline, raw_link_time_us
from gcs_tools.missions.script import LINK_SILENCE_S, MissionRunner, load_mission, shipped_mission
from gcs_tools.station.vehicle_state import VehicleState
from heliform.mavlink import heliform_dialect as mavlink
from sitl.world import World
from sitl.world_connect import CONNECT_STALL_S, ConnectWait


class FakeClock:
    """Wall seconds that move only when the test says."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_controllers_connecting_40_wall_s_apart_never_stall_the_worlds_connect_wait() -> None:
    clock = FakeClock()
    wait = ConnectWait(clock=clock)
    for connected in range(5):  # four followers and the leader, one every 40 s: 160 s in all
        assert wait.update(connected) > 0.0, f"stalled with {connected} up after {clock.now - 1000.0:g} s"
        clock.now += 40.0
    assert wait.update(5) == pytest.approx(CONNECT_STALL_S)


def test_the_connect_wait_stalls_only_after_120_wall_s_without_a_new_connection() -> None:
    clock = FakeClock()
    wait = ConnectWait(clock=clock)
    wait.update(2)
    clock.now += 119.0
    assert wait.update(2) == pytest.approx(1.0)
    clock.now += 1.0
    assert wait.update(2) <= 0.0
    assert wait.stalled_text("vehicles 1, 3") == "no progress for 120 wall s: vehicles 1, 3 stalled (not connected)"


def test_the_worlds_default_connect_wait_is_the_120_s_stall_guard() -> None:
    import inspect

    assert CONNECT_STALL_S == 120.0
    assert inspect.signature(World).parameters["connect_timeout_s"].default == CONNECT_STALL_S


@pytest.mark.parametrize(("wall_per_sim_s", "sim_s", "expected"), [
    (10.0, 29.0, None),        # a tenth of real time: 290 wall s and still within the 30 simulated s
    (10.0, 30.0, "timeout"),   # the deadline is simulated time
    (0.01, 30.0, "timeout"),   # a hundred times real time: 0.3 wall s
])
def test_the_followers_ready_wait_counts_simulated_seconds_whatever_the_speed(wall_per_sim_s, sim_s,
                                                                               expected) -> None:
    clock = FakeClock()
    deadline = LinkDeadline(30.0, lockstep=True, clock=clock)
    result = None
    for k in range(int(sim_s * 10) + 1):  # a stamp every 0.1 simulated s
        clock.now = 1000.0 + k * 0.1 * wall_per_sim_s
        result = deadline.check(5_000_000 + k * 100_000)
        if result is not None:
            break
    assert result == expected


def test_a_link_clock_that_stops_is_a_stall_after_120_wall_s_named_with_its_time() -> None:
    clock = FakeClock()
    deadline = LinkDeadline(30.0, lockstep=True, clock=clock)
    assert deadline.check(8_000_000) is None
    clock.now += STALL_S - 1.0
    assert deadline.check(8_000_000) is None
    clock.now += 1.0
    assert deadline.check(8_000_000) == "stalled"
    assert deadline.describe("stalled") == "no progress for 120 wall s: the fleet's link clock stalled at t=8.0 s"


def test_in_real_time_the_ready_wait_keeps_its_wall_clock_deadline() -> None:
    clock = FakeClock()
    deadline = LinkDeadline(30.0, lockstep=False, clock=clock)
    clock.now += 29.9
    assert deadline.check(0) is None
    clock.now += 0.1
    assert deadline.check(0) == "timeout" and deadline.describe("timeout") == "within 30 wall s"


def fleet_view(*ids: int) -> SimpleNamespace:
    """What MissionRunner.silence reads of a ground station: its VehicleStates by id."""
    return SimpleNamespace(vehicles={i: VehicleState(i) for i in ids})


def heartbeat(autopilot: int = mavlink.MAV_AUTOPILOT_GENERIC):
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HELICOPTER, autopilot, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def hear(gs: SimpleNamespace, ids: tuple[int, ...], link_s: float, wall: float) -> None:
    for i in ids:
        v = gs.vehicles[i]
        v.heartbeat, v.heartbeat_wall, v.link_time_us, v.link_time_wall = heartbeat(), wall, round(link_s * 1e6), wall


def runner(gs: SimpleNamespace, clock: FakeClock, lockstep: bool = True) -> MissionRunner:
    r = MissionRunner(gs, load_mission(shipped_mission("demo")), lambda line: None, lockstep=lockstep, clock=clock)
    r.followers = [1, 2]
    return r


def test_followers_heard_once_a_simulated_second_are_not_silent_at_a_tenth_of_real_time() -> None:
    clock, gs = FakeClock(), fleet_view(1, 2, 100)
    r = runner(gs, clock)
    for k in range(10):  # a heartbeat each simulated second = every 10 wall s
        clock.now = 1000.0 + 10.0 * k
        hear(gs, (1, 2, 100), float(k), clock.now)
        assert r.silence() == "", k


def test_followers_silent_for_5_simulated_s_while_the_leader_goes_on_are_the_fleet_gone() -> None:
    clock, gs = FakeClock(), fleet_view(1, 2, 100)
    r = runner(gs, clock)
    hear(gs, (1, 2, 100), 10.0, clock.now)
    assert r.silence() == ""
    clock.now += 1.0  # a hundred times real time: 5.1 simulated s in 51 ms of wall time
    hear(gs, (100,), 10.0 + LINK_SILENCE_S + 0.1, clock.now)
    assert r.silence() == "no follower heard for 5 simulated s (link clock t=15.1 s)"


def test_a_mission_wait_whose_link_clock_stops_fails_as_a_stall_after_120_wall_s() -> None:
    clock, gs = FakeClock(), fleet_view(1, 2)
    r = runner(gs, clock)
    hear(gs, (1, 2), 8.0, clock.now)
    assert r.silence() == ""
    clock.now += 119.0
    assert r.silence() == ""
    clock.now += 1.0
    assert r.silence() == "no progress for 120 wall s: the fleet's link clock stalled at t=8.0 s"


def test_in_real_time_a_follower_silent_for_5_wall_s_is_the_fleet_gone() -> None:
    clock, gs = FakeClock(), fleet_view(1, 2)
    r = runner(gs, clock, lockstep=False)
    import time

    hear(gs, (1, 2), 8.0, time.monotonic() - 6.0)
    assert r.silence() == "no follower heard for 5 s"


def test_the_link_clock_is_the_newest_stamp_of_any_node_but_the_world() -> None:
    gs = fleet_view(1, 2, 250)
    gs.vehicles[250].heartbeat = heartbeat(mavlink.MAV_AUTOPILOT_INVALID)
    gs.vehicles[1].link_time_us, gs.vehicles[2].link_time_us, gs.vehicles[250].link_time_us = 3, 7, 99
    assert raw_link_time_us(gs.vehicles) == 7
