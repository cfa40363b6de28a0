"""The lifecycle of one fleet run on this machine, shared by every launcher that runs a fleet.

:class:`FleetRun` (a context manager) is what ``heli-fleet up`` (:func:`gcs_tools.fleet.up.run_fleet`,
:func:`gcs_tools.fleet.up.run_idle`) and a mission run (:func:`gcs_tools.missions.flight.run_mission_fleet`)
have in common: SIGINT and SIGTERM only noted (:class:`StopSignals`), the configuration copied into the
run record, the telemetry recorder and the fleet's processes started (:mod:`gcs_tools.fleet.launcher`),
every process that ends on its own made an event, and at the end the world stopped first (it writes its
record and summary before its clients go), then everything else, with every process's exit status.
What the run does in between, and its report, are the caller's.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import time
from collections.abc import Callable
from pathlib import Path

from gcs_tools.fleet.launcher import FleetProcesses, ProcessRecord, start_fleet
from gcs_tools.fleet.run_record import copy_config, start_recorder
from heliform.fleet import load_fleet

__all__ = ["FleetRun", "StopSignals", "watch_processes"]


class StopSignals:
    """While active, SIGINT and SIGTERM only set :attr:`name` (the first signal's name), so the
    launcher can stop its processes in order and still write its report."""

    def __init__(self) -> None:
        self.name: str | None = None
        self._previous: dict = {}

    def _handler(self, signum: int, _frame: object) -> None:
        self.name = self.name or signal.Signals(signum).name

    def __enter__(self) -> StopSignals:
        self._previous = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def _say(line: str) -> None:
    print(line, flush=True)


def watch_processes(procs: FleetProcesses, start: float, seen: set[str], events: list[dict]) -> None:
    """Add an event for every process that has ended on its own since the last call (``start``:
    the run's ``time.monotonic()`` start, s; ``seen``: the names already reported)."""
    from gcs_tools.sim.html_report import describe_exit

    for record in procs.records:
        code = record.process.poll()
        if code is not None and record.name not in seen and not record.stopped_by_launcher:
            seen.add(record.name)
            events.append({"wall_s": round(time.monotonic() - start, 3),
                           "what": f"{record.name} ended: {describe_exit(code, False)}"})


class FleetRun:
    """One fleet run: its signals, configuration copies, processes and events (a context manager).

    Parameters
    ----------
    fleet_path : Path
        The fleet file (loaded here: a ConfigError is raised before anything starts).
    out : Path
        The run record's folder (created on entry).
    telemetry : str, optional
        ``udp:HOST:PORT`` of the telemetry recorder (one of the fleet's ``[gcs] endpoints``);
        None starts no recorder.
    extra_config : dict, optional
        More files for ``out/config``: ``{key: source}`` copies ``source`` to ``config/<key>.toml``
        and adds ``key`` to :attr:`config`.

    Attributes
    ----------
    start : float
        ``time.monotonic()`` when the run began, s (the events' ``wall_s`` count from it).
    stop : StopSignals
        The first SIGINT/SIGTERM received (``stop.name``), if any.
    config : dict
        The report's ``config`` entry (paths relative to ``out``).
    world : ProcessRecord or None
        The world, once :meth:`launch` has returned.
    events : list of dict
        Every process that ended on its own (:meth:`watch`).
    world_code : int or None
        The world's exit status when :meth:`finish` began (None: still running, or never launched).

    On entry SIGINT and SIGTERM are caught and the configuration is copied; on exit every process
    still running is stopped (the world first) and the signal handlers are restored.
    """

    def __init__(self, fleet_path: Path, out: Path, telemetry: str | None,
                 extra_config: dict[str, str] | None = None) -> None:
        self.fleet = load_fleet(fleet_path)
        self.fleet_path, self.out, self.telemetry = fleet_path, out, telemetry
        self.record_path, self.summary_path = out / "world_record.npz", out / "world_summary.json"
        self.start = time.monotonic()
        self.stop = StopSignals()
        self.procs = FleetProcesses(out)
        self.config: dict = {}
        self.world: ProcessRecord | None = None
        self.world_code: int | None = None
        self.events: list[dict] = []
        self._extra = dict(extra_config or {})
        self._seen: set[str] = set()
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> FleetRun:
        self.out.mkdir(parents=True, exist_ok=True)
        with contextlib.ExitStack() as stack:  # a failed copy restores the signal handlers
            stack.enter_context(self.stop)
            self.config = copy_config(self.fleet, self.fleet_path, self.out)
            for key, source in self._extra.items():
                shutil.copyfile(source, self.out / "config" / f"{key}.toml")
                self.config[key] = f"config/{key}.toml"
            stack.enter_context(self.procs)
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()  # the processes (stop_all), then the signal handlers

    def launch(self, world_args: list[str], fcs_args: list[str], up_timeout_s: float | None = None,
               say: Callable[[str], None] | None = None, warm_up: bool = True) -> ProcessRecord:
        """Compile the kernels (:func:`gcs_tools.fleet.warmup.warm_up_kernels`, unless ``warm_up``
        is False: loading them from the cache takes about a second), start the telemetry recorder
        (and wait until it listens), then the fleet (:func:`gcs_tools.fleet.launcher.start_fleet`);
        with ``up_timeout_s``, wait for the world to say "participants up", echoing its "waiting
        for ..." lines to ``say``: the wait fails only when the world exits or says nothing new for
        ``up_timeout_s`` wall seconds (a stall). Return the world's record.

        Raises
        ------
        RuntimeError
            A process died (or never said it was ready) before the fleet was up; the message has
            the last error line of its log.
        """
        say = say or _say
        if warm_up:
            from gcs_tools.fleet.warmup import warm_up_kernels

            warm_up_kernels(say, force=False)
        start_recorder(self.procs, self.fleet_path, self.out, self.telemetry)
        fleet = self.fleet
        say(f"starting the fleet: world, leader {fleet.leader_system_id}, {fleet.n} followers "
            f"({fleet.clock}); logs in {self.out / 'logs'}")
        world = start_fleet(self.procs, fleet, self.fleet_path, world_args, fcs_args)
        if up_timeout_s is not None:
            def progress(line: str) -> None:
                if "waiting for" in line:
                    say("  world: " + line.removeprefix("heli-sitl: "))

            self.procs.wait_for_line(world, "participants up", up_timeout_s, on_line=progress)
        self.world = world
        return world

    def watch(self) -> None:
        """Add an event to :attr:`events` for every process that has ended on its own since the last call."""
        watch_processes(self.procs, self.start, self._seen, self.events)

    def finish(self) -> list[dict]:
        """Note the last events and the world's exit status, stop the world first (it writes its
        record and summary before its clients go), then everything else; return every process's
        status (the report's ``processes``)."""
        self.watch()
        self.world_code = self.world.process.poll() if self.world is not None else None
        world = next((r for r in self.procs.records if r.name == "world"), None)
        if world is not None:
            self.procs.stop(world)
        self.procs.stop_all()
        return [r.status() for r in self.procs.records]

    def summary(self) -> dict:
        """The world's summary (``world_summary.json``), or ``{}`` when it wrote none."""
        return json.loads(self.summary_path.read_text()) if self.summary_path.exists() else {}
