"""Mission scripts: validation on load, the formation-error bookkeeping, and whole missions flown by
``heli-fleet demo`` and ``heli-fleet up --mission`` (real processes, lockstep, MAVLink on loopback)."""

from __future__ import annotations

import json
import math
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_tools.missions.script import ACTIONS, load_mission, shipped_mission
from gcs_tools.sim.mission_metrics import mission_metrics
from heliform.config import ConfigError
from tests.support import ROOT, reaped
from tests.support.report_page import assert_figures_embedded, heartbeats, read_page

HEAD = '[mission]\nname = "t"\n\n'


def mission_file(tmp_path: Path, steps: str, head: str = HEAD) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(head + steps)
    return path


def test_the_shipped_demo_mission_loads_with_every_step_of_the_brief_in_order() -> None:
    mission = load_mission(shipped_mission("demo"))
    actions = [s.action for s in mission.steps]
    assert mission.followers == 4 and mission.on_failure == "land"
    flying = [a for a in actions if a not in ("param", "wait")]
    assert flying == ["arm", "takeoff", "mode", "formation", "leader_path", "formation", "land"]
    shapes = [s.args["shape"] for s in mission.steps if s.action == "formation"]
    assert shapes == ["wedge", "line"]
    assert all(s.action in ACTIONS for s in mission.steps)


@pytest.mark.parametrize(("steps", "line", "field", "words"), [
    ('[[step]]\naction = "fly"\n', 5, "step[0].action", "must be one of"),
    ('[[step]]\naction = "arm"\n\n[[step]]\naction = "takeoff"\nalt_m = -5\n', 9, "step[1].alt_m", "must be > 0"),
    ('[[step]]\naction = "takeoff"\nalt_m = nan\n', 6, "step[0].alt_m", "finite"),
    ('[[step]]\naction = "takeoff"\n', 4, "step[0].alt_m", "missing required field"),
    ('[[step]]\naction = "wait"\nseconds = 3\nuntil = "formed"\n', 6, "step[0].seconds", "exactly one"),
    ('[[step]]\naction = "formation"\nshape = "blob"\n', 6, "step[0].shape", "wedge"),
    ('[[step]]\naction = "formation"\nshape = "line"\nat = "soon"\n', 7, "step[0].at", "+S"),
    ('[[step]]\naction = "leader_path"\nfile = "nowhere.toml"\n', 6, "step[0].file", "no such file"),
    ('[[step]]\naction = "arm"\nids = [0]\n', 6, "step[0].ids", "1..64"),
    ('[[step]]\naction = "land"\naltitude = 3\n', 6, "step[0].altitude", "unknown field"),
])
def test_a_bad_mission_file_is_refused_naming_the_line_and_the_field(tmp_path, steps, line, field, words) -> None:
    with pytest.raises(ConfigError) as info:
        load_mission(mission_file(tmp_path, steps))
    assert (info.value.line, info.value.field) == (line, field), str(info.value)
    assert words in str(info.value)


def test_a_mission_without_steps_is_refused(tmp_path) -> None:
    with pytest.raises(ConfigError, match="at least one"):
        load_mission(mission_file(tmp_path, ""))


def test_formation_errors_count_only_samples_in_formation_inside_each_steps_window() -> None:
    # (link time s, error m, mode): mode 4 is FORMATION, 3 HOLD
    series = {1: np.array([[1.0, 5.0, 3], [2.0, 0.30, 4], [3.0, 0.10, 4], [6.0, 0.05, 4], [8.0, 9.0, 6]]),
              2: np.array([[2.5, 0.20, 4], [3.5, 0.40, 4], [6.5, 0.02, 4]])}
    steps = [{"step": "takeoff alt_m=10", "t_start_s": 0.0, "t_end_s": 1.5, "ok": True},
             {"step": "leader_path speed_mps=2 wait=True waypoints=3", "t_start_s": 1.5, "t_end_s": 4.0, "ok": True},
             {"step": "wait until=formed", "t_start_s": 4.0, "t_end_s": 7.0, "ok": False}]
    metrics = mission_metrics(series, steps)
    assert [s["formation_error_max_m"] for s in steps] == [None, 0.4, 0.05]
    assert metrics == {"mission_steps_ok": "2/3", "formation_error_max_in_formation_m": 0.4,
                       "formation_error_max_during_leader_path_m": 0.4, "formation_error_final_m": 0.05}


def heli_fleet(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "gcs_tools.cli.fleet", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    # all four followers and the leader in one heli-fcs (fcs.host): the same mission, about twice as fast;
    # CI's main job runs the demo as a user does, one process per vehicle
    process = heli_fleet("demo", "--out", str(out), "--port-offset", str(random.randrange(2600, 2800, 10)),
                         "--vehicles-per-process", "4")
    with reaped(process):
        output, _ = process.communicate(timeout=600)
    return {"out": out, "code": process.returncode, "output": output,
            "report": json.loads((out / "report.json").read_text())}


def test_heli_fleet_demo_flies_every_step_and_prints_where_its_report_is(demo) -> None:
    assert demo["code"] == 0, demo["output"]
    assert "demo: mission complete; 13/13 steps" in demo["output"]
    assert f"report: {demo['out'] / 'report.html'}" in demo["output"]
    report = demo["report"]
    assert report["ended_by"] == "mission complete" and report["mission"]["ok"]
    steps = report["mission"]["steps"]
    assert len(steps) == 13 and all(s["ok"] for s in steps)
    arm = next(s for s in steps if s["step"] == "arm")
    assert arm["answers"] == [f"vehicle {i}: ACCEPTED" for i in (1, 2, 3, 4)]
    times = [s["t_start_s"] for s in steps]
    assert times == sorted(times) and steps[-1]["t_end_s"] > 50.0  # simulated seconds of the mission


def test_the_demo_formation_holds_through_the_gusty_leader_path_and_ends_tight(demo) -> None:
    m = demo["report"]["metrics"]
    # measured: 0.0338 m at worst (the 1-cosine gust at t = 50 s while the leader turned; 0.4321 m with the
    # static reference gains); at the end, when the line was formed to the mission's 0.1 m and the land command
    # came, the last FORMATION sample (0.0325 m; the gated world makes both the same on every run,
    # tests/system/test_mission_gated.py)
    assert m["formation_error_max_during_leader_path_m"] < 0.1
    assert m["formation_error_final_m"] < 0.1
    path = next(s for s in demo["report"]["mission"]["steps"] if s["step"].startswith("leader_path"))
    assert path["detail"] == "3 of 3 waypoints reached"


def test_the_demo_fleet_ends_landed_and_disarmed_over_its_line_slots(demo) -> None:
    world = demo["report"]["world"]
    followers = [v for v in world["vehicles"] if v["role"] == "follower"]
    assert len(followers) == 4 and all(v["on_ground"] for v in followers)
    data = np.load(demo["out"] / "timeseries.npz")
    final = data["p_ned"][-1]
    leader_end = data["leader_track"][-1, 1:3]  # the triangle ends over home
    assert np.allclose(leader_end, [0.0, 0.0], atol=0.2)
    east = np.sort(final[:, 1])
    assert np.allclose(np.diff(east), 4.0, atol=0.3)  # the line: 4 m apart, abreast
    assert np.ptp(final[:, 0]) < 0.3


def test_the_demo_record_holds_tlogs_the_config_and_a_self_contained_page(demo) -> None:
    out = demo["out"]
    assert {p.name for p in (out / "config").iterdir()} >= {"fleet.toml", "scenario.toml", "mission.toml"}
    for sysid in (1, 2, 3, 4):
        beats = heartbeats(out / "tlogs" / f"vehicle_{sysid}.tlog")
        wall_s = beats[-1]._timestamp - beats[0]._timestamp  # the tlog's wall-clock stamps
        # 1 Hz of wall time over the whole run (a loaded machine may delay a few: 10 %)
        assert len(beats) > 10 and abs(len(beats) - 1 - wall_s) <= 2 + 0.1 * wall_s
    page = read_page(out / "report.html")
    assert page.ended_by == "mission complete"
    assert len(demo["report"]["plots"]) == 3
    assert_figures_embedded(page, demo["report"]["plots"], out)
    assert all((out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for name in demo["report"]["plots"])
    text = (out / "report.html").read_text()
    assert "Mission: demo" in text and text.count("<span class=\"ok\">ok</span>") == 13


def test_ctrl_c_during_a_mission_leaves_the_record_and_the_report_says_where_it_stopped(tmp_path) -> None:
    mission = mission_file(tmp_path, '[[step]]\naction = "arm"\n\n[[step]]\naction = "takeoff"\nalt_m = 3.0\n\n'
                                     '[[step]]\naction = "wait"\nuntil = "mode"\nmode = "HOLD"\n\n'
                                     '[[step]]\naction = "wait"\nseconds = 600\n')
    out = tmp_path / "run"
    process = heli_fleet("up", "--mission", str(mission), "--vehicles", "2", "--out", str(out),
                         "--port-offset", str(random.randrange(2800, 3000, 10)))
    lines = []
    with reaped(process):
        end = time.monotonic() + 180
        while time.monotonic() < end:
            line = process.stdout.readline()
            lines.append(line)
            if "step 4/4" in line or not line:
                break
        time.sleep(2.0)
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=120)
    output = "".join(lines) + output
    assert process.returncode == 130, output
    report = json.loads((out / "report.json").read_text())
    assert report["ended_by"] == "interrupted by SIGINT"
    steps = report["mission"]["steps"]
    assert [s["ok"] for s in steps] == [True, True, True, False] and steps[-1]["detail"] == "stopped"
    assert all(p["exit_code"] is not None for p in report["processes"])
    assert read_page(out / "report.html").ended_by == "interrupted by SIGINT"
    for name in ("world", "router", "leader", "fcs1", "fcs2", "tlog"):
        assert (out / "logs" / f"{name}.log").stat().st_size > 0, name
    assert len(heartbeats(out / "tlogs" / "vehicle_2.tlog")) >= 1
    data = np.load(out / "timeseries.npz")
    assert math.isclose(float(-data["p_ned"][-1, 0, 2]), 3.0, abs_tol=0.1)  # it was hovering at 3 m


def test_a_step_a_vehicle_refuses_ends_the_mission_with_the_vehicles_reason(tmp_path) -> None:
    mission = mission_file(tmp_path, '[[step]]\naction = "takeoff"\nalt_m = 3.0\n\n[[step]]\naction = "land"\n')
    out = tmp_path / "run"
    process = heli_fleet("up", "--mission", str(mission), "--vehicles", "1", "--out", str(out),
                         "--port-offset", str(random.randrange(3000, 3200, 10)))
    with reaped(process):
        output, _ = process.communicate(timeout=180)
    assert process.returncode == 1, output
    report = json.loads((out / "report.json").read_text())
    assert report["ended_by"] == ("mission failed at step 1 (takeoff alt_m=3): "
                                  "vehicle 1: DENIED: takeoff refused: not armed")
    assert [s["ok"] for s in report["mission"]["steps"]] == [False]  # the land step was not tried
    assert report["ended_by"] in output
