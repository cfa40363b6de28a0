"""What the tests share: the repository root, process reaping, cached closed-loop runs, and the
helpers beside this file (fake ground stations and controllers, fleets in network namespaces,
log readers). Nothing here is a test."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import random
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def reaped(process: subprocess.Popen):
    """Yield ``process``; whatever happens inside, it does not outlive the block (killed, waited for)."""
    try:
        yield process
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@functools.cache
def scenario_run(name: str, variant: str = "fmnndo", overrides: tuple = (), plant_rate_hz: float | None = None):
    """Fly a shipped scenario in process; return (recording, metrics). ``overrides`` are
    ``(field, value)`` pairs applied to the ControllerConfig with ``dataclasses.replace``."""
    from gcs_tools.sim.inprocess import controller_config, run_inprocess
    from gcs_tools.sim.metrics import compute_metrics
    from heliform.config import Table
    from heliform.scenario import load_scenario, parse_scenario

    scenario = load_scenario(name)
    if plant_rate_hz is not None:
        text = (ROOT / "heliform" / "scenarios" / f"{name}.toml").read_text()
        text = text.replace("plant_rate_hz = 1000.0", f"plant_rate_hz = {plant_rate_hz}")
        scenario = parse_scenario(Table.from_text(text, source=f"{name}@{plant_rate_hz}Hz"))
    config = controller_config(scenario, variant)
    if overrides:
        config = dataclasses.replace(config, **dict(overrides))
    rec = run_inprocess(scenario, variant, config=config)
    return rec, compute_metrics(rec, observers=variant != "pid")


@functools.cache
def sensor_run(name: str, sensors: str | None = None, duration_s: float | None = None, seed: int | None = None):
    """Fly a shipped scenario in process on a sensor profile (default: the scenario's); return
    (recording, metrics). Cached: the 20 s RTK run of tests/integration/test_sensor_runs.py flies once."""
    from gcs_tools.sim.inprocess import run_inprocess
    from gcs_tools.sim.metrics import compute_metrics
    from heliform.scenario import load_scenario

    rec = run_inprocess(load_scenario(name), duration_s=duration_s, seed=seed, sensors=sensors)
    return rec, compute_metrics(rec)


def fleet_ports(base: int = 20000) -> dict[str, int]:
    """``write_fleet_file`` port arguments at a random offset in ``base`` .. ``base + 899``: the world's HIL
    links, the Zenoh router, the GCS stream and the API ports, each 1000 apart."""
    offset = random.randrange(0, 900)
    return {"base_port": base + offset, "zenoh_port": base + 1000 + offset, "gcs_port": base + 2000 + offset,
            "api_base_port": base + 3000 + offset}


def fleet_up(out: Path, offset: int, duration: float, scenario: str = "paper", per_process: int = 1) -> dict:
    """``heli-fleet up --scenario SCENARIO`` (lockstep, ``--speed max``) for ``duration`` simulated
    seconds at port offset ``offset``, ``per_process`` vehicles per heli-fcs; return its report."""
    import json
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--scenario", scenario, "--out", str(out),
         "--duration", str(duration), "--port-offset", str(offset), "--no-plots",
         "--vehicles-per-process", str(per_process)],
        capture_output=True, text=True, timeout=900, cwd=ROOT,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads((out / "report.json").read_text())
