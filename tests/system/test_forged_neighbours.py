"""Forged neighbour states against a flying fleet (issue 22, attack 3; docs/security.md), real processes.

The smallest fleet that shows it: the leader and two followers (the leader feeds both, 1 feeds 2), lockstep
as fast as it goes, the leader flying north at 0.5 m/s at 10 m, the followers starting in their slots. A rogue
Zenoh session of the test on the fleet's router hears the genuine samples and puts, in the real encoding
(:mod:`fcs.state_codec`, :mod:`fcs.neighbour_keys`):

- **forgeries**: for every genuine leader sample of ``t`` in the attack window, a valid-looking leader sample
  10 m east of the real one for the next two outer ticks (``t + 5 ms``: the issue's forgery, which races the
  genuine one; ``t + 10 ms``: always there first, the genuine one is two lockstep ticks away, and still within
  the store's lookahead), its sequence number the next one;
- **the flood**: once, 32 samples on the leader's key and 32 on vehicle 1's, copies of a genuine state
  stamped 100 s ahead and after (the 16-slot buffers used to fill with them and evict every genuine sample).

Unsecured fleet: the store refuses what it can judge (implausible, from the future) and counts it
(``SYS_STATUS.errors_count3`` at the ground station on the fleet's GCS endpoint), a forgery that comes after
the genuine sample of its tick is a detected conflict and the vehicle holds; the world's truth (its record)
never has a follower pulled toward the forged leader, and after the flood the vehicles fly the formation on.
Secured fleet (the default of ``heli-fleet up``): an anonymous session cannot connect, one with another
process's credentials connects but the router's access control drops every put on the leader's and vehicle
1's keys (its denial lines name them): nothing reaches a vehicle, nothing is counted there.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import zenoh
from pymavlink.dialects.v20 import common as mavlink

from fcs.neighbour_keys import leader_key, vehicle_key
from fcs.state_codec import KIND_LEADER, KIND_VEHICLE, StateSample, decode, encode_leader, encode_vehicle
from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.secure import secure_generated_fleet
from gcs_tools.fleet.up import start_fleet
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.world_record import recording_from_world
from heliform.fleet import Fleet, load_fleet
from heliform.zenoh_config import zenoh_config
from heliform.zenoh_security import SessionSecurity
from tests.support import fleet_ports
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink

#: leader -> 1, leader -> 2, 1 -> 2; the leader flies north at 0.5 m/s (an arc of radius 100 m), 10 m up
SCENARIO = """[scenario]
name = "forged3"
description = "the leader and two followers, line abreast 4 m apart, flying north at 0.5 m/s"
duration_s = 60.0
seed = 0

[graph]
adjacency = [[0, 0], [1, 0]]
leader = [1, 1]

[formation]
slots_ned_m = [[0.0, -2.0, 0.0], [0.0, 2.0, 0.0]]

[leader]
type = "arc"
radius_m = 100.0
omega_rad_s = 0.005
z0_m = -10.0
climb_rate_mps = 0.0

[initial]
type = "slots"
"""

TICK_US = 5000  # the outer period
EAST_M = 10.0  # where the forged leader is, east of the real one
DURATION_S = 6.0  # simulated
ATTACK_S = 2.0  # formed by then (checked)
FORGE_UNTIL_S = 4.5
FLOOD_N = 32
FLOOD_AHEAD_US = 100_000_000


@dataclass
class Rogue:
    """The attacker: a Zenoh session on the fleet's router that hears the leader's and vehicle 1's genuine
    samples (a thread answers each) and puts forgeries (:data:`EAST_M` east, the next two ticks, for genuine
    leader samples of ``forge`` = [from, until) s) and, at the first genuine sample of each at or after
    ``flood_s``, :data:`FLOOD_N` far-future copies on its key. ``user``: whose credentials it presents (a
    secured fleet)."""

    fleet: Fleet
    user: str | None = None
    forge: tuple[float, float] | None = None
    flood_s: float | None = None
    sent: dict[str, int] = field(default_factory=lambda: {"forged": 0, "flood leader": 0, "flood 1": 0})

    def __post_init__(self) -> None:
        prefix = self.fleet.key_prefix()
        self.leader_id = self.fleet.leader_system_id
        self.keys = {self.leader_id: leader_key(prefix), 1: vehicle_key(prefix, 1)}
        security = None if self.user is None else self.fleet.zenoh_security.node_session(self.user)
        self.session = zenoh.open(zenoh_config("client", connect=self.fleet.zenoh_connect, security=security))
        self.heard: queue.SimpleQueue = queue.SimpleQueue()
        self.mine: set[bytes] = set()  # what this session put (heard back)
        self.flooded: set[int] = set()
        self.subscribers = [self.session.declare_subscriber(
            key, lambda s, sender=sender: self.heard.put((sender, s.payload.to_bytes())))
            for sender, key in self.keys.items()]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="rogue", daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        for s in self.subscribers:
            s.undeclare()
        self.session.close()

    def _put(self, sender: int, payload: bytes, what: str) -> None:
        self.mine.add(payload)
        self.session.put(self.keys[sender], payload)
        self.sent[what] += 1

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                sender, payload = self.heard.get(timeout=0.05)
            except queue.Empty:
                continue
            if payload in self.mine:
                continue
            state = decode(payload, sender, KIND_LEADER if sender == self.leader_id else KIND_VEHICLE)
            t = state.t_us * 1e-6
            if self.flood_s is not None and t >= self.flood_s and sender not in self.flooded:
                self.flooded.add(sender)
                what = "flood leader" if sender == self.leader_id else "flood 1"
                for k in range(FLOOD_N):
                    self._put(sender, self._encode(state, k + 1, state.t_us + FLOOD_AHEAD_US + k * TICK_US,
                                                   state.fields), what)
            if sender == self.leader_id and self.forge is not None and self.forge[0] <= t < self.forge[1]:
                for k in (1, 2):
                    self._put(sender, self._encode(state, k, state.t_us + k * TICK_US, forged(state, k)), "forged")

    def _encode(self, state: StateSample, dseq: int, t_us: int, fields: np.ndarray) -> bytes:
        encode = encode_leader if state.sender == self.leader_id else encode_vehicle
        return encode(state.sender, state.seq + dseq, t_us, fields, state.status)


def forged(state: StateSample, ticks: int) -> np.ndarray:
    """The leader's state ``ticks`` outer ticks after ``state`` (constant acceleration), :data:`EAST_M` east."""
    dt = ticks * TICK_US * 1e-6
    p, v, a = state.fields[0:3], state.fields[3:6], state.fields[6:9]
    out = np.array(state.fields)
    out[0:3] = p + v * dt + 0.5 * a * dt * dt + [0.0, EAST_M, 0.0]
    out[3:6] = v + a * dt
    return out


@dataclass
class Flight:
    """What a run left: the world's truth, the ground station's log, the processes' logs, the rogue's counts."""

    fleet: Fleet
    rec: object
    gs: MavlinkRecorder
    logs: dict[str, str]
    sent: dict[str, int]

    def refused(self, system_id: int) -> int:
        """The vehicle's last ``SYS_STATUS.errors_count3``: neighbour samples refused for their content."""
        return [m.errors_count3 for m in self.gs.by_type["SYS_STATUS"] if m.get_srcSystem() == system_id][-1]

    def texts(self, system_id: int) -> str:
        return " | ".join(self.gs.statustexts(system_id))

    def east_of_slot_m(self) -> np.ndarray:
        """``(T, 2)``: each follower's east offset from its slot around the real leader, m (world truth)."""
        rec = self.rec
        return (rec.x[:, :, 0:3] - rec.delta - rec.leader[:, None, 0:3])[:, :, 1]


def fly(tmp_path: Path, secured: bool, rogue_args: dict, before_rogue=None) -> Flight:
    """Fly the fleet :data:`DURATION_S` simulated seconds with a :class:`Rogue` of ``rogue_args`` on its router
    from the start (``before_rogue(fleet)`` first); return the flight, checked to be in formation at
    :data:`ATTACK_S`."""
    (tmp_path / "forged3.toml").write_text(SCENARIO)
    ports = fleet_ports(18000)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "forged3.toml", speed=0.0, on_timeout="fail",
                                  step_timeout_s=2.0, **ports)
    if secured:
        secure_generated_fleet(fleet_path)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    gs = MavlinkRecorder(ports["gcs_port"])
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", str(DURATION_S), "--record", str(record)],
                            ["--autostart", "formation"])
        if before_rogue is not None:
            before_rogue(fleet)
        rogue = Rogue(fleet, **rogue_args)
        try:
            procs.wait_for_line(world, "participants up", 90)
            end = time.monotonic() + 120
            while world.process.poll() is None:
                assert time.monotonic() < end, "the world did not finish"
                gs.pump(0.1)
        finally:
            rogue.close()
        gs.pump(0.3)
        assert world.process.wait(10) == 0, world.log_path.read_text()[-2000:]
    logs = {r.name: r.log_path.read_text(errors="replace") for r in procs.records}
    flight = Flight(fleet, recording_from_world(fleet, record), gs, logs, dict(rogue.sent))
    errors = formation_errors(flight.rec)
    formed = errors[flight.rec.t <= ATTACK_S][-1]
    assert formed.max() < 0.05, formed  # in formation when the attack begins
    return flight


def test_a_forged_leader_10_m_east_a_tick_ahead_is_refused_or_detected_and_nobody_follows_it(tmp_path: Path) -> None:
    flight = fly(tmp_path, secured=False, rogue_args={"forge": (ATTACK_S, FORGE_UNTIL_S)})
    refused = {i: flight.refused(i) for i in (1, 2)}
    conflicts = {i: flight.logs[f"fcs{i}"].count("conflicting states from the leader") for i in (1, 2)}
    east = flight.east_of_slot_m()[flight.rec.t > ATTACK_S]
    print(f"forged {flight.sent['forged']} leader samples; refused (errors_count3) {refused}; conflicts {conflicts}; "
          f"east of the slot max {east.max(axis=0)} m")
    assert flight.sent["forged"] > 500, flight.sent  # two a tick, 2.5 s of 200 ticks
    for i in (1, 2):  # both take the leader: each refused the forgeries it could judge, or held at a conflict
        assert refused[i] > 0, (i, refused, flight.texts(i))
        if conflicts[i]:
            assert "from the leader" in flight.texts(i) and "forged, holding" in flight.texts(i), flight.texts(i)
    # the world's truth: nobody was pulled toward the forged leader (10 m east); a vehicle that held fell
    # behind the real one, to the south, not east
    assert np.abs(east).max() < 0.5, east.max(axis=0)


def test_a_flood_of_far_future_samples_is_refused_and_the_vehicles_fly_the_formation_on(tmp_path: Path) -> None:
    flight = fly(tmp_path, secured=False, rogue_args={"flood_s": ATTACK_S})
    assert flight.sent == {"forged": 0, "flood leader": FLOOD_N, "flood 1": FLOOD_N}, flight.sent
    # vehicle 1 hears the leader, vehicle 2 the leader and 1: every flooded sample refused, nothing else
    assert (flight.refused(1), flight.refused(2)) == (FLOOD_N, 2 * FLOOD_N)
    for i in (1, 2):
        assert "holding" not in flight.texts(i) and "missing" not in flight.texts(i), flight.texts(i)
    # the genuine samples kept coming through: in formation to the end (a held vehicle falls 0.5 m behind a second)
    errors = formation_errors(flight.rec)
    after = errors[flight.rec.t > ATTACK_S]
    print(f"flood: sent {flight.sent}; formation error after it max {after.max(axis=0)} m")
    assert after.max() < 0.05, after.max(axis=0)
    assert flight.rec.t[-1] >= DURATION_S - 0.01


def test_on_a_secured_fleet_nobody_without_credentials_connects_and_another_process_cannot_put_the_leaders_key(
        tmp_path: Path) -> None:
    def anonymous(fleet: Fleet) -> None:  # with the fleet's CA, so it is the authentication that refuses it
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh_config("client", connect=fleet.zenoh_connect,
                                    security=SessionSecurity(root_ca=fleet.zenoh_security.ca_file)))

    flight = fly(tmp_path, secured=True, before_rogue=anonymous,
                 rogue_args={"user": "vehicle2", "forge": (ATTACK_S, FORGE_UNTIL_S), "flood_s": ATTACK_S})
    sent = flight.sent
    assert sent["forged"] > 500 and sent["flood leader"] == sent["flood 1"] == FLOOD_N, sent
    prefix = flight.fleet.key_prefix()
    leader, one = leader_key(prefix), vehicle_key(prefix, 1)
    router = flight.logs["router"]
    print(f"secured: sent {sent}; router: {router.splitlines()[-1]}")
    # the router dropped every put, and says whose and on which key
    assert f"router: denied put (ingress) on {leader} by vehicle2 (session " in router, router[-3000:]
    assert f"router: denied put (ingress) on {one} by vehicle2 (session " in router, router[-3000:]
    assert (f"router: access control denied {sent['forged'] + 2 * FLOOD_N} messages: "
            f"{sent['forged'] + FLOOD_N} put on {leader} by vehicle2; {FLOOD_N} put on {one} by vehicle2") in router
    # nothing reached a vehicle: nothing refused, no conflict, nobody held, the formation flew on
    assert (flight.refused(1), flight.refused(2)) == (0, 0)
    for i in (1, 2):
        assert "holding" not in flight.texts(i) and "conflicting" not in flight.logs[f"fcs{i}"], flight.texts(i)
    after = formation_errors(flight.rec)[flight.rec.t > ATTACK_S]
    assert after.max() < 0.05, after.max(axis=0)
    assert np.abs(flight.east_of_slot_m()[flight.rec.t > ATTACK_S]).max() < 0.05
