"""Benchmark of real-time loop timing: one vehicle hovering on the wall clock, idle and loaded.

Usage::

    python bench/realtime.py --json [--hover 20] [--serial BAUD] [--rt-priority P] [--port-offset 800]

Starts the router, a real-time world, the virtual leader and one heli-fcs (over TCP, or over a
rate-limited pseudo-terminal pair at ``--serial BAUD``), arms and takes the vehicle off to
5 m through MAVLink, lets it hover for ``--hover`` s, stops everything and reads the
controller's ``loop timing`` line (fcs/loop_timing.py): per loop the wall period's jitter p50
and p99, the worst period, overruns, and the states skipped. It does this twice: with the
machine otherwise idle, and with a busy process pinned to the other core.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import re
import socket
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet_up import idle_scenario
from gcs_tools.launcher import FleetProcesses, write_fleet_file

ROOT = Path(__file__).resolve().parent.parent
TIMING = re.compile(r"loop timing: (\{.*\})")


def _spin(cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    while True:
        pass


def _command(sock: socket.socket, mav, address, command: int, *params: float) -> None:
    values = [*params, *([0.0] * (7 - len(params)))]
    sock.sendto(mavlink.MAVLink_command_long_message(1, 1, command, 0, *values).pack(mav), address)


def run_once(out: Path, offset: int, hover_s: float, serial_baud: int | None, rt_priority: int) -> dict:
    scenario = idle_scenario(out / "bench.toml", 1)
    fleet = write_fleet_file(out / "fleet.toml", str(scenario), name="bench", clock="realtime",
                             base_port=24000 + offset, zenoh_port=25000 + offset, gcs_port=26000 + offset,
                             api_base_port=27000 + offset, step_timeout_s=5.0, rt_priority=rt_priority)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 26000 + offset))
    gcs.settimeout(0.2)
    mav, parser = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None)
    relay = None
    world_extra: list[str] = []
    fcs_extra: list[str] = []
    if serial_baud:
        sys.path.insert(0, str(ROOT))
        from tests.pty_relay import PtyRelay

        relay = PtyRelay(serial_baud, rt_priority=rt_priority + 1 if rt_priority else 0)
        world_extra = ["--vehicle-link", f"1=serial:{relay.a}:{serial_baud}"]
        fcs_extra = ["--plant", f"serial:{relay.b}:{serial_baud}"]
    try:
        with FleetProcesses(out) as procs:
            router = procs.start("router", ["-m", "gcs_tools.router", "--listen", f"tcp/127.0.0.1:{25000 + offset}"])
            procs.wait_for_line(router, "ready", 30.0)
            procs.start("world", ["-m", "sitl.cli", "serve", "--config", str(fleet), "--start", "ground",
                                  *world_extra], stop_first=True)
            procs.start("leader", ["-m", "fcs.cli", "--config", str(fleet), "--leader"])
            fcs = procs.start("fcs1", ["-m", "fcs.cli", "--config", str(fleet), "--id", "1", *fcs_extra])
            address, airborne_at, deadline, sent = None, None, time.monotonic() + 120, set()
            while time.monotonic() < deadline:
                try:
                    data, source = gcs.recvfrom(65536)
                except TimeoutError:
                    continue
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() != "HEARTBEAT" or msg.get_srcSystem() != 1:
                        continue
                    address = source
                    if msg.system_status == mavlink.MAV_STATE_STANDBY and "arm" not in sent:
                        _command(gcs, mav, address, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                        sent.add("arm")
                    elif msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and "takeoff" not in sent:
                        _command(gcs, mav, address, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
                        sent.add("takeoff")
                    elif msg.custom_mode == 3 and airborne_at is None:  # HOLD: takeoff complete
                        airborne_at = time.monotonic()
                if airborne_at is not None and time.monotonic() - airborne_at >= hover_s:
                    break
            if airborne_at is None:
                raise RuntimeError(f"the vehicle did not take off; see {fcs.log_path}")
            procs.stop_all()
            match = TIMING.search(fcs.log_path.read_text())
            if match is None:
                raise RuntimeError(f"no loop timing in {fcs.log_path}")
            return json.loads(match.group(1))
    finally:
        gcs.close()
        if relay is not None:
            relay.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--hover", type=float, default=20.0, help="hover time, wall s")
    parser.add_argument("--serial", type=int, metavar="BAUD", help="over a rate-limited pty pair at this baud rate")
    parser.add_argument("--port-offset", type=int, default=800)
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of world and heli-fcs")
    args = parser.parse_args(argv)
    result = {"link": f"serial {args.serial} baud (pty relay)" if args.serial else "tcp", "cpus": os.cpu_count(),
              "rt_priority": args.rt_priority}
    for k, condition in enumerate(("idle", "other_core_loaded")):
        spinner = None
        if condition == "other_core_loaded":
            spinner = multiprocessing.Process(target=_spin, args=(max(os.sched_getaffinity(0)),), daemon=True)
            spinner.start()
        try:
            with tempfile.TemporaryDirectory() as tmp:
                result[condition] = run_once(Path(tmp), args.port_offset + 7 * k, args.hover, args.serial,
                                             args.rt_priority)
        finally:
            if spinner is not None:
                spinner.terminate()
                spinner.join()
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for condition in ("idle", "other_core_loaded"):
            for loop in result[condition]["loops"].values():
                print(f"{condition:>18} {loop['loop']:>5}: jitter p50 {loop['jitter_p50_us']:.0f} us, "
                      f"p99 {loop['jitter_p99_us']:.0f} us, worst period {loop['period_max_us']:.0f} us, "
                      f"overruns {loop['overruns']} of {loop['runs']}")
            print(f"{condition:>18} skipped states: {result[condition]['skipped_states']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
