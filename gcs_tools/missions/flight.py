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

import sys
import time
from collections.abc import Callable
from pathlib import Path

from gcs_tools.fleet.fleet_run import FleetRun
from gcs_tools.missions.script import Mission, MissionRunner
from gcs_tools.station.ground_station import FleetUnreachableError, GroundStation, parse_endpoint
from heliform.signing import load_signing_key

__all__ = ["RECORD_EVERY", "run_mission_fleet"]

RECORD_EVERY = 20
"""The world records every 20th plant step (50 Hz at the 1 kHz plant)."""


def run_mission_fleet(fleet_path: Path, out: Path, mission: Mission, telemetry: str | None,
                      say: Callable[[str], None] = print, live: bool | None = None) -> dict:
    """Start the fleet of ``fleet_path``, fly ``mission`` from a ground station, write the run record.

    Parameters
    ----------
    telemetry : str, optional
        ``udp:HOST:PORT`` of the telemetry recorder (one of the fleet's ``[gcs] endpoints``).
    say : callable
        Receives the console lines (steps, answers, the end).
    live : bool, optional
        Redraw one status line in place (default: when stdout is a terminal); otherwise a status
        line is printed every 5 wall seconds.

    Returns
    -------
    dict
        The report (also in ``out/report.json``); ``ended_by`` says what ended the run.
    """
    from gcs_tools.fleet.run_record import finish_mission_record

    live = sys.stdout.isatty() if live is None else live
    runner: MissionRunner | None = None
    ended_by = "mission complete"
    with FleetRun(fleet_path, out, telemetry, extra_config={"mission": mission.source}) as run:
        fleet, procs, stop = run.fleet, run.procs, run.stop
        world_args = ["--start", "ground", "--record", str(run.record_path), "--record-every", str(RECORD_EVERY),
                      "--summary", str(run.summary_path)]
        gs = None
        try:
            run.launch(world_args, [], up_timeout_s=120.0)
            host, port = parse_endpoint(fleet.gcs_endpoints[0].removeprefix("udp:"))
            key = load_signing_key(fleet.signing_key_path) if fleet.signing_key_path is not None else None
            gs = GroundStation(listen=(host, port), signing_key=key)
            say(f"fleet up: {fleet.n} followers on the ground; ground station on {host}:{port}")
            _wait_for_followers(gs, fleet.n, 30.0)
            printer = _StatusPrinter(live)

            def should_stop() -> bool:
                run.watch()
                return stop.name is not None or bool(procs.failed())

            runner = MissionRunner(gs, mission, lambda line: (printer.clear(), say(line)), printer,
                                   should_stop)
            ok = runner.run()
            printer.clear()
            if stop.name is not None:
                ended_by = f"interrupted by {stop.name}"
            elif procs.failed():
                ended_by = "process failed: " + ", ".join(r.name for r in procs.failed())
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


def _wait_for_followers(gs: GroundStation, n: int, timeout_s: float) -> None:
    """Listen until the followers 1..n have all sent a heartbeat saying STANDBY (plant link up:
    before it, arming is refused).

    Raises
    ------
    FleetUnreachableError
        Naming those not ready within ``timeout_s`` wall seconds.
    """
    from heliform.mavlink import heliform_dialect as dialect

    end = time.monotonic() + timeout_s
    gs.discover(min(10.0, timeout_s))

    def not_ready() -> list[int]:
        return [s for s in range(1, n + 1) if s not in gs.vehicles or gs.vehicles[s].heartbeat is None
                or gs.vehicles[s].heartbeat.system_status != dialect.MAV_STATE_STANDBY]

    while missing := not_ready():
        if time.monotonic() > end:
            raise FleetUnreachableError(f"followers not ready (heard, plant link up) within {timeout_s:g} s: "
                                        f"{missing}")
        gs.discover(1.0, settle_s=0.0)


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
