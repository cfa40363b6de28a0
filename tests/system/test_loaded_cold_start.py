"""A cold start on a busy machine: ``heli-fleet up --mission`` with both cores loaded and no
compiled kernel completes, slower, and says what it is doing as it happens.

Both cores are kept busy by two ``python -c "while True: pass"`` processes (started and killed
here), and numba's cache is a fresh folder: every kernel compiles during the run, as on a fresh
clone. Before, such a run failed 4 times in 5 (the world's 30 s connect deadline, the 30 s
followers-ready wait, the 5 wall-s silence rule); now each wait is progress-based or in
simulated time. Its stdout is a pipe: the lines must arrive while the run goes on, not at the end.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import ROOT, reaped

pytestmark = [pytest.mark.system, pytest.mark.load]

MISSION = """\
[mission]
name = "hop"
followers = 2

[[step]]
action = "arm"

[[step]]
action = "takeoff"
alt_m = 2.0

[[step]]
action = "wait"
until = "mode"
mode = "HOLD"
timeout_s = 40.0

[[step]]
action = "land"

[[step]]
action = "wait"
until = "disarmed"
timeout_s = 60.0
"""


def test_a_cold_start_with_both_cores_loaded_completes_and_prints_its_progress_as_it_happens(tmp_path: Path) -> None:
    (tmp_path / "hop.toml").write_text(MISSION)
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # a plain pipe, as a user's
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")  # nothing compiled yet: a fresh clone
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    lines: list[tuple[str, bool]] = []  # (line, the run was still going when it arrived)
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--mission", str(tmp_path / "hop.toml"),
             "--vehicles", "2", "--out", str(out), "--port-offset", str(random.randrange(3200, 3400, 10))],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        with reaped(process):
            for line in process.stdout:
                lines.append((line.rstrip("\n"), process.poll() is None))
            process.wait(timeout=60)
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
    output = "\n".join(text for text, _ in lines)
    assert process.returncode == 0, output
    assert "hop: mission complete; 5/5 steps" in output
    report = json.loads((out / "report.json").read_text())
    assert report["ended_by"] == "mission complete" and report["metrics"]["mission_steps_ok"] == "5/5"
    stages = ["warmup: kernels of controller fmnndo", "starting the fleet:", "fleet up:", "step 1/5: arm",
              "step 5/5:"]
    found = [next(i for i, (text, _) in enumerate(lines) if stage in text) for stage in stages]
    assert found == sorted(found), output
    live = {stage: lines[i][1] for stage, i in zip(stages, found, strict=True)}
    assert all(live.values()), live  # each arrived through the pipe while the run was still going
