"""``heli-fleet up`` with a scenario: router, world, leader and four heli-fcs as real processes.

Checks the issue's acceptance numbers: the lockstep run flies the paper scenario like the
in-process run (formation error after 15 s within 2x), the same run three times (one heli-fcs
per vehicle; two vehicles per process; all of them in one heli-fcs, on one shared plant
connection, busy polling) gives identical metrics and time series, and a vehicle whose heli-fcs
is killed is named within 2 s of wall time.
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

import pytest

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from heliform.fleet import load_fleet
from tests.support import ROOT, fleet_up, scenario_run


@pytest.fixture(scope="module")
def two_dirs(paper_fleet_runs):
    return paper_fleet_runs[0], paper_fleet_runs[1]


@pytest.fixture(scope="module")
def two_runs(two_dirs):
    return tuple(json.loads((d / "report.json").read_text()) for d in two_dirs)


def test_lockstep_fleet_flies_the_paper_scenario_within_2x_of_the_in_process_run(two_runs) -> None:
    report, _ = two_runs
    assert report["mode"] == "lockstep" and report["vehicles"] == 4 and report["ended_by"] == "duration"
    assert report["duration_s"] == pytest.approx(30.0)
    sitl = report["metrics"]["formation_error_max_after_15s_m"]
    _, inprocess = scenario_run("paper")
    ratio = sitl / inprocess["formation_error_max_after_15s_m"]
    assert 0.5 <= ratio <= 2.0, f"SITL {sitl:.3g} m vs in-process {inprocess['formation_error_max_after_15s_m']:.3g} m"
    assert report["metrics"]["time_to_0p1m_s"] == pytest.approx(inprocess["time_to_0p1m_s"], abs=0.05)
    statuses = {p["name"]: p for p in report["processes"]}
    assert set(statuses) == {"tlog", "router", "world", "leader", "fcs1", "fcs2", "fcs3", "fcs4"}
    assert statuses["world"]["exit_code"] == 0


def test_the_default_fleet_is_secured_every_process_authenticated_over_tls_and_nothing_denied(
        paper_fleet_runs) -> None:
    """``heli-fleet up`` without ``--insecure``: Zenoh with authentication, TLS and access control
    (docs/security.md), and the paper flown through it (the metrics above)."""
    for out in paper_fleet_runs:
        log = (out / "logs" / "router.log").read_text()
        assert re.search(r"listening on tls/127\.0\.0\.1:\d+ \(authentication, tls, access control, audit\)", log), log
        assert "router: access control denied 0 messages" in log, log[-2000:]
    log = (paper_fleet_runs[0] / "logs" / "router.log").read_text()  # one heli-fcs per vehicle
    users = sorted(line.split(" is ")[1].split(" (")[0] for line in log.splitlines()
                   if line.startswith("router: session"))
    assert users == ["leader", "vehicle1", "vehicle2", "vehicle3", "vehicle4"]


def test_the_second_run_had_two_vehicles_per_process_and_the_leader_in_the_first(two_runs) -> None:
    _, second = two_runs
    statuses = {p["name"]: p for p in second["processes"]}
    assert set(statuses) == {"tlog", "router", "world", "leader+fcs1-2", "fcs3-4"}
    assert statuses["leader+fcs1-2"]["exit_code"] == statuses["fcs3-4"]["exit_code"] == 0, statuses


@pytest.mark.parametrize("other", [1, 2], ids=["two_per_process", "all_in_one_process"])
def test_the_same_lockstep_run_in_another_layout_flies_the_first_15_s_bit_for_bit(paper_fleet_runs, other: int) -> None:
    import numpy as np

    first, second = (np.load(paper_fleet_runs[k] / "timeseries.npz") for k in (0, other))
    assert sorted(first.files) == sorted(second.files) and {"p_ned", "u", "formation_error"} <= set(first.files)
    assert second["t"][-1] == pytest.approx(15.0, abs=0.01) and first["t"][-1] == pytest.approx(30.0, abs=0.01)
    for name in first.files:
        a, b = first[name], second[name]
        assert a.shape[1:] == b.shape[1:] and a[:len(b)].tobytes() == b.tobytes(), name
    report = json.loads((paper_fleet_runs[other] / "report.json").read_text())
    assert report["ended_by"] == "duration" and report["metrics"]["time_to_0p1m_s"] == pytest.approx(
        json.loads((paper_fleet_runs[0] / "report.json").read_text())["metrics"]["time_to_0p1m_s"], abs=0.0)


def test_the_all_in_one_run_shared_one_plant_connection_and_polled_for_answers(paper_fleet_runs) -> None:
    out = paper_fleet_runs[2]
    report = json.loads((out / "report.json").read_text())
    assert {p["name"] for p in report["processes"]} == {"tlog", "router", "world", "leader+fcs1-4"}
    world_log = (out / "logs" / "world.log").read_text()
    riding = re.compile(r"(vehicle \d|leader 100): controller connected on vehicle 1's connection \(shared\)")
    shared = riding.findall(world_log)
    assert sorted(shared) == ["leader 100", "vehicle 2", "vehicle 3", "vehicle 4"], world_log
    assert world_log.count("controller connected from") == 1
    polling = "polling 2000 us for answers" in world_log
    assert polling == ((os.cpu_count() or 1) >= 2), world_log


def test_with_the_previous_tick_neighbour_rule_the_fleet_flies_like_the_in_process_run_of_that_rule(tmp_path) -> None:
    scenario = tmp_path / "paper_previous.toml"
    text = (ROOT / "heliform" / "scenarios" / "paper.toml").read_text()
    scenario.write_text(text + '\n[controller.neighbours]\ntick = "previous"\n')
    report = fleet_up(tmp_path / "run", random.randrange(500, 900, 20) + 5, 20.0, str(scenario), per_process=2)
    assert report["ended_by"] == "duration"
    sitl = report["metrics"]["formation_error_max_after_15s_m"]
    _, inprocess = scenario_run("paper", overrides=(("neighbour_tick", "previous"),))
    ratio = sitl / inprocess["formation_error_max_after_15s_m"]
    assert 0.5 <= ratio <= 2.0, f"SITL {sitl:.3g} m vs in-process {inprocess['formation_error_max_after_15s_m']:.3g} m"
    waits = [int(m) for log in (tmp_path / "run" / "logs").glob("*fcs*.log")
             for m in re.findall(r"(\d+) neighbour waits", log.read_text())]
    assert waits == [4000] * 4  # one wait per outer tick, none timed out into a hold
    assert "holding" not in "".join(log.read_text() for log in (tmp_path / "run" / "logs").glob("*fcs*.log"))


@pytest.mark.parametrize("on_timeout", ["fail", "drop"])
def test_a_killed_flight_controller_is_named_within_two_seconds(tmp_path: Path, on_timeout: str) -> None:
    offset = random.randrange(0, 900)
    fleet = write_fleet_file(tmp_path / "fleet.toml", "paper", base_port=10000 + offset, zenoh_port=11000 + offset,
                             gcs_port=12000 + offset, api_base_port=13000 + offset, speed=1.0,
                             on_timeout=on_timeout, step_timeout_s=1.0)
    with FleetProcesses(tmp_path) as procs:
        world_args = ["--duration", "30", "--summary", str(tmp_path / "summary.json")]
        world = start_fleet(procs, load_fleet(fleet), fleet, world_args, ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        time.sleep(3.0)
        vehicle3 = next(r for r in procs.records if r.name == "fcs3")
        os.killpg(vehicle3.process.pid, signal.SIGKILL)
        killed = time.monotonic()
        named = None
        while time.monotonic() - killed < 10:
            log = world.log_path.read_text()
            if "world: vehicle 3 did not answer" in log or "world: vehicle 3 disconnected" in log:
                named = time.monotonic() - killed
                break
            time.sleep(0.02)
        assert named is not None and named < 2.0, f"named after {named} s"
        if on_timeout == "fail":
            assert world.process.wait(10) == 1
            summary = json.loads((tmp_path / "summary.json").read_text())
            assert summary["culprits"] == [3]
        else:
            time.sleep(3.0)
            assert world.process.poll() is None, "the others go on flying"
            log = world.log_path.read_text()
            assert "vehicle 3 dropped" in log


def test_when_a_follower_dies_its_out_neighbours_fly_the_remaining_graph_and_keep_formation(tmp_path: Path) -> None:
    """Paper graph: 3 feeds only 4, and 4 also hears the leader, so without 3 every survivor is
    still reachable: 4 drops the edge (degree term recomputed) instead of holding."""
    from gcs_tools.sim.metrics import formation_errors
    from gcs_tools.sim.world_record import recording_from_world

    offset = random.randrange(0, 900)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", "paper", base_port=10000 + offset,
                                  zenoh_port=11000 + offset, gcs_port=12000 + offset, api_base_port=13000 + offset,
                                  speed=2.0, on_timeout="drop", step_timeout_s=1.0)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "record.npz"
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", "16", "--record", str(record)],
                            ["--autostart", "formation"])
        procs.wait_for_line(world, "participants up", 90)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # progress lines "t = ... s": wait until formed (t0.02 = 5.5 s)
            times = [float(v) for v in re.findall(r"t = ([\d.]+) s", world.log_path.read_text())]
            if times and times[-1] >= 7.0:
                break
            time.sleep(0.05)
        os.killpg(next(r for r in procs.records if r.name == "fcs3").process.pid, signal.SIGKILL)
        assert world.process.wait(60) == 0
    logs = {r.name: r.log_path.read_text() for r in procs.records}
    assert "follower(s) 3 lost: flying the remaining graph, neighbours []" in logs["fcs4"]
    assert "holding" not in logs["fcs4"] + logs["fcs1"] + logs["fcs2"]
    rec = recording_from_world(fleet, record)
    errors = formation_errors(rec)
    late = rec.t > 14.0
    survivors = [0, 1, 3]
    assert errors[late][:, survivors].max() < 0.02, errors[late][:, survivors].max(axis=0)
    assert rec.x[-1, 2, 2] > rec.x[0, 2, 2] + 5.0  # vehicle 3, dropped, has fallen


def test_an_idle_fleet_stays_on_the_ground_disarmed_for_a_ground_station_and_shuts_down_cleanly(tmp_path) -> None:
    from tests.support.mavlink_recorder import MavlinkRecorder

    offset = random.randrange(0, 400, 7)
    gs = MavlinkRecorder(14550 + offset)
    process = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--vehicles", "2", "--out", str(tmp_path),
         "--duration", "25", "--port-offset", str(offset)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not {1, 2, 100} <= {m.get_srcSystem() for m in gs.by_type["HEARTBEAT"]
                                                                   if m.system_status != 0}:
            gs.pump(0.2)
        beats = {m.get_srcSystem(): m for m in gs.by_type["HEARTBEAT"]}
        assert {1, 2, 100} <= set(beats)
        assert not beats[1].base_mode & mavlink_armed()
        gs.pump(1.0)
        positions = [m for m in gs.by_type["LOCAL_POSITION_NED"] if m.get_srcSystem() == 2]
        assert positions and abs(positions[-1].z) < 1e-3  # on the ground
        assert abs(positions[-1].y - 2.0) < 1e-3  # line abreast, 4 m apart around home
        process.send_signal(signal.SIGINT)
        assert process.wait(60) == 0
    finally:
        gs.close()
        if process.poll() is None:
            process.kill()
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ended_by"] == "stopped by signal"
    assert {p["name"] for p in report["processes"]} == {"tlog", "router", "world", "leader", "fcs1", "fcs2"}
    assert all(p["exit_code"] == 0 for p in report["processes"])


def mavlink_armed() -> int:
    from pymavlink.dialects.v20 import common as mavlink

    return mavlink.MAV_MODE_FLAG_SAFETY_ARMED
