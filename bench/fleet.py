"""Benchmark of the full SITL stack: lockstep real-time factor and where the wall time goes.

Usage::

    python bench/fleet.py --json [--duration 10] [--port-offset 600] [--neighbour-tick same|previous]
                         [--scenario paper-rtk --state-source truth|ekf]

It runs ``heli-fleet up --scenario paper`` (router, world, leader and 4 heli-fcs as separate
processes, lockstep as fast as possible) and reports:

- the world's real-time factor;
- its busy and CPU microseconds per step;
- from each heli-fcs's exit log, its control-step wall time and its mean wait for
  neighbour states.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from importlib import resources
from pathlib import Path

from gcs_tools.fleet.up import prepare_fleet_file, run_fleet
from gcs_tools.sim.scale_scenario import scale_scenario_text
from heliform.fleet import load_fleet

TIMING = re.compile(r"sys (\d+): timing: (\d+) states, control ([\d.]+) s, (\d+) neighbour waits averaging (\d+) us")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--port-offset", type=int, default=600)
    parser.add_argument("--neighbour-tick", choices=("same", "previous"), default="same",
                        help="the [controller.neighbours] tick rule (docs/neighbours.md section 3)")
    parser.add_argument("--vehicles-per-process", type=int, default=1,
                        help="followers per heli-fcs process ([fleet] vehicles_per_process, fcs.host)")
    parser.add_argument("--spin-wait-us", type=int, default=None,
                        help="[fleet] spin_wait_us (heliform.busy_poll); default: what heli-fleet up chooses")
    parser.add_argument("--followers", type=int, default=4,
                        help="4: the paper scenario; other sizes: the scale scenario (gcs_tools.sim.scale_scenario)")
    parser.add_argument("--scenario", default="paper",
                        help="the shipped 4-follower scenario flown with --followers 4 (e.g. paper-rtk: on sensors)")
    parser.add_argument("--state-source", choices=("truth", "ekf"),
                        help="heli-fcs --state-source (default: heli-fcs's, ekf on a scenario with sensors)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if args.followers == 4:
            scenario = args.scenario
            text = (resources.files("heliform") / "scenarios" / f"{scenario}.toml").read_text("utf-8")
        else:
            scenario, text = f"scale{args.followers}", scale_scenario_text(args.followers)
        if args.neighbour_tick != "same" or args.followers != 4:
            if args.neighbour_tick != "same":
                text += f'\n[controller.neighbours]\ntick = "{args.neighbour_tick}"\n'
            (out / "scenario.toml").write_text(text)
            scenario_ref = str(out / "scenario.toml")
        else:
            scenario_ref = scenario
        fleet = prepare_fleet_file(out, scenario_ref, "lockstep", 0.0, port_offset=args.port_offset,
                                   vehicles_per_process=args.vehicles_per_process, spin_wait_us=args.spin_wait_us)
        spin_wait_us = load_fleet(fleet).spin_wait_us
        source = ("--state-source", args.state_source) if args.state_source else ()
        report = run_fleet(fleet, out, args.duration, fcs_args=source)
        controllers = []
        for log in sorted((out / "logs").glob("*fcs*.log")):
            for match in TIMING.finditer(log.read_text()):
                sysid, states, control_s, waits, wait_us = match.groups()
                waiting_s = int(waits) * int(wait_us) * 1e-6
                step_us = 1e6 * (float(control_s) - waiting_s) / int(states)
                controllers.append({"system_id": int(sysid), "states": int(states),
                                    "step_us_per_state_without_waits": step_us,
                                    "neighbour_waits": int(waits), "neighbour_wait_us": int(wait_us)})
    world = report.get("world", {})
    result = {
        "scenario": scenario, "state_source": args.state_source, "neighbour_tick": args.neighbour_tick,
        "followers": report["vehicles"],
        "vehicles_per_process": args.vehicles_per_process, "spin_wait_us": spin_wait_us,
        "clock": report["mode"],
        "simulated_s": report["duration_s"], "real_time_factor": report["real_time_factor"],
        "world_us_per_step": world.get("us_per_step"), "world_busy_us_per_step": world.get("world_us_per_step"),
        "world_cpu_us_per_step": world.get("cpu_us_per_step"), "controllers": controllers,
        # CPU of each process over the whole run (start-up included), s per simulated second
        "cpu_s_per_simulated_s": {p["name"]: round(p["cpu_s"] / report["duration_s"], 3)
                                  for p in report.get("processes", []) if p.get("cpu_s") is not None},
    }
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        if result["real_time_factor"] is None:
            print(f"the run failed: {report.get('ended_by')}", file=sys.stderr)
            return 1
        print(f"RTF {result['real_time_factor']:.2f}; world {result['world_us_per_step']:.0f} us/step wall, "
              f"{result['world_cpu_us_per_step']:.0f} us/step CPU")
        for c in controllers:
            print(f"  fcs {c['system_id']}: control step {c['step_us_per_state_without_waits']:.0f} us per state "
                  f"(wall, waits excluded), neighbour wait {c['neighbour_wait_us']} us x {c['neighbour_waits']}")
        cpu = result["cpu_s_per_simulated_s"]
        print("CPU s per simulated s: " + ", ".join(f"{k} {v:.2f}" for k, v in cpu.items())
              + f" (total {sum(cpu.values()):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
