"""``heli-sitl serve`` as a real process, with fake controllers on real sockets."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from heliform.fleet import load_fleet
from tests.support.hil_client import FakeFleet, trim_controls, write_fleet

ROOT = Path(__file__).resolve().parents[2]


def serve(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sitl.cli", "serve", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=dict(os.environ))


def test_serve_with_a_bad_fleet_file_exits_2_naming_file_line_and_field_without_a_traceback(tmp_path, run_cli):
    path = write_fleet(tmp_path, on_timeout="explode")
    result = run_cli("sitl.cli", "serve", "--config", str(path), timeout=60)
    assert result.returncode == 2
    line = path.read_text().splitlines().index('on_timeout = "explode"') + 1
    assert f"FLEET.toml:{line}: world.on_timeout" in result.stderr
    assert "Traceback" not in result.stderr
    path = write_fleet(tmp_path)
    path.write_text(path.read_text().replace("endpoints = []", 'endpoints = ["tcp:127.0.0.1:1"]'))
    result = run_cli("sitl.cli", "serve", "--config", str(path), timeout=60)
    assert result.returncode == 2 and "gcs.endpoints: 'tcp:127.0.0.1:1': expected udp:HOST:PORT" in result.stderr


def test_serve_exits_1_and_names_the_vehicle_that_stopped_answering_on_stderr_and_in_the_summary(tmp_path):
    path = write_fleet(tmp_path, step_timeout_s=0.5, on_timeout="fail")
    fleet = load_fleet(path)
    trim = trim_controls(fleet)
    proc = serve("--config", str(path), "--duration", "5", "--summary", str(tmp_path / "summary.json"))
    fake = FakeFleet(fleet, policies={4: lambda t_us: (trim if t_us < 50_000 else None, 0.0)})
    try:
        fake.start(timeout=30.0)
        _, err = proc.communicate(timeout=60)
    finally:
        fake.stop()
        proc.kill()
    assert proc.returncode == 1
    assert "world: vehicle 4 did not answer at t=0.050 s" in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["status"], summary["culprits"], summary["steps"]) == ("failed", [4], 50)
    assert "vehicle 4 did not answer at t=0.050 s" in summary["reason"]


def test_serve_until_sigterm_exits_0_with_a_json_summary_line_and_a_record_of_every_step(tmp_path):
    path = write_fleet(tmp_path)
    fleet = load_fleet(path)
    record = tmp_path / "world.npz"
    proc = serve("--config", str(path), "--start", "ground", "--record", str(record))
    fake = FakeFleet(fleet, controls=[0.0] * 16)
    try:
        fake.start(timeout=30.0)
        end = time.monotonic() + 30.0
        # Odometry k carries the state after k steps, so 301 received means 300 steps done.
        while len(fake[1].odometry_us) < 301 and time.monotonic() < end:
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        fake.stop()
        proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["status"] == "stopped" and summary["steps"] >= 300
    assert "SIGTERM" in err
    data = np.load(record)
    assert set(data.files) == {"t", "x", "u", "on_ground", "system_ids", "dt_s"}
    steps = summary["steps"]
    assert data["x"].shape == (steps, 4, 12) and data["u"].shape == (steps, 4, 4)
    np.testing.assert_array_equal(data["t"], np.arange(steps) * 1e-3)
    assert np.all(data["x"][:, :, 2] == 0.0) and data["on_ground"].all()
    assert list(data["system_ids"]) == [1, 2, 3, 4]
