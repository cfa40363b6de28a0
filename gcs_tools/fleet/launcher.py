"""The fleet launcher: router, world, leader and one heli-fcs per follower, as real processes.

:class:`FleetProcesses` owns every process it starts. If one fails to start, all of them are
stopped and the error is raised again. On any exit they are stopped (SIGTERM, then SIGKILL
after a grace period): those started with ``stop_first`` (the world: it ends the lockstep, so
no controller leaving afterwards counts as a vehicle that stopped answering), one at a time;
then every process not marked ``stop_last`` at once (the leader and the heli-fcs processes: each
closes its own links, and waiting for one before signalling the next only adds their exit
times); then the ``stop_last`` ones (the router and the telemetry recorder, which the others
talk through while they close) in reverse order. Each process's output goes to
``<out>/logs/<name>.log``, and its exit status goes into the report. :func:`start_fleet` starts
a fleet's processes in order (the router first, once it listens; the heli-fcs processes as
:func:`process_groups` packs the followers).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from heliform.fleet import Fleet

__all__ = ["LOOPBACK", "FleetProcesses", "ProcessRecord", "Wiring", "failed_processes", "last_error_line",
           "leader_apart", "process_groups", "start_fleet", "write_fleet_file"]


@dataclass
class ProcessRecord:
    """One started process."""

    name: str
    args: list[str]
    process: subprocess.Popen
    log_path: Path
    log: IO[bytes]
    stopped_by_launcher: bool = False
    stop_first: bool = False
    stop_last: bool = False
    cpu_s: float | None = None  # user + system CPU of all its threads when the launcher stopped it

    def status(self) -> dict:
        code = self.process.poll()
        return {
            "name": self.name,
            "pid": self.process.pid,
            "exit_code": code,
            "stopped_by_launcher": self.stopped_by_launcher,
            "cpu_s": self.cpu_s,
            "log": str(self.log_path),
        }


@dataclass
class FleetProcesses:
    """Start, watch and stop the processes of one fleet run (a context manager)."""

    out_dir: Path
    records: list[ProcessRecord] = field(default_factory=list)

    def __enter__(self) -> FleetProcesses:
        (self.out_dir / "logs").mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()

    def start(self, name: str, args: list[str], env: dict | None = None, stop_first: bool = False,
              stop_last: bool = False) -> ProcessRecord:
        """Start ``args`` (a module run with this interpreter when it begins with ``-m``).

        ``stop_first``: :meth:`stop_all` stops this process before the others; ``stop_last``:
        after them.
        """
        log_path = self.out_dir / "logs" / f"{name}.log"
        log = open(log_path, "wb")  # noqa: SIM115 - closed in stop_all
        full_env = dict(os.environ)
        full_env.update(env or {})
        full_env.setdefault("PYTHONUNBUFFERED", "1")
        command = [sys.executable, *args] if args[0] == "-m" else args
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=full_env,
                                   start_new_session=True, preexec_fn=_die_with_parent)
        record = ProcessRecord(name, command, process, log_path, log, stop_first=stop_first, stop_last=stop_last)
        self.records.append(record)
        return record

    def wait_for_line(self, record: ProcessRecord, text: str, timeout_s: float,
                      on_line: Callable[[str], None] | None = None) -> None:
        """Block until ``text`` appears in the process's log; raise if it exits or time runs out.

        Without ``on_line`` the limit is ``timeout_s`` wall seconds from now; with it, every new
        log line is passed to ``on_line`` (a progress display) and the limit is ``timeout_s`` wall
        seconds **without a new line** (a stall: a process still saying what it waits for is not
        stalled). The error of a process that exited names its log's last error line.
        """
        last_output = time.monotonic()
        seen = 0
        while time.monotonic() - last_output < timeout_s:
            log = record.log_path.read_text(errors="replace")
            end = log.rfind("\n") + 1  # only whole lines
            if on_line is not None and end > seen:
                for line in log[seen:end].splitlines():
                    on_line(line)
                seen, last_output = end, time.monotonic()
            if text in log:
                return
            if record.process.poll() is not None:
                cause = last_error_line(record.log_path)
                raise RuntimeError(f"{record.name} exited ({record.process.returncode}) before saying {text!r}"
                                   + (f": {cause}" if cause else "") + f"; see {record.log_path}")
            time.sleep(0.05)
        what = "no new output for" if on_line is not None else "did not say it within"
        raise RuntimeError(f"{record.name} stalled: {what} {timeout_s:g} wall s while waiting for {text!r}"
                           + (f" (last line: {last_error_line(record.log_path, any_line=True)})" if on_line else "")
                           + f"; see {record.log_path}")

    def failed(self) -> list[ProcessRecord]:
        """Processes that have exited with a non-zero status on their own."""
        return [r for r in self.records if r.process.poll() not in (None, 0) and not r.stopped_by_launcher]

    def stop(self, record: ProcessRecord, grace_s: float = 5.0) -> None:
        """SIGTERM the process's group, SIGKILL it after ``grace_s`` wall s, close its log."""
        self._signal(record)
        self._reap(record, time.monotonic() + grace_s)

    def _signal(self, record: ProcessRecord) -> None:
        if record.process.poll() is None:
            record.cpu_s = process_cpu_s(record.process.pid)
            record.stopped_by_launcher = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(record.process.pid, signal.SIGTERM)

    def _reap(self, record: ProcessRecord, deadline: float) -> None:
        if record.process.poll() is None:
            try:
                record.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(record.process.pid, signal.SIGKILL)
                record.process.wait(5.0)
        record.log.flush()
        record.log.close()

    def stop_all(self, grace_s: float = 5.0) -> None:
        """Stop every process still running, in the order of the module's docstring."""
        live = [r for r in self.records if not r.log.closed]
        for record in (r for r in live if r.stop_first):
            self.stop(record, grace_s)
        middle = [r for r in reversed(live) if not r.stop_first and not r.stop_last]
        for record in middle:
            self._signal(record)
        deadline = time.monotonic() + grace_s  # one grace period for all of them, as each had its own
        for record in middle:
            self._reap(record, deadline)
        for record in (r for r in reversed(live) if r.stop_last and not r.stop_first):
            self.stop(record, grace_s)


_ERROR_WORDS = ("error", "fail", "did not", "not connect", "stalled", "exception", "refused", "cannot", "no progress")


def last_error_line(path: Path, any_line: bool = False) -> str:
    """The last line of a log that reads as an error (a traceback's last line, "... did not connect
    ...", "... failed ..."); with ``any_line``, or when none does, the last non-empty line ("" if none)."""
    try:
        lines = [line.strip() for line in path.read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return ""
    if not any_line:
        for line in reversed(lines):
            if any(word in line.lower() for word in _ERROR_WORDS):
                return line[:300]
    return lines[-1][:300] if lines else ""


def failed_processes(records: list[ProcessRecord]) -> str:
    """``world (exit 1: vehicles 1, 3 did not connect ...)``: each failed process with its exit status
    and its log's last error line (:func:`gcs_tools.fleet.launcher.last_error_line`), the first cause."""
    parts = []
    for r in records:
        cause = last_error_line(r.log_path)
        parts.append(f"{r.name} (exit {r.process.returncode}" + (f": {cause})" if cause else ")"))
    return ", ".join(parts)


def start_fleet(procs: FleetProcesses, fleet: Fleet, fleet_path: Path, world_args: list[str],
                fcs_args: list[str]) -> ProcessRecord:
    """Start the router (and wait until it listens), the world, the leader and every follower's
    heli-fcs; return the world's record. ``world_args`` and ``fcs_args`` are appended to their
    command lines."""
    if fleet.zenoh_security is not None:  # every process runs here: all their files must be
        fleet.zenoh_security.check_files(fleet.system_ids, fleet.leader_system_id)
    # --fleet when it has [zenoh.security] (the router needs it all), else just the endpoints
    where = ["--fleet", str(fleet_path)] if fleet.zenoh_security is not None else \
        [arg for endpoint in fleet.zenoh_router_listen for arg in ("--listen", endpoint)] + \
        [arg for endpoint in fleet.zenoh_router_connect for arg in ("--connect", endpoint)]
    router = procs.start("router", ["-m", "gcs_tools.fleet.router", *where], stop_last=True)
    procs.wait_for_line(router, "ready: zenoh router", 30.0)  # not "ready" ("already in use")
    world = procs.start("world", ["-m", "sitl.cli", "serve", "--config", str(fleet_path), *world_args],
                        stop_first=True)
    groups = process_groups(fleet)
    apart = leader_apart(groups)
    if apart:
        procs.start("leader", ["-m", "fcs.cli", "--config", str(fleet_path), "--leader"])
    for k, ids in enumerate(groups):
        leader = ["--leader"] if k == 0 and not apart else []
        name = f"fcs{ids[0]}" if len(ids) == 1 else f"{'leader+' if leader else ''}fcs{ids[0]}-{ids[-1]}"
        procs.start(name, ["-m", "fcs.cli", "--config", str(fleet_path), "--id", ",".join(map(str, ids)), *leader,
                           "--audit-dir", str(procs.out_dir / "audit"), *fcs_args])
    return world


def process_groups(fleet: Fleet) -> list[list[int]]:
    """The followers' system ids as the launcher puts them into heli-fcs processes:
    ``[fleet] vehicles_per_process`` consecutive ids each (the last process may have fewer).
    With more than one per process, the first process also runs the leader (whose state
    every follower waits for at each outer tick: there it is published before they wait)."""
    ids, k = list(fleet.system_ids), fleet.vehicles_per_process
    return [ids[i:i + k] for i in range(0, len(ids), k)]


def leader_apart(groups: list[list[int]]) -> bool:
    """Whether the launcher gives the leader a heli-fcs of its own: when the first of
    :func:`process_groups` hosts a single follower (else the leader joins that process)."""
    return len(groups[0]) == 1


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds a live process (all its threads) has used so far; None if unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime (fields 14, 15)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the launcher dies, even by SIGKILL (Linux).

    Every child runs in its own session (a Ctrl-C of the terminal reaches the launcher only,
    which stops them in order), so nothing else would end them if the launcher were killed.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


@dataclass(frozen=True)
class Wiring:
    """Where the processes of a fleet find each other: host names or addresses, not ports.

    The defaults put everything on loopback (one machine). A container deployment
    (:mod:`gcs_tools.fleet.compose`) names the services instead and binds every interface.

    Attributes
    ----------
    world_host : str
        Where the flight controllers reach the world.
    world_listen_host : str
        Address the world binds.
    router_host : str
        Where every process reaches the Zenoh router.
    router_listen_host : str
        Address the router binds.
    gcs_host : str
        Where every node sends its MAVLink stream (the ground station).
    gcs_bind_host : str
        Address each node binds its MAVLink socket to (it answers commands there).
    """

    world_host: str = "127.0.0.1"
    world_listen_host: str = "127.0.0.1"
    router_host: str = "127.0.0.1"
    router_listen_host: str = "127.0.0.1"
    gcs_host: str = "127.0.0.1"
    gcs_bind_host: str = "127.0.0.1"


LOOPBACK = Wiring()


def write_fleet_file(path: Path, scenario: str, name: str = "demo", clock: str = "lockstep", speed: float = 0.0,
                     base_port: int = 4560, zenoh_port: int = 7447, gcs_port: int = 14550, api_base_port: int = 14540,
                     on_timeout: str = "fail", step_timeout_s: float = 2.0, seed: int | None = None,
                     rt_priority: int = 0, wiring: Wiring = LOOPBACK, extra_gcs_endpoints: tuple[str, ...] = (),
                     params_dir: str = "params", vehicles_per_process: int = 1, spin_wait_us: int = 0,
                     world_split: dict | None = None,
                     header: str = "Generated by heli-fleet: one machine, loopback.") -> Path:
    """Write a fleet file (:mod:`heliform.fleet`); return its path.

    Parameters
    ----------
    path : Path
        File to write (its folder is created).
    scenario : str
        Shipped scenario name, or a scenario file (absolute, or relative to ``path``'s folder).
    rt_priority : int
        ``[fleet] rt_priority`` (0: none).
    wiring : Wiring
        Host names and bind addresses; loopback by default.
    extra_gcs_endpoints : tuple of str
        ``udp:HOST:PORT`` endpoints every node streams to besides the ground station's
        (the launcher's telemetry recorder).
    params_dir : str
        Where the vehicles persist their parameters (relative to ``path``'s folder, or absolute).
    vehicles_per_process : int
        ``[fleet] vehicles_per_process``: followers per heli-fcs process (:mod:`fcs.host`).
    spin_wait_us : int
        ``[fleet] spin_wait_us``: lockstep busy polling (:mod:`heliform.busy_poll`; 0: none).
    world_split : dict, optional
        One world of several (docs/world.md, "Several worlds"): ``[world]`` keys ``vehicles``
        (list of int), ``leader`` (bool), ``name`` (str), ``peers`` (list of str),
        ``lookahead_ticks`` (int).
    header : str
        The comment on the first line.
    """
    def q(text: str) -> str:  # a TOML basic string (JSON's escapes are TOML's)
        return json.dumps(text)

    endpoints = ", ".join(q(e) for e in (f"udp:{wiring.gcs_host}:{gcs_port}", *extra_gcs_endpoints))
    seed_line = f"seed = {seed}\n" if seed is not None else ""
    packing_line = f"vehicles_per_process = {int(vehicles_per_process)}\n" if vehicles_per_process != 1 else ""
    packing_line += f"spin_wait_us = {int(spin_wait_us)}\n" if spin_wait_us else ""
    split_lines = "".join(f"{key} = {json.dumps(value)}\n" for key, value in (world_split or {}).items())
    text = f"""# {header}
[fleet]
name = {q(name)}
scenario = {q(scenario)}
clock = {q(clock)}
speed = {float(speed)}
rt_priority = {int(rt_priority)}
{packing_line}{seed_line}
[world]
host = {q(wiring.world_host)}
listen_host = {q(wiring.world_listen_host)}
base_port = {base_port}
step_timeout_s = {float(step_timeout_s)}
on_timeout = {q(on_timeout)}
{split_lines}
[zenoh]
connect = [{q(f"tcp/{wiring.router_host}:{zenoh_port}")}]
router_listen = [{q(f"tcp/{wiring.router_listen_host}:{zenoh_port}")}]

[gcs]
endpoints = [{endpoints}]
api_base_port = {api_base_port}
bind_host = {q(wiring.gcs_bind_host)}

[storage]
params_dir = {q(params_dir)}
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
