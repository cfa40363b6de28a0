"""Benchmark of real-time loop timing: vehicles hovering on the wall clock, idle and loaded.

Usage::

    python bench/realtime.py --json [--hover 20] [--vehicles N] [--serial BAUD] [--rt-priority P]
                             [--port-offset 800] [--idle-only]

Starts the router, a real-time world, the virtual leader and N heli-fcs (over TCP, or for one
vehicle over a rate-limited pseudo-terminal pair at ``--serial BAUD``), arms and takes every
vehicle off to 5 m through MAVLink, lets them hover for ``--hover`` s, stops everything and
reads each controller's ``loop timing`` line (fcs/loop_timing.py): per loop the wall period's
jitter p50 and p99, the worst period, overruns (a state whose work took over 1 ms), and the
states skipped; ``all`` sums them over the vehicles. It does this twice: with the machine
otherwise idle, and with a busy process pinned to the other core.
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

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario
from heliform.protocol import Mode
from heliform.px4_mode import custom_mode

ROOT = Path(__file__).resolve().parents[2]
TIMING = re.compile(r"sys (\d+): loop timing: (\{.*\})")


class RefusedError(RuntimeError):
    """Vehicles refused a command (arming, when the machine cannot carry the fleet in real time)."""

    def __init__(self, reasons: dict[int, str]) -> None:
        super().__init__("; ".join(f"vehicle {s}: {r}" for s, r in sorted(reasons.items())))
        self.reasons = reasons


def _spin(cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    while True:
        pass


def _command(sock: socket.socket, mav, address, target: int, command: int, *params: float) -> None:
    values = [*params, *([0.0] * (7 - len(params)))]
    sock.sendto(mavlink.MAVLink_command_long_message(target, 1, command, 0, *values).pack(mav), address)


def run_once(out: Path, offset: int, hover_s: float, serial_baud: int | None, rt_priority: int,
             vehicles: int = 1) -> dict:
    """Fly ``vehicles`` followers up to 5 m in real time, hover, stop; their loop timing, by system id."""
    from gcs_tools.fleet.up import start_fleet
    from heliform.fleet import load_fleet

    scenario = idle_scenario(out / "bench.toml", vehicles)
    fleet_path = write_fleet_file(out / "fleet.toml", str(scenario), name="bench", clock="realtime",
                                  base_port=24000 + offset, zenoh_port=25000 + offset, gcs_port=26000 + offset,
                                  api_base_port=27000 + offset, step_timeout_s=5.0, rt_priority=rt_priority)
    fleet = load_fleet(fleet_path)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 26000 + offset))
    gcs.settimeout(0.2)
    mav, parser = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None)
    relay = None
    world_extra: list[str] = []
    fcs_extra: list[str] = []
    if serial_baud:
        if vehicles != 1:
            raise ValueError("--serial: one vehicle")
        sys.path.insert(0, str(ROOT))
        from tests.support.pty_relay import PtyRelay

        relay = PtyRelay(serial_baud, rt_priority=rt_priority + 1 if rt_priority else 0)
        world_extra = ["--vehicle-link", f"1=serial:{relay.a}:{serial_baud}"]
        fcs_extra = ["--plant", f"serial:{relay.b}:{serial_baud}"]
    try:
        with FleetProcesses(out) as procs:
            start_fleet(procs, fleet, fleet_path, ["--start", "ground", *world_extra], fcs_extra)
            airborne: dict[int, float] = {}
            sent: dict[int, set] = {i: set() for i in fleet.system_ids}
            texts: dict[int, str] = {}
            refused: dict[int, str] = {}
            deadline = time.monotonic() + 120 + 10 * vehicles
            while time.monotonic() < deadline:
                try:
                    data, address = gcs.recvfrom(65536)
                except TimeoutError:
                    continue
                for msg in parser.parse_buffer(data) or []:
                    sysid = msg.get_srcSystem()
                    if msg.get_type() == "STATUSTEXT":
                        texts[sysid] = msg.text
                    elif msg.get_type() == "COMMAND_ACK" and msg.result != mavlink.MAV_RESULT_ACCEPTED:
                        refused[sysid] = texts.get(sysid, f"result {msg.result}")  # the reason precedes the ACK
                    if msg.get_type() != "HEARTBEAT" or sysid not in sent:
                        continue
                    if msg.system_status == mavlink.MAV_STATE_STANDBY and "arm" not in sent[sysid]:
                        _command(gcs, mav, address, sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                        sent[sysid].add("arm")
                    elif msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and "takeoff" not in sent[sysid]:
                        _command(gcs, mav, address, sysid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
                        sent[sysid].add("takeoff")
                    elif msg.custom_mode == custom_mode(Mode.HOLD) and sysid not in airborne:  # takeoff done
                        airborne[sysid] = time.monotonic()
                if len(airborne) == vehicles and time.monotonic() - max(airborne.values()) >= hover_s:
                    break
                if len(refused) + len(airborne) == vehicles and refused:
                    break
            if refused:
                raise RefusedError(refused)
            if len(airborne) < vehicles:
                missing = sorted(set(fleet.system_ids) - set(airborne))
                raise RuntimeError(f"vehicle(s) {missing} did not take off; see {out / 'logs'}")
            procs.stop_all()
            timing = {}
            for log in (out / "logs").glob("*fcs*.log"):
                for sysid, text in TIMING.findall(log.read_text()):
                    timing[int(sysid)] = json.loads(text)
            if sorted(timing) != list(fleet.system_ids):
                raise RuntimeError(f"loop timing of {sorted(timing)} only; see {out / 'logs'}")
            return timing
    finally:
        gcs.close()
        if relay is not None:
            relay.close()


def summary(timing: dict[int, dict]) -> dict:
    """All vehicles together: ticks, overruns (and their share), worst jitter p99 per loop, skipped states."""
    out: dict[str, object] = {"vehicles": len(timing),
                              "skipped_states": sum(t["skipped_states"] for t in timing.values())}
    for loop in ("inner", "outer"):
        runs = sum(t["loops"][loop]["runs"] for t in timing.values())
        overruns = sum(t["loops"][loop]["overruns"] for t in timing.values())
        out[loop] = {"runs": runs, "overruns": overruns, "overrun_fraction": overruns / runs if runs else None,
                     "jitter_p50_us_max": max(t["loops"][loop]["jitter_p50_us"] for t in timing.values()),
                     "jitter_p99_us_max": max(t["loops"][loop]["jitter_p99_us"] for t in timing.values()),
                     "period_mean_us": sum(t["loops"][loop]["period_mean_us"] for t in timing.values()) / len(timing),
                     "nominal_us": next(iter(timing.values()))["loops"][loop]["nominal_us"]}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--hover", type=float, default=20.0, help="hover time, wall s")
    parser.add_argument("--serial", type=int, metavar="BAUD", help="over a rate-limited pty pair at this baud rate")
    parser.add_argument("--port-offset", type=int, default=800)
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of world and heli-fcs")
    parser.add_argument("--vehicles", type=int, default=1, help="followers hovering together")
    parser.add_argument("--idle-only", action="store_true", help="skip the run with the other core loaded")
    args = parser.parse_args(argv)
    result = {"link": f"serial {args.serial} baud (pty relay)" if args.serial else "tcp", "cpus": os.cpu_count(),
              "rt_priority": args.rt_priority, "vehicles": args.vehicles}
    conditions = ("idle",) if args.idle_only else ("idle", "other_core_loaded")
    for k, condition in enumerate(conditions):
        spinner = None
        if condition == "other_core_loaded":
            spinner = multiprocessing.Process(target=_spin, args=(max(os.sched_getaffinity(0)),), daemon=True)
            spinner.start()
        try:
            with tempfile.TemporaryDirectory() as tmp:
                timing = run_once(Path(tmp), args.port_offset + 7 * k, args.hover, args.serial, args.rt_priority,
                                  args.vehicles)
        except RefusedError as refusal:  # the fleet measured that this machine cannot carry it: a result, not a crash
            result[condition] = {"refused": {str(s): r for s, r in sorted(refusal.reasons.items())}}
            continue
        finally:
            if spinner is not None:
                spinner.terminate()
                spinner.join()
        result[condition] = {"all": summary(timing), "by_vehicle": {str(i): t for i, t in sorted(timing.items())}}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for condition in conditions:
            if "refused" in result[condition]:
                for sysid, reason in result[condition]["refused"].items():
                    print(f"{condition:>18} refused: vehicle {sysid}: {reason}")
                continue
            total = result[condition]["all"]
            for loop in ("inner", "outer"):
                s = total[loop]
                print(f"{condition:>18} {loop:>5}: {total['vehicles']} vehicles, jitter p99 (worst vehicle) "
                      f"{s['jitter_p99_us_max']:.0f} us, mean period {s['period_mean_us']:.0f} us "
                      f"(nominal {s['nominal_us']:.0f}), overruns {s['overruns']} of {s['runs']} "
                      f"({100 * s['overrun_fraction']:.2f} %)")
            print(f"{condition:>18} skipped states: {total['skipped_states']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
