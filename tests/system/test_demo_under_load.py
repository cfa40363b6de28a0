"""The README's main job on a busy machine, and the whole-fleet commands under the same load.

Both cores are kept busy by two ``python -c "while True: pass"`` processes for each test, and numba's cache
is a fresh folder, as on a fresh clone: ``heli-fleet demo`` (one process per vehicle, as the README runs it)
completes on the first try with every step and the quiet run's accuracy; ``heli-gcs arm --all`` then
``takeoff --all`` against an idle fleet act on every vehicle. Minutes long, so not in the default run:
``python -m pytest -m load`` (CI runs it as a step of its own).
"""

from __future__ import annotations

import json
import os
import random
import re
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

from tests.support import ROOT, reaped

pytestmark = [pytest.mark.system, pytest.mark.load]

FOLLOWERS = [1, 2, 3, 4]


@contextmanager
def both_cores_busy():
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()


def cold_env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")  # nothing compiled yet
    return env


def test_the_demo_completes_on_the_first_try_with_both_cores_busy_and_no_compiled_kernel(tmp_path) -> None:
    out = tmp_path / "demo"
    with both_cores_busy():
        process = subprocess.Popen(
            [sys.executable, "-m", "gcs_tools.cli.fleet", "demo", "--out", str(out),
             "--port-offset", str(random.randrange(3400, 3600, 10))],
            cwd=ROOT, env=cold_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        with reaped(process):
            output, _ = process.communicate(timeout=1500)
    assert process.returncode == 0, output
    assert "demo: mission complete; 13/13 steps" in output
    report = json.loads((out / "report.json").read_text())
    assert report["ended_by"] == "mission complete" and report["metrics"]["mission_steps_ok"] == "13/13"
    m = report["metrics"]
    # a quiet run: 0.44 m at worst through the gust, under 0.1 m at the end (tests/integration/test_mission.py)
    assert m["formation_error_max_during_leader_path_m"] < 0.8
    assert m["formation_error_final_m"] < 0.15


def heli_gcs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli.gcs", *args],
                          capture_output=True, text=True, timeout=300)


def test_arm_all_then_takeoff_all_with_both_cores_busy_act_on_every_vehicle_of_an_idle_fleet(tmp_path) -> None:
    offset = random.randrange(3600, 3800, 10)
    with both_cores_busy():
        process = subprocess.Popen(
            [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--vehicles", "4", "--out", str(tmp_path / "idle"),
             "--port-offset", str(offset)],
            cwd=ROOT, env=cold_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        with reaped(process):
            lines = []
            for line in process.stdout:  # up to the line that says how to reach the fleet
                lines.append(line)
                if "command it with: heli-gcs" in line:
                    break
            fleet = re.search(r"heli-gcs --fleet (\S+) status", "".join(lines))
            assert fleet, "".join(lines)
            arm = heli_gcs("--fleet", fleet.group(1), "arm", "--all")
            takeoff = heli_gcs("--fleet", fleet.group(1), "takeoff", "--all", "--alt", "3")
    assert arm.returncode == 0, (arm.stdout, arm.stderr, "".join(lines))
    assert arm.stdout.splitlines() == [f"vehicle {s}: ACCEPTED" for s in FOLLOWERS]
    assert takeoff.returncode == 0, (takeoff.stdout, takeoff.stderr)
    assert takeoff.stdout.splitlines() == [f"vehicle {s}: ACCEPTED" for s in FOLLOWERS]
