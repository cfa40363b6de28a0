"""``heli-fleet up``: a whole SITL fleet on one machine, as separate processes.

With a scenario: the embedded Zenoh router, the world (airborne at the scenario's initial
state, as the in-process run starts), the virtual leader and one heli-fcs per follower
(armed, in FORMATION from the first sample) fly the scenario in lockstep or real time. The
launcher then stops every process and writes the same ``report.json`` as ``heli-fleet sim``,
with ``mode`` "lockstep" or "realtime" and every process's exit status. The metrics come
from the world's record of the true states.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from fcs.control.graph import CommGraph
from fcs.control.trajectory import trajectory_from_table
from gcs_tools.inprocess import Recording, build_slots, controller_config
from gcs_tools.launcher import FleetProcesses, write_fleet_file
from gcs_tools.metrics import compute_metrics
from heliform.atomic import write_json_atomic
from heliform.fleet import Fleet, load_fleet

__all__ = ["recording_from_world", "run_fleet"]


def recording_from_world(fleet: Fleet, record_path: Path) -> Recording:
    """A :class:`Recording` of the true states and inputs the world recorded (no controller internals)."""
    data = np.load(record_path)
    t, x, u = data["t"], data["x"], data["u"]
    scenario = fleet.scenario
    slots = build_slots(scenario)
    delta = np.empty_like(x[:, :, 0:3])
    delta_dot = np.empty_like(delta)
    for k in range(len(t)):
        d, dd, _ = slots.sample(float(t[k]))
        delta[k], delta_dot[k] = d, dd
    config = controller_config(scenario, "fmnndo")
    inner_us, outer_us, _ = config.rates.periods_us()
    t_us = np.round(t * 1e6).astype(np.int64)
    airframe = scenario.true_airframe
    return Recording(
        t=t, x=x, u=u, theta_d=None, theta_ref=None,
        leader=trajectory_from_table(scenario.table("leader")).sample(t),
        delta=delta, delta_dot=delta_dot,
        outer_k=np.flatnonzero(t_us % outer_us == 0), inner_k=np.flatnonzero(t_us % inner_us == 0),
        outer_d_hat=None, outer_fgu=None, inner_d_hat=None, inner_fgu=None,
        outer_w_norm=None, outer_rho=None, inner_w_norm=None, inner_rho=None,
        graph=CommGraph(scenario.adjacency, scenario.leader_links),
        limits={"T_M_N": (airframe.T_M_min_N, airframe.T_M_max_N), "T_T_N": (airframe.T_T_min_N, airframe.T_T_max_N),
                "a_rad": (-airframe.a_max_rad, airframe.a_max_rad), "b_rad": (-airframe.b_max_rad, airframe.b_max_rad)},
        inner_period_s=inner_us * 1e-6, outer_period_s=outer_us * 1e-6,
        info={"plant_dt_s": float(t[1] - t[0]) if len(t) > 1 else 1e-3},
    )


def run_fleet(fleet_path: Path, out: Path, duration_s: float, progress=None, timeout_s: float | None = None) -> dict:
    """Fly the fleet file's scenario with real processes; write and return ``report.json``."""
    fleet = load_fleet(fleet_path)
    out.mkdir(parents=True, exist_ok=True)
    record_path, summary_path = out / "world_record.npz", out / "world_summary.json"
    start = time.monotonic()
    deadline = start + (timeout_s if timeout_s is not None else 600.0 + 60.0 * duration_s)
    with FleetProcesses(out) as procs:
        listen = [arg for endpoint in fleet.zenoh_router_listen for arg in ("--listen", endpoint)]
        router = procs.start("router", ["-m", "gcs_tools.router", *listen])
        procs.wait_for_line(router, "ready", 30.0)
        world = procs.start("world", ["-m", "sitl.cli", "serve", "--config", str(fleet_path), "--duration",
                                      str(duration_s), "--start", "scenario", "--record", str(record_path),
                                      "--summary", str(summary_path)])
        procs.start("leader", ["-m", "fcs.cli", "--config", str(fleet_path), "--leader"])
        for sysid in fleet.system_ids:
            procs.start(f"fcs{sysid}", ["-m", "fcs.cli", "--config", str(fleet_path), "--id", str(sysid),
                                        "--autostart", "formation"])
        ended_by = "duration"
        while world.process.poll() is None:
            if time.monotonic() > deadline:
                ended_by = "launcher timeout"
                break
            if progress is not None:
                progress(min(1.0, _sim_time(world.log_path) / duration_s))
            time.sleep(0.2)
        wall = time.monotonic() - start
        world_code = world.process.poll()
        if world_code not in (None, 0):
            ended_by = f"world exited with status {world_code}"
        procs.stop_all()
        processes = [r.status() for r in procs.records]
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    report = {
        "scenario": fleet.scenario.name,
        "controller": "fmnndo",
        "mode": fleet.clock,
        "vehicles": fleet.n,
        "duration_s": summary.get("sim_time_s", duration_s),
        "wall_s": summary.get("wall_s", wall),
        "real_time_factor": summary.get("real_time_factor"),
        "ended_by": ended_by,
        "processes": processes,
        "world": summary,
    }
    if record_path.exists():
        rec = recording_from_world(fleet, record_path)
        if len(rec.t) > 1:
            report["metrics"] = compute_metrics(rec, observers=False)
    write_json_atomic(out / "report.json", report)
    return report


def _sim_time(log_path: Path) -> float:
    """The world's latest progress line "t = X s" (0 if none yet)."""
    try:
        text = log_path.read_text(errors="replace")[-2000:]
    except OSError:
        return 0.0
    marker = text.rfind("t = ")
    if marker < 0:
        return 0.0
    try:
        return float(text[marker + 4:].split()[0])
    except (ValueError, IndexError):
        return 0.0


def prepare_fleet_file(out: Path, scenario: str, clock: str, speed: float, seed: int | None = None,
                       port_offset: int = 0) -> Path:
    """A fleet file in ``out`` for one machine, standard ports shifted by ``port_offset``."""
    return write_fleet_file(out / "fleet.toml", scenario, clock=clock, speed=speed, seed=seed,
                            base_port=4560 + port_offset, zenoh_port=7447 + port_offset,
                            gcs_port=14550 + port_offset, api_base_port=14540 + port_offset)
