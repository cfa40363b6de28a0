"""The benchmark suite in one command: every figure of docs/performance.md, and the targets.

Usage::

    python bench/run.py --json [--quick] [--only inprocess,fullstack,blocks,realtime,sensors,campaign] [--out FILE]

Runs each benchmark of ``bench/`` as its own process (``--json``) and gathers:

- ``inprocess``: real-time factor of the scale scenarios of 1, 4, 16 and 64 followers
  (``bench/inprocess.py --scale``) and of the paper scenario per controller;
- ``fullstack``: lockstep real-time factor of ``heli-fleet up`` with 1, 4, 8 and 16 followers
  (``bench/fleet.py``): one heli-fcs per vehicle (the default), and all vehicles with the
  leader in one heli-fcs (``--vehicles-per-process``; busy polling as ``heli-fleet up``
  chooses it, and for 4 followers also without);
- ``blocks``: microseconds per call of each block (plant, outer and inner loops with and
  without their observers, filter, codecs) and the neighbour exchange over Zenoh
  (``bench/neighbours.py``: publish to ``wait_for``, median and p99); the floor under a
  lockstep exchange, a bare two-process TCP ping-pong (``bench/pingpong.py``);
- ``realtime``: loop jitter and overruns of 1, 4 and 8 vehicles hovering in real time
  (``bench/realtime.py``), one process per vehicle; 8 also with ``SCHED_FIFO``;
- ``sensors``: the estimator's cost in lockstep: ``paper-rtk`` with its 4 followers and the leader in
  one heli-fcs, on ``--state-source truth`` and ``ekf`` side by side, alternating, twice each; and in
  process: ``paper-rtk`` on the ``truth`` and ``rtk`` sensors, alternating, five times each
  (``bench/inprocess.py --sensors-pair``);
- ``campaign``: what ``heli-fleet campaign`` adds to a run and what a second worker buys
  (``bench/campaign.py``: a campaign run against a lone warm in-process run of the paper scenario
  with its metrics, as ``heli-fleet sim`` computes them; the wall time of the 100-seed paper
  campaign (30 s runs) on 2 local workers and on a 2-process Dask LocalCluster against 1: about
  11 minutes of the suite's time);
- ``targets``: issue 10's (and issue 4's) acceptance figures, issue 24's estimator cost (ekf RTF at
  least 75 % of truth's, medians, in lockstep and in process) and issue 25's campaign ratios, against what was measured.

It takes 17-23 minutes (``--quick``: about 6, with shorter runs). Run it on an otherwise
idle machine; this 2-core VM's figures move by about +-30 % between runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PARTS = ("inprocess", "fullstack", "blocks", "realtime", "sensors", "campaign")


def bench(script: str, *args: str, timeout_s: float = 1200.0) -> dict:
    """Run ``bench/<script> --json ARGS`` and return its JSON (or the error it ended with)."""
    command = [sys.executable, str(HERE / script), "--json", *args]
    started = time.monotonic()
    run = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, cwd=HERE.parent)
    print(f"  {script} {' '.join(args)}: {time.monotonic() - started:.0f} s", file=sys.stderr)
    if run.returncode != 0:
        return {"error": f"exit {run.returncode}", "stderr": run.stderr[-2000:]}
    # a first run after a code change prints the kernel warm-up lines first (gcs_tools.fleet.up)
    start = run.stdout.find("\n{")
    return json.loads(run.stdout if run.stdout.startswith("{") or start < 0 else run.stdout[start + 1:])


def inprocess(quick: bool) -> dict:
    result = bench("inprocess.py", "--scale", "1,4,16,64", "--scale-duration", "5" if quick else "10",
                   "--duration", "10" if quick else "30", "--repeats", "2" if quick else "3")
    return {"scale": result.get("scale", []), "paper": result.get("runs", []), "error": result.get("error")}


def fullstack(quick: bool, offset: int) -> list[dict]:
    runs = []
    for k, n in enumerate((1, 4, 8, 16)):
        layouts = [(per_process, []) for per_process in sorted({1, n})]
        if n == 4:
            layouts.append((n, ["--spin-wait-us", "0"]))  # what the busy polling gives
        for j, (per_process, extra) in enumerate(layouts):
            duration = ("3" if n > 4 else "5") if quick else ("5" if n > 4 else "20")
            # the 4-follower runs three times each (the targets take the median: the machine's speed
            # swings by +-30 % within minutes)
            for repeat in range(1 if n != 4 or quick else 3):
                r = bench("fleet.py", "--followers", str(n), "--vehicles-per-process", str(per_process),
                          "--duration", duration, "--port-offset", str(offset + 30 * k + 10 * j), *extra)
                r.setdefault("followers", n)
                r.setdefault("vehicles_per_process", per_process)
                r["repeat"] = repeat
                runs.append(r)
    return runs


def sensors(quick: bool, offset: int) -> list[dict]:
    """Lockstep RTF of paper-rtk on the truth and the ekf state source, 4 followers in one heli-fcs; then the
    in-process pair (``bench/inprocess.py --sensors-pair``), one entry with ``"inprocess": true``."""
    runs = []
    for repeat in range(2):
        for j, source in enumerate(("truth", "ekf")):  # alternating: the machine's speed drifts within minutes
            r = bench("fleet.py", "--scenario", "paper-rtk", "--state-source", source, "--vehicles-per-process", "4",
                      "--duration", "5" if quick else "10", "--port-offset", str(offset + 20 * repeat + 10 * j))
            r.update(state_source=source, repeat=repeat)
            runs.append(r)
    pair = bench("inprocess.py", "--sensors-pair", "--duration", "5" if quick else "10", "--repeats", "5")
    runs.append({"inprocess": True, **pair.get("sensors", pair)})
    return runs


def blocks() -> dict:
    control = bench("inprocess.py", "--duration", "1", "--repeats", "1")
    return {"control": control.get("blocks", []), "codecs": bench("hil_codec.py").get("blocks", []),
            "neighbour_exchange": bench("neighbours.py", "--samples", "2000", "--inprocess"),
            "exchange_floor": bench("pingpong.py", "--rounds", "3000").get("cases", [])}


def realtime(quick: bool, offset: int) -> list[dict]:
    hover = "6" if quick else "15"
    cases = [(1, 0), (4, 0), (8, 0), (8, 5)]  # (vehicles, SCHED_FIFO priority); one process per vehicle
    out = []
    for k, (n, priority) in enumerate(cases):
        r = bench("realtime.py", "--vehicles", str(n), "--hover", hover,
                  "--idle-only", "--rt-priority", str(priority), "--port-offset", str(offset + 10 * k))
        found = {"error": r["error"], "stderr": r.get("stderr", "")} if "error" in r else {"all": r["idle"]["all"]}
        out.append({"vehicles": n, "rt_priority": priority, **found})
    return out


def targets(result: dict) -> list[dict]:
    """The acceptance figures: (what, target, measured, met)."""
    rows = []

    def row(what: str, target: float, measured: float | None, above: bool = True) -> None:
        met = measured is not None and (measured >= target if above else measured < target)
        rows.append({"what": what, "target": target, "measured": measured, "met": met})

    scale = {r["vehicles"]: r["real_time_factor"] for r in result.get("inprocess", {}).get("scale", [])}
    for n, target in ((4, 20.0), (16, 5.0), (64, 1.0)):
        row(f"in-process RTF, {n} followers", target, scale.get(n))
    layouts: dict[tuple, list[float]] = {}  # (followers, per process, polling) -> the runs' RTF
    for r in result.get("fullstack", []):
        if r.get("real_time_factor") is not None:
            key = (r["followers"], r["vehicles_per_process"], r.get("spin_wait_us"))
            layouts.setdefault(key, []).append(r["real_time_factor"])
    full = {}
    for (n, _, _), rtfs in layouts.items():  # the best layout, by its median run
        full[n] = max(full.get(n, 0.0), statistics.median(rtfs))
    row("full-stack lockstep RTF, 4 followers (issue 4)", 3.0, full.get(4))
    row("full-stack lockstep RTF, 4 followers (issue 10)", 5.0, full.get(4))
    row("full-stack lockstep RTF, 16 followers", 1.0, full.get(16))
    best = None
    for r in result.get("realtime", []):
        if r.get("vehicles") == 8 and "all" in r:
            fraction = r["all"]["inner"]["overrun_fraction"]
            best = fraction if best is None else min(best, fraction)
    row("real time, 8 vehicles: inner-loop overruns (fraction of ticks)", 0.01, best, above=False)
    by_source: dict[str, list[float]] = {}
    for r in result.get("sensors", []):
        if r.get("inprocess"):
            row("in-process paper-rtk: RTF rtk / truth (issue 24)", 0.75, r.get("ratio"))
        elif r.get("real_time_factor") is not None:
            by_source.setdefault(r["state_source"], []).append(r["real_time_factor"])
    ratio = None
    if by_source.get("truth") and by_source.get("ekf"):
        ratio = statistics.median(by_source["ekf"]) / statistics.median(by_source["truth"])
    row("lockstep paper-rtk, 4 followers in one heli-fcs: RTF ekf / truth (issue 24)", 0.75, ratio)
    campaign = result.get("campaign") or {}
    # a lone heli-fleet sim flies the run and computes its metrics before it writes its report
    row("campaign run / lone warm heli-fleet sim run (run + metrics; issue 25)", 1.1,
        (campaign.get("overhead") or {}).get("ratio_with_metrics"), above=False)
    scaling = campaign.get("scaling") or {}
    for engine, what in (("local", "local workers"), ("local_cluster", "a Dask LocalCluster")):
        row(f"campaign wall time, 2 / 1 workers on {what} (issue 25)", 0.6,
            (scaling.get(engine) or {}).get("ratio"), above=False)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the JSON (default: the targets as a table)")
    parser.add_argument("--quick", action="store_true", help="shorter runs (about 4 minutes)")
    parser.add_argument("--only", default=",".join(PARTS), help=f"comma-separated subset of {', '.join(PARTS)}")
    parser.add_argument("--out", type=Path, help="also write the JSON to this file")
    parser.add_argument("--port-offset", type=int, default=1000)
    args = parser.parse_args(argv)
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        parser.error(f"--only: unknown part(s) {', '.join(unknown)}")
    result: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                "platform": platform.platform()},
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "quick": args.quick}
    if "inprocess" in parts:
        result["inprocess"] = inprocess(args.quick)
    if "blocks" in parts:
        result["blocks"] = blocks()
    if "fullstack" in parts:
        result["fullstack"] = fullstack(args.quick, args.port_offset)
    if "realtime" in parts:
        result["realtime"] = realtime(args.quick, args.port_offset + 300)
    if "sensors" in parts:
        result["sensors"] = sensors(args.quick, args.port_offset + 400)
    if "campaign" in parts:
        # the figure is the 100-seed paper campaign (30 s runs); --quick: 24 seeds of 10 s
        result["campaign"] = bench("campaign.py", "--duration", "10" if args.quick else "30",
                                   "--runs", "24" if args.quick else "100", timeout_s=3000.0)
    result["targets"] = targets(result)
    text = json.dumps(result, indent=1)
    if args.out is not None:
        args.out.write_text(text + "\n")
    if args.json:
        print(text)
    else:
        for t in result["targets"]:
            measured = "n/a" if t["measured"] is None else f"{t['measured']:.3g}"
            print(f"{'met    ' if t['met'] else 'NOT met'}  {t['what']}: {measured} (target {t['target']:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
