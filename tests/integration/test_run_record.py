"""Run records of ``heli-fleet up``: telemetry logs pymavlink reads, a self-contained report.html,
config copies, and a report that says what ended the run, also after Ctrl-C or a killed process."""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.support import ROOT, reaped
from tests.support.report_page import assert_figures_embedded, heartbeats, read_page

FOLLOWER_TYPE = 4  # MAV_TYPE_HELICOPTER


def up(out: Path, offset: int, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--scenario", "paper", "--out", str(out),
               "--port-offset", str(offset), *extra]
    return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for_text(path: Path, text: str, timeout_s: float, process: subprocess.Popen) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        assert process.poll() is None, process.stdout.read()
        time.sleep(0.1)
    raise AssertionError(f"{path.name} never said {text!r}")


def test_a_short_fleet_run_leaves_tlogs_with_heartbeats_of_every_vehicle_and_a_self_contained_html_report(
        tmp_path) -> None:
    offset = random.randrange(1000, 1400, 10)
    started = time.time()
    process = up(tmp_path, offset, "--duration", "2")
    output, _ = process.communicate(timeout=300)
    assert process.returncode == 0, output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ended_by"] == "duration" and report["duration_s"] > 1.99
    for sid in (1, 2, 3, 4):
        beats = heartbeats(tmp_path / "tlogs" / f"vehicle_{sid}.tlog")
        assert beats and {m.get_srcSystem() for m in beats} == {sid} and beats[0].type == FOLLOWER_TYPE
        assert started < beats[0]._timestamp < time.time()  # the standard tlog stamp: wall-clock µs
    assert {m.get_srcSystem() for m in heartbeats(tmp_path / "tlogs" / "leader_100.tlog")} == {100}
    assert report["telemetry"]["logs"]["vehicle_1"]["frames"] > 10
    assert (tmp_path / "config" / "fleet.toml").read_bytes() == (tmp_path / "fleet.toml").read_bytes()
    assert (tmp_path / "config" / "scenario.toml").read_text() == (ROOT / "heliform/scenarios/paper.toml").read_text()
    errors = np.load(tmp_path / "timeseries.npz")["formation_error"]  # (K, N), from the world's record
    assert errors.shape[1] == 4  # decimated to the outer loop: its last sample is 5 ms before the final one
    assert errors[-1].max() == pytest.approx(report["metrics"]["formation_error_final_m"], rel=0.02)
    assert errors[-1].max() < 0.6 * errors[0].max()  # converging from the initial offsets
    page = read_page(tmp_path / "report.html")
    assert page.ended_by == "duration"
    assert len(report["plots"]) >= 3
    assert_figures_embedded(page, report["plots"], tmp_path)
    text = (tmp_path / "report.html").read_text()
    assert "formation_error_final_m" in text and "fcs4" in text and "vehicle_4.tlog" in text


def test_ctrl_c_during_heli_fleet_up_stops_everything_and_the_report_says_it_was_interrupted(tmp_path) -> None:
    offset = random.randrange(1400, 1800, 10)
    process = up(tmp_path, offset, "--duration", "60", "--speed", "1")
    with reaped(process):
        wait_for_text(tmp_path / "logs" / "world.log", "participants up", 120, process)
        time.sleep(2.0)
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=120)
    assert process.returncode == 130, output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ended_by"] == "interrupted by SIGINT"
    assert 0.5 < report["duration_s"] < 30
    statuses = {p["name"]: p for p in report["processes"]}
    assert statuses["world"]["exit_code"] == 0 and statuses["world"]["stopped_by_launcher"]
    assert all(p["exit_code"] is not None for p in report["processes"])
    assert read_page(tmp_path / "report.html").ended_by == "interrupted by SIGINT"
    assert len(heartbeats(tmp_path / "tlogs" / "vehicle_3.tlog")) >= 1
    assert "metrics" in report  # the world wrote its record on SIGTERM


def _pid_of(fleet_file: Path, *args: str) -> int:
    wanted = [str(fleet_file), *args]
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if all(w in argv for w in wanted) and "fcs.cli" in argv:
            return int(entry.name)
    raise AssertionError(f"no process with {wanted}")


def test_a_killed_flight_controller_ends_the_run_and_the_report_names_it_with_its_exit_status(tmp_path) -> None:
    offset = random.randrange(1800, 2200, 10)
    process = up(tmp_path, offset, "--duration", "60", "--speed", "1")
    with reaped(process):
        wait_for_text(tmp_path / "logs" / "world.log", "participants up", 120, process)
        time.sleep(2.0)
        os.kill(_pid_of(tmp_path / "fleet.toml", "--id", "2"), signal.SIGKILL)
        output, _ = process.communicate(timeout=120)
    assert process.returncode == 1, output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ended_by"].startswith("world failed: ") and "vehicle 2" in report["ended_by"]
    fcs2 = next(p for p in report["processes"] if p["name"] == "fcs2")
    assert fcs2["exit_code"] == -signal.SIGKILL and not fcs2["stopped_by_launcher"]
    assert any(e["what"] == "fcs2 ended: killed by SIGKILL" for e in report["events"])
    page = (tmp_path / "report.html").read_text()
    assert "killed by SIGKILL" in page and "vehicle 2" in read_page(tmp_path / "report.html").ended_by
    assert len(heartbeats(tmp_path / "tlogs" / "vehicle_2.tlog")) >= 1  # its log is complete up to its death


def test_an_in_process_run_also_leaves_its_scenario_and_a_report_html_with_its_figures(run_cli, tmp_path) -> None:
    result = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", "reshape", "--out", str(tmp_path), "--duration", "0.5",
                     "--quiet")
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert (tmp_path / "config" / "scenario.toml").read_text() == (ROOT / "heliform/scenarios/reshape.toml").read_text()
    page = read_page(tmp_path / "report.html")
    assert len(report["plots"]) >= 6  # the observer figures too
    assert_figures_embedded(page, report["plots"], tmp_path)
    assert "time_to_0p1m_s" in (tmp_path / "report.html").read_text()


def test_a_fleet_that_cannot_start_still_leaves_a_report_naming_the_process_and_why(tmp_path) -> None:
    offset = random.randrange(2200, 2600, 10)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 14530 + offset))  # the telemetry recorder's port
    try:
        process = up(tmp_path, offset, "--duration", "2")
        output, _ = process.communicate(timeout=120)
    finally:
        taken.close()
    assert process.returncode == 1, output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["ended_by"].startswith("start-up failed: tlog exited (1)")
    assert "cannot listen on udp:127.0.0.1" in (tmp_path / "logs" / "tlog.log").read_text()
    assert read_page(tmp_path / "report.html").ended_by == report["ended_by"]
