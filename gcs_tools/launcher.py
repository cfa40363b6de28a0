"""The fleet launcher: router, world, leader and one heli-fcs per follower, as real processes.

:class:`FleetProcesses` owns every process it starts. If one fails to start, all of them are
stopped and the error is raised again. On any exit they are stopped (SIGTERM, then SIGKILL
after a grace period): those started with ``stop_first`` (the world: it ends the lockstep, so
no controller leaving afterwards counts as a vehicle that stopped answering), then the others
in reverse order. Each process's output goes to
``<out>/logs/<name>.log``, and its exit status goes into the report.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

__all__ = ["FleetProcesses", "ProcessRecord", "write_fleet_file"]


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

    def status(self) -> dict:
        code = self.process.poll()
        return {
            "name": self.name,
            "pid": self.process.pid,
            "exit_code": code,
            "stopped_by_launcher": self.stopped_by_launcher,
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

    def start(self, name: str, args: list[str], env: dict | None = None, stop_first: bool = False) -> ProcessRecord:
        """Start ``args`` (a module run with this interpreter when it begins with ``-m``).

        ``stop_first``: :meth:`stop_all` stops this process before the others.
        """
        log_path = self.out_dir / "logs" / f"{name}.log"
        log = open(log_path, "wb")  # noqa: SIM115 - closed in stop_all
        full_env = dict(os.environ)
        full_env.update(env or {})
        full_env.setdefault("PYTHONUNBUFFERED", "1")
        command = [sys.executable, *args] if args[0] == "-m" else args
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=full_env,
                                   start_new_session=True)
        record = ProcessRecord(name, command, process, log_path, log, stop_first=stop_first)
        self.records.append(record)
        return record

    def wait_for_line(self, record: ProcessRecord, text: str, timeout_s: float) -> None:
        """Block until ``text`` appears in the process's log; raise if it exits or time runs out."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if text in record.log_path.read_text(errors="replace"):
                return
            if record.process.poll() is not None:
                raise RuntimeError(f"{record.name} exited ({record.process.returncode}) before saying {text!r}; "
                                   f"see {record.log_path}")
            time.sleep(0.05)
        raise RuntimeError(f"{record.name} did not say {text!r} within {timeout_s} s; see {record.log_path}")

    def failed(self) -> list[ProcessRecord]:
        """Processes that have exited with a non-zero status on their own."""
        return [r for r in self.records if r.process.poll() not in (None, 0) and not r.stopped_by_launcher]

    def stop(self, record: ProcessRecord, grace_s: float = 5.0) -> None:
        if record.process.poll() is None:
            record.stopped_by_launcher = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(record.process.pid, signal.SIGTERM)
            try:
                record.process.wait(grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(record.process.pid, signal.SIGKILL)
                record.process.wait(5.0)
        record.log.flush()
        record.log.close()

    def stop_all(self) -> None:
        order = [r for r in self.records if r.stop_first] + [r for r in reversed(self.records) if not r.stop_first]
        for record in order:
            if not record.log.closed:
                self.stop(record)


def write_fleet_file(path: Path, scenario: str, name: str = "demo", clock: str = "lockstep", speed: float = 0.0,
                     base_port: int = 4560, zenoh_port: int = 7447, gcs_port: int = 14550, api_base_port: int = 14540,
                     on_timeout: str = "fail", step_timeout_s: float = 2.0, seed: int | None = None,
                     rt_priority: int = 0) -> Path:
    """Write a fleet file for one machine (loopback everywhere); return its path."""
    seed_line = f"seed = {seed}\n" if seed is not None else ""
    text = f"""# Generated by heli-fleet: one machine, loopback.
[fleet]
name = "{name}"
scenario = "{scenario}"
clock = "{clock}"
speed = {float(speed)}
rt_priority = {int(rt_priority)}
{seed_line}
[world]
host = "127.0.0.1"
base_port = {base_port}
step_timeout_s = {float(step_timeout_s)}
on_timeout = "{on_timeout}"

[zenoh]
connect = ["tcp/127.0.0.1:{zenoh_port}"]
router_listen = ["tcp/127.0.0.1:{zenoh_port}"]

[gcs]
endpoints = ["udp:127.0.0.1:{gcs_port}"]
api_base_port = {api_base_port}

[storage]
params_dir = "params"
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
