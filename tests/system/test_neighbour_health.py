"""Neighbour health in the formation law, with real processes (heli-fleet's launcher, lockstep, the
paper scenario: leader -> 1, 1 -> 2, 1 -> 3, 3 -> 4, leader -> 4).

- a follower force-disarmed in flight: its out-neighbours stop following it at once (they hold
  where the rest of the graph no longer reaches them, or fly the rest of it), nobody else
  comes near the ground;
- a forged leader sample (10 m east) published for the next tick on the leader's key (no
  access control): refused as implausible when it comes before the genuine one, detected as a
  conflict (the vehicle holds) when it comes after; nobody is pulled toward it.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.world_record import recording_from_world
from heliform.fleet import load_fleet
from tests.support.fleet_logs import wait_log, wait_sim_time
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink
FORCE_DISARM = 21196.0


def _ports() -> dict[str, int]:
    offset = random.randrange(0, 900)
    return {"base_port": 34000 + offset, "zenoh_port": 35000 + offset, "gcs_port": 36000 + offset,
            "api_base_port": 37000 + offset}


def test_a_follower_force_disarmed_in_flight_is_not_followed_into_the_ground(tmp_path: Path) -> None:
    ports = _ports()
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


def test_a_forged_leader_sample_published_a_tick_early_is_refused_and_the_formation_stays_on_the_leader(
        tmp_path: Path) -> None:
    import zenoh

    from fcs.neighbours import leader_key, zenoh_config
    from fcs.state_codec import decode, encode_leader

    ports = _ports()
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", speed=0.0, on_timeout="fail",
                                  step_timeout_s=2.0, **ports)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    gs = MavlinkRecorder(ports["gcs_port"])
    forged = {"n": 0, "top": 0}
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "10", "--record", str(record)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        wait_sim_time(world, 4.0, gs)
        key = leader_key(fleet.key_prefix())

        import queue

        heard: queue.SimpleQueue = queue.SimpleQueue()
        rogue = zenoh.open(zenoh_config("client", connect=fleet.zenoh_connect))
        publisher = rogue.declare_publisher(key)
        listener = rogue.declare_subscriber(key, lambda s: heard.put(s.payload.to_bytes()))
        try:
            t_end = time.monotonic() + 90
            while world.process.poll() is None and time.monotonic() < t_end:
                try:
                    state = decode(heard.get(timeout=0.05))
                except queue.Empty:
                    gs.pump(0.0)
                    continue
                if state.seq < forged["top"]:
                    continue  # our own forgery, heard back
                forged["top"] = state.seq + 2
                fields = np.array(state.fields)  # the next tick's state, 10 m east of the leader
                fields[0:3] += fields[3:6] * 0.005
                fields[1] += 10.0
                publisher.put(encode_leader(state.sender, state.seq + 1, state.t_us + 5000, fields))
                forged["n"] += 1
        finally:
            listener.undeclare()
            publisher.undeclare()
            rogue.close()
        assert world.process.wait(60) == 0, world.log_path.read_text()[-2000:]
        logs = {i: next(r for r in procs.records if r.name == f"fcs{i}").log_path.read_text() for i in (1, 4)}
    refused = max((m.errors_count3 for m in gs.by_type["SYS_STATUS"] if m.get_srcSystem() in (1, 4)), default=0)
    detected = [i for i, text in logs.items() if "conflicting states from the leader" in text]
    print(f"forged {forged['n']} leader samples; refused (SYS_STATUS errors_count3) up to {refused}; "
          f"conflicts detected by {detected}")
    assert forged["n"] > 100, forged
    assert refused > 0 or detected, "the forgeries were neither refused nor detected"
    rec = recording_from_world(fleet, record)
    during = rec.t > 4.0
    # the forged leader is 10 m east (+y) of the true one; the true leader flies north-east, so a
    # vehicle that holds falls behind (west, -y) and one that followed the forgery would be ~10 m east
    east = (rec.x[:, :, 0:3] - rec.delta - rec.leader[:, None, 0:3])[during][:, :, 1]
    assert east.max() < 0.5, east.max(axis=0)
    for i in detected:  # the vehicles that took the leader directly held at their detection
        assert "forged, holding" in logs[i]
