"""bench/plant.py runs and reports what it timed, as JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench" / "plant.py"


def test_plant_benchmark_prints_a_json_list_for_every_fleet_size():
    result = subprocess.run(
        [sys.executable, str(BENCH), "--json", "--steps", "50", "--repeats", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    rows = json.loads(result.stdout)
    assert {(r["what"], r["vehicles"]) for r in rows} == {
        (what, n) for what in ("FleetPlant.step", "rk4_step_fleet") for n in (1, 4, 16, 64)
    }
    for r in rows:
        assert r["backend"] in ("numba", "python")
        assert r["vehicle_steps_per_s"] > 1000
        assert abs(r["vehicles"] / r["vehicle_steps_per_s"] * 1e6 / r["us_per_step"] - 1.0) < 0.02
