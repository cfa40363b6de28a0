"""Who the world blames, and what a killed world keeps (Part 14): real processes on loopback,
lockstep, the paper scenario (leader -> 1, 1 -> 2, 1 -> 3, 3 -> 4, leader -> 4).

- SIGKILL of one follower's heli-fcs, or a leader hung past the step timeout, with
  ``on_timeout = "drop"``: only that one is dropped; its out-neighbours keep answering, and the
  world's log and summary name only it;
- SIGKILL of the world mid-run: its streamed record of true states covers every simulated
  second but the last, and the run's report says how much of it was kept.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import sim_time, start_fleet
from gcs_tools.sim.world_record import load_world_record, stream_path
from heliform.fleet import load_fleet
from tests.support import ROOT, fleet_ports
from tests.support.fleet_logs import wait_log, wait_sim_time
from tests.support.mavlink_recorder import MavlinkRecorder

# processes killed and hung in a flying fleet: the faults tier (CI's step of its own), out of the default run
pytestmark = pytest.mark.faults

_CASES = {  # victim -> (its process, the signal, its label, its out-neighbours' processes, what they log)
    # killed: its liveliness token goes at once, 2 and 3 hold (without 1 the leader cannot reach them)
    "follower killed": ("fcs1", signal.SIGKILL, "vehicle 1", ("fcs2", "fcs3"), ": holding"),
    # hung past the step timeout, then going on: the world has dropped it, so it gets no more states
    # and publishes none, but its token is back: 1 and 4 resume the formation and wait for states
    # that never come, which must cost them their wait, not their place in the lockstep
    "leader hung": ("leader", signal.SIGSTOP, "leader 100", ("fcs1", "fcs4"), "neighbour states missing"),
}


@pytest.mark.parametrize("case", list(_CASES))
def test_a_killed_or_hung_participant_is_the_only_one_dropped_and_its_out_neighbours_keep_answering(
        tmp_path: Path, case: str) -> None:
    victim, signum, label, waiters, waiters_say = _CASES[case]
    ports = fleet_ports()
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", speed=2.0, on_timeout="drop", **ports)
    fleet = load_fleet(fleet_path)
    summary_path = tmp_path / "summary.json"
    gs = MavlinkRecorder(ports["gcs_port"])
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "18", "--summary", str(summary_path)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        wait_sim_time(world, 7.0, gs)
        pid = next(r for r in procs.records if r.name == victim).process.pid
        os.killpg(pid, signum)
        killed_at = sim_time(world.log_path)
        wait_log(world, f"{label} dropped", 20, pump=gs)
        if signum == signal.SIGSTOP:
            os.killpg(pid, signal.SIGCONT)
        for name in waiters:
            wait_log(next(r for r in procs.records if r.name == name), waiters_say, 20, pump=gs)
        wait_sim_time(world, sim_time(world.log_path) + 2.0, gs)
        while world.process.poll() is None:
            gs.pump(0.1)
        assert world.process.returncode == 0, world.log_path.read_text()[-2000:]
    log = world.log_path.read_text()
    dropped = re.findall(r"(vehicle \d+|leader \d+) dropped", log)
    assert dropped == [label], log[-3000:]
    others = "|".join(x for x in ("vehicle 1", "vehicle 2", "vehicle 3", "vehicle 4", "leader 100") if x != label)
    assert not re.search(rf"({others})\b[^\n]*(did not answer|no HIL_ACTUATOR)", log), log[-3000:]
    summary = json.loads(summary_path.read_text())
    victim_id = int(label.split()[1])
    assert summary["culprits"] == [victim_id], summary["culprits"]
    rows = {v["system_id"]: v["status"] for v in summary["vehicles"]}
    assert rows == {i: "dropped" if i == victim_id else "flying" for i in (1, 2, 3, 4, 100)}, rows
    assert summary["sim_time_s"] > killed_at + 5.0


def test_a_world_killed_mid_run_leaves_a_record_of_all_but_the_last_simulated_second(tmp_path: Path) -> None:
    out = tmp_path / "run"
    offset = 4300 + random.randrange(0, 100)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--scenario", "paper", "--out", str(out),
         "--duration", "30", "--speed", "1", "--port-offset", str(offset), "--no-plots"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    world_log = out / "logs" / "world.log"
    try:
        end = time.monotonic() + 120
        while not (world_log.exists() and sim_time(world_log) >= 4.0):
            assert time.monotonic() < end and launcher.poll() is None, launcher.stdout.read() if launcher.poll() else ""
            time.sleep(0.05)
        world_pid = _world_pid(out)
        stopped_us = time.time() * 1e6
        os.kill(world_pid, signal.SIGSTOP)  # hold it still: the simulated time it is killed at is then known
        time.sleep(0.3)
        stream = stream_path(out / "world_record.npz")
        size_stopped = stream.stat().st_size
        os.kill(world_pid, signal.SIGKILL)
        launcher.wait(120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    t_killed = _telemetry_time(out, stopped_us)
    rec = load_world_record(out / "world_record.npz")
    assert stream.stat().st_size == size_stopped
    t = rec["t"]
    assert not rec["complete"]
    assert len(t) > 1 and t[0] == 0.0
    assert np.allclose(np.diff(t), float(rec["dt_s"]))  # every sample from 0 on, none lost in the middle
    assert t[-1] >= t_killed - 1.0, (t[-1], t_killed)
    report = json.loads((out / "report.json").read_text())
    kept = report["world_record"]
    assert kept["complete"] is False
    assert kept["kept_s"] == float(t[-1]), kept
    assert kept["samples"] == len(t)


def _world_pid(out: Path) -> int:
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if "sitl.cli serve" in cmd and str(out) in cmd:
                return int(entry)
    raise AssertionError("no world process")


def _telemetry_time(out: Path, before_us: float) -> float:
    """The latest simulated time the followers' telemetry received before wall time ``before_us``
    (epoch us) carries: in lockstep their clock is the last state's, within a stream period of the
    world's (after the world goes silent it follows the wall clock, hence the bound)."""
    from gcs_tools.sim.tlog import read_tlog

    latest = 0.0
    for path in (out / "tlogs").glob("*.tlog"):
        for stamp, msg in read_tlog(path, {"LOCAL_POSITION_NED"}):
            if stamp < before_us and msg.get_srcSystem() in (1, 2, 3, 4):
                latest = max(latest, msg.time_boot_ms * 1e-3)
    assert latest > 0.0, "no telemetry before the kill"
    return latest
