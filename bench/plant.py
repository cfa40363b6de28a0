"""Benchmark of the plant: vehicle-steps per second of ``FleetPlant.step`` and of the bare RK4 kernel.

Usage::

    python bench/plant.py            # a table
    python bench/plant.py --json     # a JSON list, one entry per (what, N)

Two things are timed for N = 1, 4, 16, 64 hovering vehicles, each after a warm-up (so numba's
compilation or cache load is excluded), best of several repeats:

- ``"what": "FleetPlant.step"`` - the whole plant step the runner calls at 1 kHz: actuators
  (saturation etc.), sampling ``PaperGust + PaperTorque`` (theory 9.2), one RK4 step of 1 ms;
- ``"what": "rk4_step_fleet"`` - the integrator kernel alone, disturbance arrays given.

Targets (docs/plant.md): >= 100k vehicle-steps/s at N = 64 and >= 20k at N = 1 with numba.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from heliform import jit
from heliform.airframe import load_airframe
from sitl.disturbances import PaperGust, PaperTorque, Sum
from sitl.fleet import FleetPlant
from sitl.model import rk4_step_fleet, rk4_work
from sitl.trim import hover_trim

SIZES = (1, 4, 16, 64)


def _best_rate(run, steps: int, n: int, repeats: int) -> tuple[float, float]:
    """(vehicle-steps per second, microseconds per step), best of ``repeats``."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run(steps)
        best = min(best, time.perf_counter() - start)
    return n * steps / best, best / steps * 1e6


def bench(steps: int, repeats: int) -> list[dict[str, object]]:
    """Run both timings for every fleet size; one dict per (what, N)."""
    airframe = load_airframe()
    trim = hover_trim(airframe)
    results: list[dict[str, object]] = []
    for n in SIZES:
        x0 = np.stack([trim.state(p_ned=(2.0 * i, 0.0, -10.0)) for i in range(n)])
        u = np.tile(trim.inputs(), (n, 1))
        plant = FleetPlant([airframe] * n, x0, disturbance=Sum([PaperGust(), PaperTorque()]))

        def run_plant(k: int, plant: FleetPlant = plant, u: np.ndarray = u) -> None:
            for _ in range(k):
                plant.step(u)

        x = x0.copy()
        prm = np.stack([airframe.vector()] * n)
        d = np.zeros((n, 3))
        work = rk4_work()

        def run_kernel(
            k: int, x: np.ndarray = x, u: np.ndarray = u, prm: np.ndarray = prm, d: np.ndarray = d, work=work
        ) -> None:
            for _ in range(k):
                rk4_step_fleet(x, u, prm, d, d, d, 1e-3, work)

        for what, run in (("FleetPlant.step", run_plant), ("rk4_step_fleet", run_kernel)):
            run(min(steps, 200))  # warm-up
            rate, us = _best_rate(run, steps, n, repeats)
            results.append(
                {
                    "what": what,
                    "vehicles": n,
                    "vehicle_steps_per_s": round(rate),
                    "us_per_step": round(us, 2),
                    "backend": jit.backend(),
                }
            )
    return results


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print it (a table, or JSON with ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print a JSON list")
    parser.add_argument("--steps", type=int, default=None, help="steps per repeat (5000; python 300)")
    parser.add_argument("--repeats", type=int, default=5, help="repeats; the best is kept")
    args = parser.parse_args(argv)
    steps = args.steps or (5000 if jit.ENABLED else 300)
    results = bench(steps, args.repeats)
    if args.json:
        print(json.dumps(results))
        return 0
    print(f"backend: {jit.backend()}, {steps} steps x {args.repeats} repeats, dt = 1 ms")
    print(f"{'what':<18}{'N':>4}{'vehicle-steps/s':>18}{'us/step':>10}")
    for r in results:
        print(f"{r['what']:<18}{r['vehicles']:>4}{r['vehicle_steps_per_s']:>18,}{r['us_per_step']:>10}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
