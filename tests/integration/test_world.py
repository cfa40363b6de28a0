"""The world (sitl.world) over real loopback sockets, with fake controllers (tests/support/hil_client.py).

The world runs in a thread of the test process and the fake controllers in another, on real
TCP or UDP sockets; tests/integration/test_world_cli.py runs it as a real process.
"""

from __future__ import annotations

import functools
import math
import select
import socket
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from heliform.fleet import load_fleet
from heliform.hil import controls_to_inputs
from heliform.scenario import load_scenario
from sitl.disturbances import disturbance_from_table
from sitl.fleet import FleetPlant
from sitl.world import World, initial_states
from tests.support.hil_client import FakeFleet, trim_controls, write_fleet


@dataclass
class Flight:
    world: World
    summary: dict
    fake: FakeFleet
    logs: list[tuple[float, str]]
    gcs: list
    ended_wall: float  # time.monotonic() when world.run returned

    def log_time(self, text: str) -> float:
        return next(t for t, line in self.logs if text in line)

    def vehicle(self, system_id: int) -> dict:
        return next(v for v in self.summary["vehicles"] if v["system_id"] == system_id)


def fly(folder: Path, duration: float | None, *, start: str = "scenario", fake: dict | None = None,
        connect_timeout_s: float = 10.0, during=None, gcs: bool = False, **fleet_fields) -> Flight:
    """Run a world for ``duration`` simulated seconds against a fake fleet; return what happened."""
    gcs_sock = None
    if gcs:
        gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs_sock.bind(("127.0.0.1", 0))
        fleet_fields["gcs_port"] = gcs_sock.getsockname()[1]
    fleet = load_fleet(write_fleet(folder, **fleet_fields))
    logs: list[tuple[float, str]] = []
    world = World(fleet, start, connect_timeout_s=connect_timeout_s, record_every=1,
                  log=lambda text: logs.append((time.monotonic(), text)))
    world.open()
    result = {}

    def run() -> None:
        result["summary"] = world.run(duration)
        result["ended_wall"] = time.monotonic()

    thread = threading.Thread(target=run, daemon=True)
    fake_fleet = FakeFleet(fleet, **(fake or {}))
    thread.start()
    try:
        fake_fleet.start()
        if during is not None:
            during(world, fake_fleet)
        thread.join(60.0)
        assert not thread.is_alive(), "the world did not end"
    finally:
        world.stop()
        thread.join(5.0)
        fake_fleet.stop()
        world.close()
    messages = []
    if gcs_sock is not None:
        parser = mavlink.MAVLink(None)
        while select.select([gcs_sock], [], [], 0.0)[0]:
            messages += parser.parse_buffer(gcs_sock.recv(65536)) or []
        gcs_sock.close()
    return Flight(world, result["summary"], fake_fleet, logs, messages, result["ended_wall"])


def wait_for(condition, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.002)


def wobble(fleet_trim: list[float]):
    """A deterministic policy: hover trim plus a small time-dependent flapping command."""
    def policy(t_us: int) -> tuple[list[float], float]:
        c = list(fleet_trim)
        c[2] += 0.01 * math.sin(t_us * 1e-5)
        return c, 0.0
    return policy


@functools.cache
def reference_flight(transport: str = "tcp") -> dict[str, np.ndarray]:
    """0.2 s of the paper scenario with the wobbling policy on every follower (cached per transport)."""
    folder = Path(tempfile.mkdtemp(prefix="heliform-world-"))
    fleet = load_fleet(write_fleet(folder))
    policy = wobble(trim_controls(fleet))
    flight = fly(folder, 0.2, transport=transport, fake={"policies": dict.fromkeys(fleet.system_ids, policy)})
    assert flight.summary["status"] == "ok"
    return flight.world.recording()


# -- plant and initial states ---------------------------------------------------------------------------
def test_a_sitl_run_equals_the_in_process_plant_stepped_with_the_decoded_inputs_bit_for_bit():
    rec = reference_flight()
    scenario = load_scenario("paper")
    n, dt = scenario.n, 1e-3
    x0 = initial_states(scenario)
    plant = FleetPlant([scenario.true_airframe] * n, x0, dt=dt,
                       disturbance=disturbance_from_table(scenario.root, n, scenario.seed, dt))
    assert len(rec["t"]) == 200
    for k in range(200):
        np.testing.assert_array_equal(rec["x"][k], plant.x)
        plant.step(rec["u"][k])
    trim = trim_controls(load_fleet(write_fleet(Path(tempfile.mkdtemp()))))
    expected_u0 = controls_to_inputs(np.float32(wobble(trim)(0)[0]).tolist(), scenario.true_airframe)
    np.testing.assert_array_equal(rec["u"][0, 0], expected_u0)
    np.testing.assert_array_equal(rec["t"], np.arange(200) * 1e-3)


def test_two_identical_lockstep_runs_record_bit_identical_trajectories(tmp_path):
    first = reference_flight()
    fleet = load_fleet(write_fleet(tmp_path))
    policy = wobble(trim_controls(fleet))
    again = fly(tmp_path, 0.2, fake={"policies": dict.fromkeys(fleet.system_ids, policy)}).world.recording()
    for key in ("t", "x", "u", "on_ground"):
        assert np.array_equal(first[key], again[key]), key


def test_the_udp_transport_flies_the_same_trajectory_as_tcp():
    tcp, udp = reference_flight("tcp"), reference_flight("udp")
    assert np.array_equal(tcp["x"], udp["x"]) and np.array_equal(tcp["u"], udp["u"])


# -- streaming --------------------------------------------------------------------------------------------
def test_the_world_streams_odometry_every_1000_us_with_the_plants_float32_state_and_the_leader_gets_zeros(
        tmp_path):
    flight = fly(tmp_path, 0.2)
    assert flight.summary["status"] == "ok" and flight.summary["steps"] == 200
    rec = flight.world.recording()
    for sid in (1, 2, 3, 4, 100):
        c = flight.fake[sid]
        assert c.odometry_us == list(range(0, 200_000, 1000))
        assert flight.vehicle(sid)["answered"] == 200
    c = flight.fake[3]
    last = c.last_odometry
    x = rec["x"][199, 2]
    got = [last.x, last.y, last.z, last.vx, last.vy, last.vz, last.rollspeed, last.pitchspeed, last.yawspeed]
    np.testing.assert_array_equal(np.float32(got), np.float32(x[[0, 1, 2, 3, 4, 5, 9, 10, 11]]))
    assert (c.counts["HIL_SENSOR"], c.counts["HIL_GPS"], c.counts["HIL_STATE_QUATERNION"]) == (50, 2, 10)
    leader = flight.fake[100]
    assert [leader.last_odometry.x, leader.last_odometry.y, leader.last_odometry.z] == [0.0, 0.0, 0.0]
    assert list(leader.last_odometry.q) == [1.0, 0.0, 0.0, 0.0]
    assert "HIL_SENSOR" not in leader.counts


def test_the_world_time_does_not_move_while_one_vehicle_delays_its_answer_by_0_4_s(tmp_path):
    trim = None

    def slow_at_50_ms(t_us):
        return trim, (0.4 if t_us == 50_000 else 0.0)

    def during(world, fake):
        wait_for(lambda: fake[1].odometry_us and fake[1].odometry_us[-1] >= 50_000)
        time.sleep(0.2)
        assert world.plant.steps == 50
        assert fake[1].odometry_us[-1] == 50_000

    fleet = load_fleet(write_fleet(tmp_path))
    trim = trim_controls(fleet)
    flight = fly(tmp_path, 0.1, fake={"policies": {2: slow_at_50_ms}}, during=during)
    assert flight.summary["status"] == "ok" and flight.summary["steps"] == 100
    answered_50 = dict(flight.fake[2].answers)[50_000]
    arrivals = dict(zip(flight.fake[1].odometry_us, flight.fake[1].odometry_wall, strict=True))
    assert arrivals[51_000] >= answered_50
    assert arrivals[51_000] - arrivals[50_000] >= 0.38


def test_a_silent_vehicle_is_named_within_the_step_timeout_in_the_log_and_a_statustext_to_gcs_and_others(
        tmp_path):
    fleet = load_fleet(write_fleet(tmp_path))
    trim = trim_controls(fleet)
    flight = fly(tmp_path, 1.0, gcs=True, step_timeout_s=0.3, on_timeout="fail",
                 fake={"policies": {3: lambda t_us: (trim if t_us < 100_000 else None, 0.0)}})
    s = flight.summary
    assert (s["status"], s["exit_code"], s["culprits"], s["steps"]) == ("failed", 1, [3], 100)
    assert "vehicle 3" in s["reason"]
    v3 = flight.vehicle(3)
    assert (v3["status"], v3["event_t_s"], v3["reason"]) == ("timeout", 0.1, "did not answer")
    text = "world: vehicle 3 did not answer at t=0.100 s"
    last_tick = flight.fake[3].odometry_wall[-1]
    assert flight.fake[3].odometry_us[-1] == 100_000
    # the step timeout is 0.3 s; the two clocks are read in different threads (a few ms apart)
    assert 0.3 - 0.02 <= flight.log_time(text) - last_tick <= 0.3 + 0.5
    status = [m for m in flight.gcs if m.get_type() == "STATUSTEXT"]
    assert [(m.text, m.severity, m.get_srcSystem()) for m in status] == [(text, 2, 250)]
    assert [m for m in flight.gcs if m.get_type() == "HEARTBEAT"] == []  # the world is no vehicle to a GCS
    for sid in (1, 2, 4, 100):
        assert flight.fake[sid].statustexts == [text]
    assert flight.fake[3].statustexts == []


def test_with_on_timeout_drop_the_others_keep_stepping_and_the_dropped_vehicle_falls_to_the_ground(tmp_path):
    fleet = load_fleet(write_fleet(tmp_path))
    trim = trim_controls(fleet)
    flight = fly(tmp_path, 2.0, step_timeout_s=0.2, on_timeout="drop",
                 fake={"policies": {2: lambda t_us: (trim if t_us < 100_000 else None, 0.0)}})
    s = flight.summary
    assert (s["status"], s["exit_code"], s["steps"], s["culprits"]) == ("ok", 0, 2000, [2])
    v2 = flight.vehicle(2)
    assert (v2["status"], v2["event_t_s"], v2["on_ground"], v2["z_m"]) == ("dropped", 0.1, True, 0.0)
    assert len(flight.fake[2].odometry_us) == 101
    for sid in (1, 3, 4, 100):
        assert len(flight.fake[sid].odometry_us) == 2000
        assert flight.vehicle(sid)["status"] == "flying"
    rec = flight.world.recording()
    assert np.all(rec["u"][101:, 1] == 0.0)
    assert rec["x"][100, 1, 2] < -10.0
    touchdown = np.flatnonzero(rec["on_ground"][:, 1])[0]
    assert 1.4 < rec["t"][touchdown] < 1.8  # from 10.75 m: 0.1 s + sqrt(2 * 10.75 / 9.81) = 1.58 s
    assert np.all(rec["x"][touchdown:, 1, 2] == 0.0)


def test_malformed_input_is_counted_and_neither_crashes_nor_stalls_the_world(tmp_path):
    rng = np.random.default_rng(7)
    fleet = load_fleet(write_fleet(tmp_path))
    trim = trim_controls(fleet)
    bad_crc = bytearray(mavlink.MAVLink(None, 1, 1).hil_actuator_controls_encode(1, trim, 128, 1).pack(
        mavlink.MAVLink(None, 1, 1)))
    bad_crc[-2] ^= 0x55

    def noise(t_us):
        return rng.bytes(40) + bytes(bad_crc) if t_us % 10_000 == 0 else b""

    def nan_at_50_ms(t_us):
        return ([math.nan, *trim[1:]] if t_us == 50_000 else trim), 0.0

    flight = fly(tmp_path, 0.2, step_timeout_s=2.0, fake={"noises": {1: noise}, "policies": {2: nan_at_50_ms}})
    s = flight.summary
    assert (s["status"], s["steps"]) == ("ok", 200)  # no step waited out its timeout: one would fail the run
    c1, c2 = flight.vehicle(1)["counters"], flight.vehicle(2)["counters"]
    assert c1["bad_crc"] >= 20 and c1["malformed"] >= 20 and c1["controls"] == 200
    assert c2["nan_controls"] == 1
    rec = flight.world.recording()
    assert np.all(np.isfinite(rec["x"])) and np.all(np.isfinite(rec["u"]))
    assert rec["u"][50, 1, 0] == rec["u"][49, 1, 0]  # the NaN channel held the previous command


def test_a_controller_that_reconnects_mid_step_gets_the_step_again_and_the_run_completes(tmp_path):
    fleet = load_fleet(write_fleet(tmp_path))
    trim = trim_controls(fleet)
    gone = threading.Event()

    def vanish_at_50_ms(t_us):
        if t_us == 50_000 and not gone.is_set():
            gone.set()
            return None, 0.0
        return trim, 0.0

    def during(world, fake):
        assert gone.wait(10.0)
        c = fake[1]
        old, c.sock = c.sock, None
        # shutdown sends the FIN now: close alone waits for the fake's serving thread to leave the select
        # that holds the socket (up to 50 ms), and a world that sees the new connection first refuses it
        old.shutdown(socket.SHUT_RDWR)
        old.close()
        c.connect()

    flight = fly(tmp_path, 0.1, step_timeout_s=3.0, fake={"policies": {1: vanish_at_50_ms}}, during=during)
    assert (flight.summary["status"], flight.summary["steps"]) == ("ok", 100), flight.summary["reason"]
    assert flight.vehicle(1)["counters"]["connects"] == 2
    assert flight.fake[1].odometry_us.count(50_000) == 2


# -- start-up and pacing -----------------------------------------------------------------------------------
def test_the_world_names_who_is_missing_when_no_one_more_connects_within_the_stall_guard(tmp_path):
    flight = fly(tmp_path, 1.0, connect_timeout_s=0.5, fake={"only": [1, 2, 3, 100]})
    s = flight.summary
    assert (s["status"], s["exit_code"], s["steps"], s["culprits"]) == ("failed", 1, 0, [4])
    assert s["reason"] == "no progress for 0.5 wall s: vehicle 4 stalled (not connected)"
    assert flight.vehicle(4)["status"] == "missing"


def test_an_idle_fleet_on_the_ground_stays_at_z_0_and_lifts_off_with_10_percent_more_than_hover_thrust(tmp_path):
    idle = fly(tmp_path, 0.3, start="ground", fake={"controls": [0.0] * 16})
    assert idle.summary["status"] == "ok"
    assert all(v["on_ground"] and v["z_m"] == 0.0 for v in idle.summary["vehicles"] if v["role"] == "follower")
    assert np.all(idle.world.recording()["x"][:, :, 2] == 0.0)
    fleet = load_fleet(write_fleet(tmp_path))
    up = fly(tmp_path, 0.3, start="ground", fake={"controls": trim_controls(fleet, 1.1)})
    z = up.world.plant.x[:, 2]
    assert np.all(z < -0.02) and not up.world.plant.on_ground.any()  # 0.1 g for 0.3 s: about -0.044 m


def assert_every_answer_applied(flight: Flight) -> None:
    """How many answers the fake manages depends on how busy the machine is; what the world owes is to
    apply every answer that reached it: all those sent 50 ms before its end, none it was not sent."""
    for v in flight.summary["vehicles"]:
        sent = [wall for _, wall in flight.fake[v["system_id"]].answers]
        settled = sum(wall < flight.ended_wall - 0.05 for wall in sent)
        assert settled <= v["answered"] <= len(sent), (v["system_id"], settled, v["answered"], len(sent))


def test_the_realtime_clock_never_runs_ahead_of_1x_counts_its_late_steps_and_applies_every_answer(tmp_path):
    flight = fly(tmp_path, 1.0, clock="realtime")
    s = flight.summary
    assert s["status"] == "ok" and s["steps"] == 1000
    # Idle it flies 1.00x; a busy machine slows it, and then it must say so in its late steps.
    rtf, late = s["real_time_factor"], s["late_steps"]
    assert rtf <= 1.01 and (rtf >= 0.95 or late >= 10), (rtf, late)
    assert_every_answer_applied(flight)
    assert all(v["answered"] > 0 for v in s["vehicles"]), s["vehicles"]


def test_a_realtime_world_stalled_for_0p3_s_still_reads_its_links_before_every_step_of_its_catch_up(tmp_path):
    polled: dict[int, int] = {}  # step -> times the world served its links since the step before

    def stall_once(world, fake):  # what a busy machine does to a world: one long stall mid-flight
        stepper, integrate, hil, poll = world.stepper, world.stepper._integrate, world.hil, world.hil.poll
        since = [0]

        def counted_poll(*args, **kwargs):
            since[0] += 1
            return poll(*args, **kwargs)

        def slow(k):
            polled[k], since[0] = since[0], 0
            if k == 200 and len(polled) > 1:
                time.sleep(0.3)
            return integrate(k)
        hil.poll, stepper._integrate = counted_poll, slow

    flight = fly(tmp_path, 1.0, clock="realtime", during=stall_once)
    s = flight.summary
    assert s["status"] == "ok" and s["steps"] == 1000 and s["max_late_s"] >= 0.25
    # The ~250 steps after the stall run late, back to back: each still reads what has arrived first.
    catch_up = [polled[k] for k in range(201, 400) if k in polled]
    assert len(catch_up) > 150 and min(catch_up) >= 1, catch_up[:10]
    assert_every_answer_applied(flight)


def test_lockstep_at_speed_0_5_never_runs_ahead_of_half_real_time(tmp_path):
    flight = fly(tmp_path, 0.3, speed=0.5)
    rtf = flight.summary["real_time_factor"]
    # the bound under test is the upper one; the lower only says pacing is not absurdly slow
    # (0.31 was measured while other test suites loaded both cores)
    assert 0.2 <= rtf <= 0.5 * 1.002


def test_with_exchange_due_followers_get_states_only_when_a_loop_runs_and_the_leader_at_outer_ticks(tmp_path):
    from heliform.schedule import LoopSchedule

    flight = fly(tmp_path, 0.1, exchange="due")
    schedule = LoopSchedule.from_scenario(flight.world.fleet.scenario)
    assert flight.summary["status"] == "ok" and flight.summary["steps"] == 100
    follower_times = [t for t in range(0, 100_000, 1000) if schedule.follower_due(t)]
    leader_times = [t for t in range(0, 100_000, 1000) if schedule.leader_due(t)]
    assert len(follower_times) == 60 and len(leader_times) == 20  # 500 Hz inner, 200 Hz outer, 1 kHz plant
    for sid in (1, 2, 3, 4):
        assert flight.fake[sid].odometry_us == follower_times
    assert flight.fake[100].odometry_us == leader_times
