"""Neighbour health in the formation law, with real processes (heli-fleet's launcher, lockstep, the
paper scenario: leader -> 1, 1 -> 2, 1 -> 3, 3 -> 4, leader -> 4).

A follower force-disarmed in flight: its out-neighbours stop following it at once (they hold
where the rest of the graph no longer reaches them, or fly the rest of it), nobody else
comes near the ground. (Forged and conflicting samples are refused or detected by the store:
tests/unit/test_neighbour_store.py.)
"""

from __future__ import annotations

from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.world_record import recording_from_world
from heliform.fleet import load_fleet
from tests.support import fleet_ports
from tests.support.fleet_logs import wait_log, wait_sim_time
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink
FORCE_DISARM = 21196.0



def test_a_follower_force_disarmed_in_flight_is_not_followed_into_the_ground(tmp_path: Path) -> None:
    ports = fleet_ports(24000)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", speed=0.0, on_timeout="fail",
                                  step_timeout_s=2.0, **ports)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    gs = MavlinkRecorder(ports["gcs_port"])
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "12", "--record", str(record)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        wait_sim_time(world, 6.0, gs)  # formed
        ack = gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        fcs = {i: next(r for r in procs.records if r.name == f"fcs{i}") for i in (2, 3, 4)}
        for i in (2, 3):  # they hear only 1: nothing left reaches them
            wait_log(fcs[i], "follower(s) 1 disarmed: without follower(s) 1", 20, pump=gs)
        wait_log(fcs[4], "follower(s) 3 holding: flying the remaining graph", 20, pump=gs)
        assert world.process.wait(120) == 0, world.log_path.read_text()[-2000:]
    rec = recording_from_world(fleet, record)
    after = rec.t > 6.0
    height = -rec.x[after][:, :, 2]
    assert height[:, 0].min() < 2.0, "the disarmed vehicle did not fall (the test disarmed nothing)"
    assert height[:, 1:].min() > 2.0, height[:, 1:].min(axis=0)  # nobody followed it down
    errors = formation_errors(rec)
    assert errors[rec.t > rec.t[-1] - 2.0][:, 3].max() < 0.1  # 4 flies on its leader edge
    texts = {i: " | ".join(gs.statustexts(i)) for i in (2, 3, 4)}
    assert "1 disarmed" in texts[2] and "1 disarmed" in texts[3] and "3 holding" in texts[4], texts
