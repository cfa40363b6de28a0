"""A lockstep mission is reproducible: the same mission file and seed fly the same run.

``heli-fleet up --mission`` runs the world gated (``heli-sitl serve --gate``, docs/missions.md,
"Simulated times"): every step acts while the world holds at a simulated time, so the ground
station's commands take effect at that time whatever the wall clock did. Two runs of a short
mission with every kind of step of the demo (param, arm, takeoff, wait for a mode, mode,
formation change, wait until formed, a timed wait through a gust, land, wait until disarmed) on
two followers, in one ``heli-fcs`` each, give the same metrics to the last digit, the same step
times and the same true states in the world's record.
"""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support import ROOT, reaped

DATA = ROOT / "tests" / "data"
#: the world's plant step of the gated fleet (500 Hz), s
PLANT_DT_S = 0.002


def fly(out: Path, port_offset: int) -> dict:
    process = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--mission", str(DATA / "gated_mission.toml"),
         "--scenario", str(DATA / "gated_fleet.toml"), "--seed", "11", "--out", str(out),
         "--port-offset", str(port_offset)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with reaped(process):
        output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    return {"out": out, "output": output, "report": json.loads((out / "report.json").read_text())}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> list[dict]:
    base = random.randrange(3200, 3400, 20)
    return [fly(tmp_path_factory.mktemp(f"gated{k}"), base + 10 * k) for k in range(2)]


def test_two_gated_runs_of_one_mission_and_seed_give_the_same_metrics_to_the_last_digit(runs) -> None:
    first, second = (r["report"] for r in runs)
    assert first["ended_by"] == second["ended_by"] == "mission complete"
    assert first["metrics"]["mission_steps_ok"] == "10/10"
    assert first["metrics"] == second["metrics"]
    keys = ("step", "ok", "t_start_s", "t_end_s", "detail", "formation_error_max_m")
    assert [{k: s[k] for k in keys} for s in first["mission"]["steps"]] == \
        [{k: s[k] for k in keys} for s in second["mission"]["steps"]]
    assert first["world"]["gate"]["holds"] == second["world"]["gate"]["holds"] > 100


def test_two_gated_runs_record_the_same_true_states_at_every_one_of_their_samples(runs) -> None:
    a, b = (np.load(r["out"] / "timeseries.npz") for r in runs)
    assert a["p_ned"].shape == b["p_ned"].shape and a["p_ned"].shape[0] > 500  # 50 Hz over > 10 s
    assert np.array_equal(a["t"], b["t"]) and np.array_equal(a["p_ned"], b["p_ned"])


def test_the_gust_hits_the_wedge_in_the_timed_wait_of_both_runs(runs) -> None:
    for r in runs:
        steps = r["report"]["mission"]["steps"]
        timed = next(s for s in steps if s["step"].startswith("wait seconds"))
        assert timed["t_start_s"] < 7.0 and timed["t_end_s"] > 9.0  # the gust: t = 7-9 s
        assert timed["formation_error_max_m"] is not None


def test_every_mission_command_takes_effect_at_its_steps_simulated_time(runs) -> None:
    """A vehicle handles each command after the states before the step's time and before that
    time's: its audit log (``t_s``, the link clock of the last state it flew) says one plant step
    before the step's ``t_start_s``, for every command, on both runs."""
    for r in runs:
        steps = r["report"]["mission"]["steps"]
        acting = [s for s in steps if not s["step"].startswith("wait")]
        for sysid in (1, 2):
            lines = (r["out"] / "audit" / f"vehicle_{sysid}.jsonl").read_text().splitlines()
            events = [e for e in map(json.loads, lines) if e["source"] and e["source"]["system"] == 255]
            handled = sorted({round(e["t_s"] + PLANT_DT_S, 3) for e in events})
            assert handled == sorted({round(s["t_start_s"], 3) for s in acting}), (sysid, events)
