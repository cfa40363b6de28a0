"""``heli-fleet up --mission FILE`` and ``heli-fleet demo``: a fleet flown through a mission script.

The launcher starts the fleet on the ground, disarmed, as :func:`gcs_tools.fleet.up.run_idle`
does (router, telemetry recorder, world, leader, one heli-fcs per follower, lockstep), with the
world recording the true states. It then becomes the ground station: a
:class:`gcs_tools.station.ground_station.GroundStation` on the fleet's GCS port flies the mission's
steps (:class:`gcs_tools.missions.script.MissionRunner`) over MAVLink, as ``heli-gcs`` would,
printing each step and a live line of the fleet. When the mission ends (done, failed, Ctrl-C or
a process that died) it stops the world first, then everything else, and writes the run record:

``report.json``, ``report.html``  what ended the run, every step with its answers, link-clock
                                  times and largest formation error, the metrics, the processes
``timeseries.npz``, ``*.png``     true states from the world; formation error from the telemetry
``tlogs/``, ``logs/``, ``config/`` telemetry per vehicle, every process's log, the fleet file,
                                  scenario and mission used
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from pathlib import Path

from gcs_tools.fleet.fleet_run import FleetRun
from gcs_tools.fleet.launcher import failed_processes
from gcs_tools.missions.deadline import LinkDeadline, raw_link_time_us
from gcs_tools.missions.script import Mission, MissionRunner
from gcs_tools.missions.world_gate import QUANTUM_S, MissionGate
from gcs_tools.station.ground_station import LEADER_SYSTEM_ID, FleetUnreachableError, GroundStation, parse_endpoint
from heliform.signing import load_signing_key

__all__ = ["RECORD_EVERY", "run_mission_fleet"]

RECORD_EVERY = 20
"""The world records every 20th plant step (50 Hz at the 1 kHz plant)."""


def run_mission_fleet(fleet_path: Path, out: Path, mission: Mission, telemetry: str | None,
                      say: Callable[[str], None] | None = None, live: bool | None = None) -> dict:
    """Start the fleet of ``fleet_path``, fly ``mission`` from a ground station, write the run record.

    Parameters
    ----------
    telemetry : str, optional
        ``udp:HOST:PORT`` of the telemetry recorder (one of the fleet's ``[gcs] endpoints``).
    say : callable, optional
        Receives the console lines (start-up progress, steps, answers, the end); default: printed
        and flushed at once (stdout is made line-buffered: a pipe reads each line as it happens).
    live : bool, optional
        Redraw one status line in place (default: when stdout is a terminal); otherwise a status
        line is printed every 5 wall seconds.

    Returns
    -------
    dict
        The report (also in ``out/report.json``); ``ended_by`` says what ended the run.
    """
    from gcs_tools.fleet.run_record import finish_mission_record

    if say is None:
        with contextlib.suppress(AttributeError, ValueError):  # a replaced sys.stdout may not reconfigure
            sys.stdout.reconfigure(line_buffering=True)
        say = _say
    live = sys.stdout.isatty() if live is None else live
    runner: MissionRunner | None = None
    ended_by = "mission complete"
    with FleetRun(fleet_path, out, telemetry, extra_config={"mission": mission.source}) as run:
        fleet, procs, stop = run.fleet, run.procs, run.stop
        lockstep = fleet.clock == "lockstep"
        world_args = ["--start", "ground", "--record", str(run.record_path), "--record-every", str(RECORD_EVERY),
                      "--summary", str(run.summary_path), *(["--gate"] if lockstep else [])]
        gs = None
        try:
            run.launch(world_args, [], up_timeout_s=120.0, say=say)
            host, port = parse_endpoint(fleet.gcs_endpoints[0].removeprefix("udp:"))
            key = load_signing_key(fleet.signing_key_path) if fleet.signing_key_path is not None else None
            gs = GroundStation(listen=(host, port), signing_key=key)
            say(f"fleet up: {fleet.n} followers on the ground; ground station on {host}:{port}")

            def should_stop() -> bool:
                run.watch()
                return stop.name is not None or bool(procs.failed())

            # a held world waits for this station; Ctrl-C or a dead process ends the wait at once
            gate = MissionGate(gs, should_stop=should_stop) if lockstep else None
            _wait_for_followers(gs, fleet.n, 30.0, lockstep, say, gate)
            printer = _StatusPrinter(live)

            runner = MissionRunner(gs, mission, lambda line: (printer.clear(), say(line)), printer,
                                   should_stop, lockstep=lockstep, gate=gate)
            ok = runner.run()
            printer.clear()
            if stop.name is not None:
                ended_by = f"interrupted by {stop.name}"
            elif procs.failed():
                ended_by = "process failed: " + failed_processes(procs.failed())
            elif not ok:
                failed = runner.results[-1]
                ended_by = f"mission failed at step {failed.index + 1} ({failed.label}): {failed.detail}"
        except FleetUnreachableError as exc:
            ended_by = f"fleet unreachable: {exc}"
        except RuntimeError as exc:  # a process died (or never came up) before the fleet was ready
            ended_by = f"start-up failed: {exc}"
        except OSError as exc:  # the GCS port taken (another ground station listening there)
            ended_by = f"ground station failed: {exc}"
        except Exception as exc:  # a defect of the launcher: still stop the fleet and write the report
            ended_by = f"launcher error: {exc!r}"
        finally:
            if gs is not None:
                gs.close()
        processes = run.finish()
    report = _mission_report(run, mission, runner, ended_by, processes)
    return finish_mission_record(out, fleet, report, run.record_path, telemetry,
                                 f"{mission.name} / {fleet.scenario.name} ({fleet.clock})")


def _mission_report(run: FleetRun, mission: Mission, runner: MissionRunner | None, ended_by: str,
                    processes: list[dict]) -> dict:
    """The report of a finished mission run (before :func:`gcs_tools.fleet.run_record.finish_mission_record`
    adds the telemetry, metrics and figures); ``runner`` None: the mission never started."""
    fleet, summary = run.fleet, run.summary()
    steps = [r.as_dict() for r in runner.results] if runner is not None else []
    return {
        "scenario": fleet.scenario.name,
        "mode": f"{fleet.clock} (mission)",
        "vehicles": fleet.n,
        "duration_s": summary.get("sim_time_s"),
        "wall_s": round(time.monotonic() - run.start, 3),
        "real_time_factor": summary.get("real_time_factor"),
        "ended_by": ended_by,
        "signal": run.stop.name,
        "mission": {"name": mission.name, "description": mission.description, "source": mission.source,
                    "ok": ended_by == "mission complete", "steps_total": len(mission.steps), "steps": steps},
        "events": run.events,
        "processes": processes,
        "config": run.config,
        "world": summary,
    }


def _wait_for_followers(gs: GroundStation, n: int, timeout_s: float, lockstep: bool,
                        say: Callable[[str], None] = print, gate: MissionGate | None = None) -> None:
    """Listen until the followers 1..n have all sent a heartbeat saying STANDBY (plant link up:
    before it, arming is refused).

    With a gated world (``gate``) the world holds at t = 0 until the followers and the leader
    have all been heard (wall time: their heartbeats), then runs :data:`QUANTUM_S` simulated
    seconds at a time until they are ready: the mission starts at a simulated time of its own,
    the same on every run.

    ``timeout_s`` counts on the fleet's link clock in lockstep (simulated seconds: a slow machine
    takes longer, never fails), with a stall guard of :data:`gcs_tools.missions.deadline.STALL_S`
    wall seconds without the clock advancing; in real time it is wall seconds.

    Raises
    ------
    FleetUnreachableError
        Naming those not ready by the deadline, or the stall.
    """
    from heliform.mavlink import heliform_dialect as dialect

    deadline = LinkDeadline(timeout_s, lockstep)

    def not_ready() -> list[int]:
        return [s for s in range(1, n + 1) if s not in gs.vehicles or gs.vehicles[s].heartbeat is None
                or gs.vehicles[s].heartbeat.system_status != dialect.MAV_STATE_STANDBY]

    def heard_all() -> bool:
        ids = [*range(1, n + 1), LEADER_SYSTEM_ID]
        return all(s in gs.vehicles and gs.vehicles[s].heartbeat is not None for s in ids)

    next_note = time.monotonic() + 5.0
    if gate is not None:
        gate.attach()
    while True:
        if gate is not None and heard_all():
            gate.advance(QUANTUM_S)
        else:
            with contextlib.suppress(FleetUnreachableError):  # nothing heard in this second: the deadline decides
                gs.discover(1.0, settle_s=0.0, expected=range(1, n + 1) if gate is not None else None)
        missing = not_ready()
        if not missing:
            return
        why = deadline.check(raw_link_time_us(gs.vehicles))
        if why is not None:
            raise FleetUnreachableError(f"followers not ready (heard, plant link up) {deadline.describe(why)}: "
                                        f"{missing}")
        if time.monotonic() >= next_note:
            next_note = time.monotonic() + 5.0
            say(f"  waiting for followers {missing} to be ready (plant link up) at "
                f"t={raw_link_time_us(gs.vehicles) / 1e6:.1f} s")


def _say(line: str) -> None:
    print(line, flush=True)


class _StatusPrinter:
    """The live line: redrawn in place on a terminal, else printed every 5 wall seconds."""

    def __init__(self, live: bool) -> None:
        self.live = live
        self.shown = False
        self.next_print = time.monotonic() + 5.0

    def __call__(self, line: str) -> None:
        if self.live:
            sys.stdout.write("\r\x1b[K" + line[:200])
            sys.stdout.flush()
            self.shown = True
        elif time.monotonic() >= self.next_print:
            self.next_print = time.monotonic() + 5.0
            print("  " + line, flush=True)

    def clear(self) -> None:
        if self.shown:
            sys.stdout.write("\r\x1b[K")
            sys.stdout.flush()
            self.shown = False
