"""The report of a mission run that failed early: the mission's step count, the first cause in its
headline, ``report.json`` before the figures, and figures of an empty record (no IndexError)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gcs_tools.fleet.launcher import failed_processes, last_error_line, write_fleet_file
from gcs_tools.fleet.run_record import _figures_and_page, finish_mission_record
from gcs_tools.missions.script import shipped_mission
from heliform.fleet import load_fleet

WORLD_LOG = """\
heli-sitl: serving 5 participants (tcp 127.0.0.1, ports 4560-4563, 4659)
heli-sitl: waiting for vehicles 1, 2, 3, 4 (tcp 127.0.0.1, ports 4560, 4561, 4562, 4563; 30 s left)
heli-sitl: waiting for vehicles 1, 2, 3, 4 (tcp 127.0.0.1, ports 4560, 4561, 4562, 4563; 25 s left)
heli-sitl: vehicles 1, 2, 3, 4 did not connect within 30 s
heli-sitl: record: 0 samples
"""


def start_failure_report(steps_total: int = 13) -> dict:
    return {"ended_by": "start-up failed: world exited (1) before saying 'participants up'",
            "mission": {"name": "demo", "ok": False, "steps_total": steps_total, "steps": []}}


def test_a_run_that_failed_before_its_first_step_reports_0_of_13_steps(tmp_path: Path) -> None:
    scenario = shipped_mission("demo").with_name("demo_fleet.toml")
    fleet = load_fleet(write_fleet_file(tmp_path / "fleet.toml", str(scenario)))
    report = finish_mission_record(tmp_path, fleet, start_failure_report(), tmp_path / "world_record.npz",
                                   None, "demo")
    assert report["metrics"]["mission_steps_ok"] == "0/13"
    assert json.loads((tmp_path / "report.json").read_text())["metrics"]["mission_steps_ok"] == "0/13"


def test_report_json_is_written_before_the_figures_and_keeps_the_metrics_when_drawing_fails(tmp_path) -> None:
    np.savez(tmp_path / "timeseries.npz", t=np.zeros(0))
    seen = {}

    def draw() -> list[Path]:
        seen["metrics"] = json.loads((tmp_path / "report.json").read_text()).get("metrics")
        raise IndexError("index 0 is out of bounds for axis 0 with size 0")

    report = _figures_and_page(tmp_path, {"ended_by": "x", "metrics": {"mission_steps_ok": "0/13"}}, draw)
    assert seen["metrics"] == {"mission_steps_ok": "0/13"}
    written = json.loads((tmp_path / "report.json").read_text())
    assert written["metrics"] == {"mission_steps_ok": "0/13"}
    assert written["plots_skipped"] == report["plots_skipped"] == (
        "plotting failed: IndexError('index 0 is out of bounds for axis 0 with size 0')")


def test_the_figures_of_a_run_whose_world_recorded_nothing_are_drawn_empty(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from gcs_tools.sim.plots import plot_mission

    np.savez(tmp_path / "timeseries.npz", t=np.zeros(0), p_ned=np.zeros((0, 4, 3)), on_ground=np.zeros((0, 4)),
             system_ids=np.arange(1, 5), leader_track=np.zeros((0, 4)), formation_1=np.zeros((0, 3)))
    written = plot_mission(tmp_path / "timeseries.npz", [], tmp_path, "empty")
    assert sorted(p.name for p in written) == ["altitude.png", "formation_error.png", "map.png"]


@pytest.mark.parametrize(("log", "expected"), [
    (WORLD_LOG, "heli-sitl: vehicles 1, 2, 3, 4 did not connect within 30 s"),
    ("Traceback (most recent call last):\n  File \"x.py\", line 1\nOSError: [Errno 98] Address already in use\n",
     "OSError: [Errno 98] Address already in use"),
    ("heli-fcs 1: kernels ready\nheli-fcs 1: plant link up\n", "heli-fcs 1: plant link up"),
    ("", ""),
])
def test_the_cause_of_a_failed_process_is_its_logs_last_error_line(tmp_path: Path, log: str, expected: str) -> None:
    path = tmp_path / "world.log"
    path.write_text(log)
    assert last_error_line(path) == expected


def test_a_failed_process_is_named_with_its_exit_status_and_first_cause(tmp_path: Path) -> None:
    path = tmp_path / "world.log"
    path.write_text(WORLD_LOG)
    world = SimpleNamespace(name="world", log_path=path, process=SimpleNamespace(returncode=1))
    assert failed_processes([world]) == "world (exit 1: heli-sitl: vehicles 1, 2, 3, 4 did not connect within 30 s)"
