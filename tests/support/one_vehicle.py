"""One real heli-fcs (vehicle 1, with its world, leader and router) in lockstep on loopback, for the
integration tests that command a single vehicle through its GCS port."""

from __future__ import annotations

import contextlib
import dataclasses
import random
from collections.abc import Callable, Iterator
from pathlib import Path

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario, start_fleet
from gcs_tools.station.ground_station import GroundStation
from heliform.fleet import Fleet, load_fleet
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["OneVehicle", "one_vehicle_fleet"]

M = mavlink
STANDBY_WITHIN_S = 90.0
"""Start-up to vehicle 1's first STANDBY heartbeat, wall s (a cold kernel cache compiles first)."""


@dataclasses.dataclass
class OneVehicle:
    """The running fleet: its ground station (listening on the fleet's GCS port), the loaded fleet file,
    the launcher and the run directory."""

    gs: GroundStation
    fleet: Fleet
    procs: FleetProcesses
    out: Path

    @property
    def fcs(self):
        """The launcher's record of vehicle 1's heli-fcs process."""
        return next(r for r in self.procs.records if r.name == "fcs1")


@contextlib.contextmanager
def one_vehicle_fleet(out: Path, name: str,
                      listeners: tuple[Callable, ...] = ()) -> Iterator[OneVehicle]:
    """Start vehicle 1 on the ground, disarmed, and yield it once it heartbeats STANDBY.

    Ports are drawn at random (a block of 900) so that modules running one after another never meet
    a socket in TIME_WAIT; ``listeners`` are added to the ground station before anything is heard.
    """
    offset = random.randrange(0, 900)
    scenario = idle_scenario(out / "idle1.toml", 1)
    fleet_path = write_fleet_file(out / "fleet.toml", str(scenario), name=name, clock="lockstep", speed=1.0,
                                  base_port=18000 + offset, zenoh_port=19000 + offset, gcs_port=20000 + offset,
                                  api_base_port=23000 + offset)
    fleet = load_fleet(fleet_path)
    with GroundStation(listen=("127.0.0.1", 20000 + offset)) as gs, FleetProcesses(out) as procs:
        gs.listeners.extend(listeners)
        start_fleet(procs, fleet, fleet_path, ["--start", "ground"], [])
        assert gs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                           and m.system_status == M.MAV_STATE_STANDBY, STANDBY_WITHIN_S) is not None
        yield OneVehicle(gs, fleet, procs, out)
