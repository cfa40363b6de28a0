"""``heli-fleet up``: a whole SITL fleet on one machine, as separate processes.

With a scenario: the embedded Zenoh router, the world (airborne at the scenario's initial
state, as the in-process run starts), the virtual leader and one heli-fcs per follower
(armed, in FORMATION from the first sample) fly the scenario in lockstep or real time. The
launcher then stops every process and writes the same ``report.json`` as ``heli-fleet sim``,
with ``mode`` "lockstep" or "realtime" and every process's exit status. The metrics come
from the world's record of the true states.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from gcs_tools.fleet.fleet_run import FleetRun
from gcs_tools.fleet.launcher import failed_processes, leader_apart, process_groups, start_fleet, write_fleet_file
from heliform.atomic import write_json_atomic
from heliform.fleet import Fleet, load_fleet

# start_fleet, process_groups and leader_apart live in gcs_tools.fleet.launcher, re-exported here for their callers
__all__ = ["idle_scenario", "leader_apart", "process_groups", "run_fleet", "run_idle", "start_fleet"]


def run_fleet(fleet_path: Path, out: Path, duration_s: float, progress=None, timeout_s: float | None = None,
              telemetry: str | None = None, telemetry_skipped: str | None = None, plots: bool = True,
              fcs_args: tuple[str, ...] = ()) -> dict:
    """Fly the fleet file's scenario with real processes; write the run record (``report.json``,
    ``report.html``, time series, figures, config copies, telemetry logs) and return the report.

    Parameters
    ----------
    telemetry : str, optional
        ``udp:HOST:PORT`` of the telemetry recorder (one of the fleet file's ``[gcs] endpoints``);
        None records no ``.tlog`` (``telemetry_skipped`` says why in the report).
    fcs_args : tuple of str
        Appended to every heli-fcs command line (e.g. ``--state-source truth``).

    SIGINT or SIGTERM stop the run: the world first (it writes its record and summary), then
    everything else; the report says ``ended_by = "interrupted by SIGINT"``. A process that
    ends on its own is an event in the report, with its exit status.
    """
    from gcs_tools.fleet.run_record import finish_record, telemetry_table

    with FleetRun(fleet_path, out, telemetry) as run:
        fleet = run.fleet
        deadline = run.start + (timeout_s if timeout_s is not None else 600.0 + 60.0 * duration_s)
        world_args = ["--duration", str(duration_s), "--start", "scenario", "--record", str(run.record_path),
                      "--summary", str(run.summary_path)]
        ended_by = "duration"
        try:
            world = run.launch(world_args, ["--autostart", "formation", *fcs_args])
        except RuntimeError as exc:  # a process died before it was ready (a port taken, ...)
            world, ended_by = None, f"start-up failed: {exc}"
        while world is not None and world.process.poll() is None:
            if run.stop.name is not None:
                ended_by = f"interrupted by {run.stop.name}"
                break
            if time.monotonic() > deadline:
                ended_by = "launcher timeout"
                break
            run.watch()
            if progress is not None:
                progress(min(1.0, sim_time(world.log_path) / duration_s))
            time.sleep(0.2)
        wall = time.monotonic() - run.start
        processes = run.finish()
        summary = run.summary()
        if run.world_code not in (None, 0):
            ended_by = f"world failed: {summary.get('reason') or f'exit status {run.world_code}'}"
        report = {
            "scenario": fleet.scenario.name,
            "controller": "fmnndo",
            "mode": fleet.clock,
            "vehicles": fleet.n,
            "duration_s": summary.get("sim_time_s", duration_s),
            "wall_s": summary.get("wall_s", wall),
            "real_time_factor": summary.get("real_time_factor"),
            "ended_by": ended_by,
            "events": run.events,
            "processes": processes,
            "config": run.config,
            "telemetry": telemetry_table(out, telemetry, telemetry_skipped),
            "world": summary,
        }
        return finish_record(out, fleet, report, run.record_path, f"{fleet.scenario.name} / {fleet.clock} (SITL)",
                             plots=plots)


def sim_time(log_path: Path) -> float:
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
                       port_offset: int = 0, secure: bool = False, vehicles_per_process: int = 1,
                       spin_wait_us: int | None = None) -> Path:
    """A fleet file in ``out`` for one machine, standard ports shifted by ``port_offset``; every node
    also streams to the telemetry recorder (:func:`gcs_tools.fleet.run_record.recorder_endpoint`).

    ``spin_wait_us`` None: :func:`auto_spin_wait_us` of the fleet (busy polling when the lockstep's
    processes have a core each).

    ``secure``: Zenoh with authentication, access control and TLS (:mod:`gcs_tools.fleet.secure`); the
    secrets go to ``out/zenoh-secure``, or are reused from there when a previous run wrote them.
    """
    from gcs_tools.fleet.run_record import recorder_endpoint
    from gcs_tools.fleet.secure import secure_generated_fleet

    def write(spin: int) -> Path:
        return write_fleet_file(out / "fleet.toml", scenario, clock=clock, speed=speed, seed=seed,
                                base_port=4560 + port_offset, zenoh_port=7447 + port_offset,
                                gcs_port=14550 + port_offset, api_base_port=14540 + port_offset,
                                extra_gcs_endpoints=(recorder_endpoint(port_offset),),
                                vehicles_per_process=vehicles_per_process, spin_wait_us=spin)

    path = write(spin_wait_us or 0)
    if spin_wait_us is None:
        spin = auto_spin_wait_us(load_fleet(path))
        if spin:
            path = write(spin)
    return secure_generated_fleet(path) if secure else path


#: ``spin_wait_us`` :func:`prepare_fleet_file` chooses when each lockstep process has a core:
#: longer than a turn of the other side (300-500 us in the layouts that qualify).
AUTO_SPIN_WAIT_US = 2000


def auto_spin_wait_us(fleet: Fleet, cores: int | None = None) -> int:
    """``AUTO_SPIN_WAIT_US`` when the fleet runs lockstep as fast as possible and its busy processes
    (the world and the heli-fcs processes of :func:`process_groups`, the leader's own when it has
    one) are no more than the machine's cores (``os.cpu_count()``); else 0: pollers would take
    each other's cores, and a paced run has nothing to gain."""
    if fleet.clock != "lockstep" or fleet.speed > 0.0:
        return 0
    groups = process_groups(fleet)
    busy = 1 + len(groups) + leader_apart(groups)
    return AUTO_SPIN_WAIT_US if busy <= (cores or os.cpu_count() or 1) else 0


def idle_scenario(path: Path, n: int) -> Path:
    """Write a scenario for an idle fleet of ``n`` followers; return its path.

    The followers start on the ground in a line abreast 4 m apart, around home. The leader
    hovers 10 m above home. The graph is a shallow tree: the leader feeds followers 1 and 2,
    and follower k feeds follower k + 2 (theory 13.5: long chains amplify errors). There are no
    disturbances and no model uncertainty.
    """
    if not 1 <= n <= 64:
        raise ValueError(f"--vehicles {n}: 1..64 followers")
    links = min(n, 2)
    adjacency = [[1 if j == i - links else 0 for j in range(n)] for i in range(n)]
    leader = [1 if i < links else 0 for i in range(n)]
    slots = [[0.0, 4.0 * (i - (n - 1) / 2), 0.0] for i in range(n)]
    rows = ",\n             ".join(str(r) for r in adjacency)
    text = f"""# Generated by heli-fleet up --vehicles {n}: an idle fleet, commanded from a ground station.
[scenario]
name = "idle{n}"
description = "{n} followers on the ground, line abreast, leader hovering at 10 m"
duration_s = 3600.0
seed = 0

[graph]
adjacency = [{rows}]
leader = {leader}

[formation]
slots_ned_m = {slots}

[leader]
type = "hover"
position_ned_m = [0.0, 0.0, -10.0]

[initial]
type = "slots"
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def run_idle(fleet_path: Path, out: Path, duration_s: float | None, telemetry: str | None = None) -> dict:
    """Start the fleet on the ground, disarmed, and keep it up until SIGINT/SIGTERM or ``duration_s``
    of wall time; then stop every process and write the run record (``report.json`` with their
    exit statuses, ``report.html``, config copies, telemetry logs from the recorder at ``telemetry``)."""
    from gcs_tools.fleet.run_record import telemetry_table
    from gcs_tools.sim.html_report import write_html

    with FleetRun(fleet_path, out, telemetry) as run:
        fleet = run.fleet
        ended_by = "duration"
        try:
            world = run.launch(["--start", "ground", "--summary", str(run.summary_path)], [], up_timeout_s=120.0)
            print(f"fleet up: {fleet.n} followers on the ground, disarmed; GCS on "
                  f"{', '.join(fleet.gcs_endpoints)}; Ctrl-C to stop\n"
                  f"  command it with: heli-gcs --fleet {fleet_path} status (or arm --all, ...)", flush=True)
        except RuntimeError as exc:  # a process died (or never came up) before the fleet was ready
            world, ended_by = None, f"start-up failed: {exc}"
        while world is not None and run.stop.name is None:
            if duration_s is not None and time.monotonic() - run.start >= duration_s:
                break
            run.watch()
            if run.procs.failed():
                ended_by = "process failed: " + failed_processes(run.procs.failed())
                break
            time.sleep(0.2)
        if world is not None and run.stop.name is not None:
            ended_by = "stopped by signal"
        processes = run.finish()
        report = {"scenario": fleet.scenario.name, "mode": f"{fleet.clock} (idle)", "vehicles": fleet.n,
                  "wall_s": time.monotonic() - run.start, "ended_by": ended_by, "signal": run.stop.name,
                  "events": run.events, "processes": processes, "config": run.config,
                  "telemetry": telemetry_table(out, telemetry),
                  "metrics_skipped": "an idle fleet records no states (fly it from a ground station; see tlogs/)"}
        write_json_atomic(out / "report.json", report)
        write_html(report, out)
    return report
