"""A fleet on two hosts: network namespaces joined by veth pairs, a Zenoh router on each.

Host A runs the world, the leader, followers 1 and 2 and router A; host B runs followers 3 and 4
and router B, which connects to router A. Two links join the hosts:

- the **radio** (198.18.20.0/30): the routers' link, that is all neighbour traffic between the
  hosts;
- the **simulation backplane** (198.18.21.0/30): the plant links of B's flight controllers to the
  world. It stands for physics, not for a network between vehicles, so the test never cuts it.

With the paper graph (leader -> 1, 1 -> 2, 1 -> 3, 3 -> 4, leader -> 4), cutting the radio leaves
host A's followers a graph that still reaches both (they fly on), and host B's followers without
the leader (they hold). Restoring it brings the whole formation back.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.fleet.launcher import FleetProcesses, Wiring, write_fleet_file
from gcs_tools.fleet.up import sim_time
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.world_record import recording_from_world
from heliform.fleet import load_fleet
from tests.support.fleet_logs import wait_log
from tests.support.two_hosts import RADIO_A, RADIO_B, SIM_A, TwoHosts

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                reason="network namespaces need root and iproute2 (ip)")

@pytest.fixture
def hosts():
    two = TwoHosts()
    try:
        yield two
    finally:
        two.remove()


def test_vehicles_on_two_hosts_fly_the_formation_degrade_when_the_radio_is_cut_and_reform_when_it_is_back(
        tmp_path: Path, hosts: TwoHosts) -> None:
    common = {"name": "mh", "speed": 1.0, "on_timeout": "fail", "step_timeout_s": 5.0}
    fleet_a = write_fleet_file(tmp_path / "a" / "fleet.toml", "paper", header="host A", **common,
                               wiring=Wiring(world_host=SIM_A, world_listen_host=SIM_A, router_host=RADIO_A,
                                             router_listen_host=RADIO_A))
    fleet_b = write_fleet_file(tmp_path / "b" / "fleet.toml", "paper", header="host B", **common,
                               wiring=Wiring(world_host=SIM_A, world_listen_host=SIM_A, router_host=RADIO_B,
                                             router_listen_host=RADIO_B))
    record = tmp_path / "record.npz"

    def on(ns: str, *args: str) -> list[str]:
        return ["ip", "netns", "exec", ns, sys.executable, *args]

    with FleetProcesses(tmp_path) as procs:
        router_a = procs.start("router_a", on(hosts.a, "-m", "gcs_tools.fleet.router",
                                              "--listen", f"tcp/{RADIO_A}:7447"))
        procs.wait_for_line(router_a, "ready: zenoh router", 30)
        router_b = procs.start("router_b", on(hosts.b, "-m", "gcs_tools.fleet.router",
                                              "--listen", f"tcp/{RADIO_B}:7447",
                                              "--connect", f"tcp/{RADIO_A}:7447"))
        procs.wait_for_line(router_b, "ready: zenoh router", 30)
        world = procs.start("world", on(hosts.a, "-m", "sitl.cli", "serve", "--config", str(fleet_a),
                                        "--duration", "26", "--record", str(record)), stop_first=True)
        procs.start("leader", on(hosts.a, "-m", "fcs.cli", "--config", str(fleet_a), "--leader"))
        fcs = {}
        for sysid, ns, fleet_path in ((1, hosts.a, fleet_a), (2, hosts.a, fleet_a),
                                      (3, hosts.b, fleet_b), (4, hosts.b, fleet_b)):
            fcs[sysid] = procs.start(f"fcs{sysid}", on(ns, "-m", "fcs.cli", "--config", str(fleet_path),
                                                       "--id", str(sysid), "--autostart", "formation"))
        procs.wait_for_line(world, "participants up", 120)
        while sim_time(world.log_path) < 8.0:  # formed (0.02 m from 5.5 s)
            assert world.process.poll() is None, world.log_path.read_text()[-1500:]
            time.sleep(0.05)
        marks = {i: len(r.log_path.read_text()) for i, r in fcs.items()}
        hosts.radio(False)
        cut_at = sim_time(world.log_path)
        detected = {i: wait_log(fcs[i], "holding", 10, since=marks[i]) for i in (3, 4)}
        detected.update({i: wait_log(fcs[i], "follower(s) 3, 4 lost: flying the remaining graph", 10, since=marks[i])
                         for i in (1, 2)})
        end = time.monotonic() + 90
        while sim_time(world.log_path) < cut_at + 4.0:  # the world steps on: 4 s of simulated outage
            assert time.monotonic() < end, f"the lockstep stalled at t = {sim_time(world.log_path)} s"
            time.sleep(0.05)
        marks = {i: len(r.log_path.read_text()) for i, r in fcs.items()}
        hosts.radio(True)
        restored_at = sim_time(world.log_path)
        back = {i: wait_log(fcs[i], "formation resumed", 15, since=marks[i]) for i in (3, 4)}
        back.update({i: wait_log(fcs[i], "every follower is back", 15, since=marks[i]) for i in (1, 2)})
        assert world.process.wait(120) == 0, world.log_path.read_text()[-1500:]
    print(f"radio cut at t = {cut_at:.1f} s, back at {restored_at:.1f} s; wall s to detect {detected}, "
          f"to reform {back}")
    assert max(detected.values()) < 2.0, detected
    rec = recording_from_world(load_fleet(fleet_a), record)
    errors = formation_errors(rec)
    before = (rec.t > 7.0) & (rec.t < cut_at)
    assert errors[before].max() < 0.02, errors[before].max(axis=0)
    outage = (rec.t > cut_at) & (rec.t < restored_at)
    assert errors[outage][:, [0, 1]].max() < 0.02, errors[outage][:, [0, 1]].max(axis=0)  # host A flies on
    late = rec.t > rec.t[-1] - 3.0
    assert errors[late].max() < 0.05, errors[late].max(axis=0)  # all four in formation again
