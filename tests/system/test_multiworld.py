"""A fleet split across worlds: one world per host, one fleet clock (docs/world.md, "Several worlds").

Host A (a network namespace) runs world "a" with followers 1 and 2 and the leader, their
heli-fcs and router A; host B runs world "b" with followers 3 and 4, their heli-fcs and router
B, which connects to router A over the radio veth. No plant link crosses the hosts: each
vehicle's physics is on its own host. The controllers' same-tick neighbour waits tie the
worlds together, and the fleet clock keeps the upstream world from running away. The split
fleet must fly exactly what one world flies.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs_tools.fleet.launcher import FleetProcesses, Wiring, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from heliform.config import ConfigError
from heliform.fleet import load_fleet
from tests.support.fleet_logs import wait_sim_time
from tests.support.two_hosts import RADIO_A, RADIO_B, TwoHosts

DURATION_S = 4.0
A = {"vehicles": [1, 2], "leader": True, "name": "a", "peers": ["b"]}
B = {"vehicles": [3, 4], "leader": False, "name": "b", "peers": ["a"]}


def _split_run(tmp_path: Path, fleets: dict[str, Path], on=lambda host, args: args, duration_s: float = DURATION_S,
               routers: tuple[str, ...] = ("a", "b"), kill_world_b_at: float | None = None) -> dict[str, object]:
    """The routers of ``routers``' fleet files, both worlds, the leader and the four heli-fcs;
    each world's exit code, log, record and summary."""
    records = {w: tmp_path / f"record_{w}.npz" for w in fleets}
    summaries = {w: tmp_path / f"summary_{w}.json" for w in fleets}
    with FleetProcesses(tmp_path) as procs:
        for w in routers:
            fleet = load_fleet(fleets[w])
            listen = ["--listen", fleet.zenoh_router_listen[0]]
            connect = [arg for endpoint in fleet.zenoh_router_connect for arg in ("--connect", endpoint)]
            router = procs.start(f"router_{w}", on(w, ["-m", "gcs_tools.fleet.router", *listen, *connect]))
            procs.wait_for_line(router, "ready: zenoh router", 30)
        worlds = {w: procs.start(f"world_{w}", on(w, ["-m", "sitl.cli", "serve", "--config", str(f), "--duration",
                                                      str(duration_s), "--record", str(records[w]),
                                                      "--summary", str(summaries[w])]), stop_first=True)
                  for w, f in fleets.items()}
        procs.start("leader", on("a", ["-m", "fcs.cli", "--config", str(fleets["a"]), "--leader"]))
        for sysid, w in ((1, "a"), (2, "a"), (3, "b"), (4, "b")):
            procs.start(f"fcs{sysid}", on(w, ["-m", "fcs.cli", "--config", str(fleets[w]), "--id", str(sysid),
                                              "--autostart", "formation"]))
        if kill_world_b_at is not None:
            wait_sim_time(worlds["a"], kill_world_b_at)
            os.killpg(worlds["b"].process.pid, signal.SIGKILL)
        codes = {w: world.process.wait(240) for w, world in worlds.items()}
        logs = {w: world.log_path.read_text() for w, world in worlds.items()}
    return {"codes": codes, "logs": logs, "records": records,
            "summaries": {w: json.loads(p.read_text()) for w, p in summaries.items() if p.exists()}}


@pytest.fixture(scope="module")
def one_world(tmp_path_factory) -> dict[str, np.ndarray]:
    """The paper scenario in one world on loopback: the reference."""
    out = tmp_path_factory.mktemp("one_world")
    offset = random.randrange(0, 400, 4)
    fleet_path = write_fleet_file(out / "fleet.toml", "paper", name="mw1", base_port=28000 + offset,
                                  zenoh_port=29000 + offset, gcs_port=29400 + offset, api_base_port=29800 + offset,
                                  step_timeout_s=5.0)
    with FleetProcesses(out) as procs:
        world = start_fleet(procs, load_fleet(fleet_path), fleet_path,
                            ["--duration", str(DURATION_S), "--record", str(out / "record.npz")],
                            ["--autostart", "formation"])
        assert world.process.wait(240) == 0, world.log_path.read_text()[-1500:]
    return dict(np.load(out / "record.npz"))


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                    reason="network namespaces need root and iproute2 (ip)")
def test_a_fleet_split_across_two_worlds_on_two_hosts_flies_bit_for_bit_what_one_world_flies(
        tmp_path: Path, one_world) -> None:
    hosts = TwoHosts()
    try:
        common = {"name": "mw", "step_timeout_s": 5.0}
        fleets = {
            "a": write_fleet_file(tmp_path / "a" / "fleet.toml", "paper", header="host A", world_split=A, **common,
                                  wiring=Wiring(router_host=RADIO_A, router_listen_host=RADIO_A)),
            "b": write_fleet_file(tmp_path / "b" / "fleet.toml", "paper", header="host B", world_split=B, **common,
                                  wiring=Wiring(router_host=RADIO_B, router_listen_host=RADIO_B)),
        }
        text = fleets["b"].read_text().replace("[zenoh]\n", f'[zenoh]\nrouter_connect = ["tcp/{RADIO_A}:7447"]\n')
        fleets["b"].write_text(text)
        namespace = {"a": hosts.a, "b": hosts.b}
        run = _split_run(tmp_path, fleets, on=lambda w, args: ["ip", "netns", "exec", namespace[w],
                                                               sys.executable, *args])
    finally:
        hosts.remove()
    assert run["codes"] == {"a": 0, "b": 0}, run["logs"]
    a, b = (dict(np.load(run["records"][w])) for w in ("a", "b"))
    assert list(a["system_ids"]) == [1, 2] and list(b["system_ids"]) == [3, 4]
    assert a["t"].tobytes() == b["t"].tobytes() == one_world["t"].tobytes()
    for name in ("x", "u", "on_ground"):
        assert a[name].tobytes() == one_world[name][:, 0:2].tobytes(), name
        assert b[name].tobytes() == one_world[name][:, 2:4].tobytes(), name
    clock_a, clock_b = run["summaries"]["a"]["fleet_clock"], run["summaries"]["b"]["fleet_clock"]
    print(f"world a waited {clock_a['waits']} times ({clock_a['wait_s']:.2f} s) for b, "
          f"b {clock_b['waits']} times for a")
    assert clock_a["malformed"] == clock_b["malformed"] == 0
    # world a has the leader, and nobody on it listens to b's vehicles: without the fleet clock it would
    # run ahead of b without bound; it was held back
    assert clock_a["waits"] > 0


def test_a_world_that_dies_is_named_by_the_other_within_its_step_timeout_never_a_silent_freeze(tmp_path) -> None:
    # below Linux's ephemeral ports (32768-60999): an outgoing connection of the suite once held one of
    # these as its local port, and world b could not listen ("Address already in use")
    offset = random.randrange(0, 400, 4)
    fleets = {w: write_fleet_file(tmp_path / w / "fleet.toml", "paper", name=f"mwk{offset}", step_timeout_s=2.0,
                                  base_port=28000 + offset + (0 if w == "a" else 200), zenoh_port=29000 + offset,
                                  gcs_port=29400 + offset, api_base_port=29800 + offset, world_split=split)
              for w, split in (("a", A), ("b", B))}
    run = _split_run(tmp_path, fleets, duration_s=30.0, routers=("a",), kill_world_b_at=1.5)
    assert run["codes"]["a"] == 1
    assert "world 'b' behind at t=" in run["logs"]["a"] and "(fleet clock, 2 s)" in run["logs"]["a"]
    summary = run["summaries"]["a"]
    assert summary["status"] == "failed" and "world 'b' did not keep the fleet clock" in summary["reason"]


@pytest.mark.parametrize(("lines", "field", "says"), [
    ('vehicles = [1, 5]', "vehicles", "within 1..4"),
    ('vehicles = [2, 2]', "vehicles", "distinct"),
    ('vehicles = []', "vehicles", "non-empty"),
    ('name = "a"\npeers = ["a"]', "peers", "not this one"),
    ('peers = ["b", "b"]', "peers", "each once"),
    ('peers = ["b/c"]', "peers", "letters, digits"),
    ('lookahead_ticks = 0', "lookahead_ticks", ">="),
])
def test_a_bad_world_split_names_the_field_and_its_line(tmp_path, lines: str, field: str, says: str) -> None:
    path = write_fleet_file(tmp_path / "fleet.toml", "paper")
    text = path.read_text().replace("[world]\n", f"[world]\n{lines}\n")
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_fleet(path)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith(f"{field} ="))
    assert field in str(caught.value) and says in str(caught.value) and f":{line}" in str(caught.value)
