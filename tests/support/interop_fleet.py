"""An idle fleet of four for the standard-client tests (MAVSDK, MAVProxy): what ``heli-fleet up --vehicles 4``
starts, on shifted ports, streaming to one GCS port per client plus one for a heliform ground station that watches.

Part 13 ("speak autopilot") is written against these helpers: tests/system/test_interop_mavsdk.py and
tests/system/test_interop_mavproxy.py.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario, start_fleet
from gcs_tools.station.ground_station import GroundStation
from heliform.fleet import load_fleet
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink
FOLLOWERS = [1, 2, 3, 4]
LEADER = 100
WORLD = 250


@dataclass
class InteropFleet:
    """A running idle fleet.

    Attributes
    ----------
    gs : GroundStation
        heliform's own ground station on ``watch_port`` (positions, raw commands).
    client_ports : list of int
        Further GCS ports every node streams to (MAVLink 2), one per standard client.
    out : Path
        The run directory (process logs).
    """

    gs: GroundStation
    client_ports: list[int]
    out: Path
    speed: float

    def pump_until(self, predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.2) -> bool:
        """Pump the ground station until ``predicate()`` holds or ``timeout_s`` wall s pass; return it."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.gs.pump(step_s)
        return predicate()


@contextmanager
def idle_fleet(out: Path, n_clients: int = 1, speed: float = 1.0) -> Iterator[InteropFleet]:
    """Start ``heli-fleet up --vehicles 4`` (lockstep at ``speed`` x real time, on the ground) on random
    shifted ports, with ``n_clients`` extra GCS ports; yield once every follower is in STANDBY."""
    offset = random.randrange(0, 900)
    watch = 16000 + offset
    clients = [17000 + offset + 1000 * k for k in range(n_clients)]
    scenario = idle_scenario(out / "idle4.toml", len(FOLLOWERS))
    path = write_fleet_file(out / "fleet.toml", str(scenario), clock="lockstep", speed=speed,
                            base_port=11000 + offset, zenoh_port=12000 + offset, gcs_port=watch,
                            api_base_port=13000 + offset, on_timeout="fail", step_timeout_s=5.0,
                            extra_gcs_endpoints=tuple(f"udp:127.0.0.1:{p}" for p in clients))
    procs = FleetProcesses(out).__enter__()
    gs = GroundStation(listen=("127.0.0.1", watch))
    fleet = InteropFleet(gs, clients, out, speed)
    try:
        start_fleet(procs, load_fleet(path), path, ["--start", "ground"], [])

        def standby() -> bool:
            return LEADER in gs.vehicles and all(
                s in gs.vehicles and gs.vehicles[s].heartbeat is not None
                and gs.vehicles[s].heartbeat.system_status == M.MAV_STATE_STANDBY for s in FOLLOWERS)

        assert fleet.pump_until(standby, 120.0), "every follower up, plant link connected"
        yield fleet
    finally:
        gs.close()
        procs.stop_all()


def px4_mode(heartbeat) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT's custom_mode read as PX4's ``px4_custom_mode`` (main in bits 16-23, sub in
    bits 24-31): how MAVSDK, QGroundControl and MAVProxy decode it for MAV_AUTOPILOT_PX4."""
    return (heartbeat.custom_mode >> 16) & 0xFF, (heartbeat.custom_mode >> 24) & 0xFF


#: PX4 (main, sub) modes of the Part 13 scheme (docs/interop.md).
PX4_READY, PX4_TAKEOFF, PX4_HOLD, PX4_RTL, PX4_LAND, PX4_FORMATION = (4, 1), (4, 2), (4, 3), (4, 5), (4, 6), (6, 0)
