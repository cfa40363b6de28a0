"""Benchmark of the in-process fleet simulation: real-time factor and where the time goes.

Usage::

    python bench/inprocess.py            # a table
    python bench/inprocess.py --json     # JSON: {"runs": [...], "blocks": [...]}
    python bench/inprocess.py --json --scale 1,4,16,64 --scale-only   # JSON: {"scale": [...]}

``runs``: the ``paper`` scenario (4 followers, plant 1 kHz, inner 500 Hz, outer 200 Hz,
filter 500 Hz) flown for 30 s by each controller after a warm-up run (numba compilation
excluded), ``--repeats`` times; ``real_time_factor`` = simulated / wall seconds of the
stepping loop (recording included, metrics and files excluded), best and median.

``scale``: the scale scenarios (``gcs_tools.sim.scale_scenario``: the paper's plant, leader and
gusts, N followers on a depth-2 tree), fmnndo, with the formation error at the end.

``blocks``: microseconds per call of each block on its own, for one vehicle (the plant for
the whole fleet of 4), best of several repeats: the plant step, the follower controller on
a sample where only the filter and inner loop run, and on an outer sample (all loops); and the
onboard estimator (ESKF, ``fcs.control.estimator``) on its compiled and its numpy path: one IMU sample
at 500 Hz (the output predictor; the filter predicts every 10 ms, every 5th sample) and the same with one
GNSS fix fused 50 ms late every 50 samples (rewinding and re-propagating 5 filter steps); and one
``VehicleEstimate.feed`` of the rtk profile's samples of a hovering vehicle (what an IMU sample costs
heli-fcs or the in-process runner: filter, updates, notch, bookkeeping).
``--blocks-only`` times the blocks alone.

``sensors`` (``--sensors-pair``): issue 24's in-process cost of the estimator: ``paper-rtk`` flown on
the ``truth`` and the ``rtk`` source side by side (alternating, ``--repeats`` times each, after a
warm-up run of each), the real-time factor of each run and the ratio of the medians, rtk / truth.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import best_us_per_call  # bench/timing.py (bench/ is on sys.path when run)

from fcs.control.vehicle import LEADER_FIELDS, FollowerController
from gcs_tools.sim.inprocess import build_graph, build_slots, controller_config, run_inprocess
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.scale_scenario import write_scale_scenario
from heliform import jit
from heliform.scenario import load_scenario
from sitl.disturbances import disturbance_from_table
from sitl.fleet import FleetPlant
from sitl.start_state import initial_states

VARIANTS = ("fmnndo", "no-observer", "no-nn", "pid")


def blocks() -> list[dict]:
    scenario = load_scenario("paper")
    config = controller_config(scenario, "fmnndo")
    from fcs.control.trajectory import trajectory_from_spec
    from heliform.trajectory_spec import parse_trajectory

    trajectory = trajectory_from_spec(parse_trajectory(scenario.table("leader")))
    x0 = initial_states(scenario)
    plant = FleetPlant([scenario.true_airframe] * 4, x0, disturbance=disturbance_from_table(scenario.root, 4, 1))
    u = np.tile(plant.u_applied[0], (4, 1))
    controller = FollowerController(config, scenario.nominal, 2, build_graph(scenario), build_slots(scenario))
    x = x0[2].copy()
    nb = np.zeros((2, 9))
    nb[:, 0:6] = x0[[0, 1], 0:6]
    leader = np.zeros(LEADER_FIELDS)
    leader[0:9] = trajectory.sample(0.0)
    controller.step(0, x, nb, leader)
    inner_us, outer_us, _ = config.rates.periods_us()
    t_inner = inner_us  # filter + inner only (2000 us is not a multiple of 5000 us)
    t_outer = outer_us * inner_us  # every loop is due
    parts = []
    for variant in ("fmnndo", "no-observer"):  # the observers' share: the difference between the two
        c = FollowerController(controller_config(scenario, variant), scenario.nominal, 2, build_graph(scenario),
                               build_slots(scenario))
        c.step(0, x, nb, leader)
        delta, delta_dot, delta_ddot = c.slots.sample(0.0)
        parts += [
            {"block": f"outer loop alone ({variant}): FormationLaw.step", "us_per_call": best_us_per_call(
                lambda c=c, d=delta, dd=delta_dot, ddd=delta_ddot: c.outer.step(
                    x, c.index, d, dd, ddd, nb, c.neighbours, c.nb_w, c.a_i0, leader, 0.0), 2000)},
            {"block": f"inner loop alone ({variant}): AttitudeController.step", "us_per_call": best_us_per_call(
                lambda c=c: c.inner.step(x[6:9], x[9:12], c.ref, c.u[0], c.u[1]), 2000)},
        ]
    parts.append({"block": "attitude command filter alone: Levant.step", "us_per_call": best_us_per_call(
        lambda: controller.filter.step(controller.theta_d), 2000)})
    return [
        *parts,
        {"block": "FleetPlant.step (4 vehicles, paper disturbances)",
         "us_per_call": best_us_per_call(lambda: plant.step(u), 2000)},
        {"block": "FollowerController.step, filter + inner", "us_per_call":
            best_us_per_call(lambda: controller.step(t_inner, x, nb, leader), 2000)},
        {"block": "FollowerController.step, outer + filter + inner", "us_per_call":
            best_us_per_call(lambda: controller.step(t_outer, x, nb, leader), 2000)},
        *estimator_blocks(),
    ]


def estimator_blocks() -> list[dict]:
    """Microseconds of an ESKF predict, and per IMU sample with 10 Hz fixes 50 ms late; compiled and numpy."""
    from fcs.control.estimator import Estimator
    from fcs.control.sensing import warm_up_estimator

    warm_up_estimator()
    accel, gyro = np.array([0.1, -0.2, -9.8]), np.array([0.01, 0.02, -0.01])
    out = []
    for compiled in (True, False):
        est = Estimator()
        est.compiled = compiled
        est.reset(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
        clock = [0.0]

        def predict(est=est, clock=clock):
            clock[0] += 0.002
            est.predict(clock[0], accel, gyro)

        def tenth_of_a_second(est=est):  # 50 IMU samples and one fix, fused 50 ms back
            for _ in range(50):
                predict()
            est.fuse_gnss(est.t_s - 0.05, est.nominal[0:3].copy(), est.nominal[3:6].copy(), 0.01, 0.01, 0.02)

        path = "compiled" if compiled else "numpy"
        out.append({"block": f"ESKF IMU sample, a filter step every 5th ({path})",
                    "us_per_call": best_us_per_call(predict, 2000)})
        out.append({"block": f"ESKF per IMU sample, 10 Hz fixes 50 ms late ({path})",
                    "us_per_call": best_us_per_call(tenth_of_a_second, 20) / 50})
    return [*out, feed_block()]


def feed_block() -> dict:
    """Microseconds of one ``VehicleEstimate.feed`` on the rtk profile's samples of a hovering vehicle (500 Hz;
    its share of filter steps, 50 Hz baro and magnetometer, 10 Hz fixes 50 ms late, the notch), compiled."""
    from fcs.control.sensing import vehicle_estimate
    from gcs_tools.sim.sensing import gnss_sample
    from heliform.sensor_profiles import load_sensor_profile
    from sitl.sensors import FleetSensors

    profile, inner_us, x = load_sensor_profile("rtk"), 2000, np.zeros(12)
    x[2], x[8] = -10.0, 0.3
    sensors = FleetSensors(profile, [0], 1, inner_us)
    samples = []
    for k in range(5000):
        r = sensors.read(0, k * inner_us, x, np.zeros(3))
        samples.append((k * inner_us, r.accel, r.gyro, gnss_sample(r.fix), r.baro_m, r.mag))
    best = float("inf")
    for _ in range(3):
        estimate = vehicle_estimate(profile, inner_us)
        for sample in samples[:1000]:  # the pre-roll's alignment and the first seconds
            estimate.feed(*sample)
        started = time.perf_counter()
        for sample in samples[1000:]:
            estimate.feed(*sample)
        best = min(best, (time.perf_counter() - started) / 4000 * 1e6)
    return {"block": "VehicleEstimate.feed, rtk, hovering (compiled)", "us_per_call": best}


def runs(duration: float, repeats: int) -> list[dict]:
    scenario = load_scenario("paper")
    out = []
    for variant in VARIANTS:
        run_inprocess(scenario, variant, duration_s=0.2)  # warm-up: compile or load the kernels
        walls = sorted(run_inprocess(scenario, variant, duration_s=duration).wall_s for _ in range(repeats))
        out.append({
            "scenario": "paper", "controller": variant, "vehicles": 4, "duration_s": duration,
            "wall_s_best": walls[0], "wall_s_median": walls[len(walls) // 2],
            "real_time_factor": duration / walls[0], "real_time_factor_median": duration / walls[len(walls) // 2],
            "repeats": repeats, "backend": jit.backend(),
        })
    return out


def sensor_pair(duration: float, repeats: int) -> dict:
    """paper-rtk in process on the truth and the rtk source, alternating (module docstring)."""
    scenario = load_scenario("paper-rtk")
    runs_out = []
    for source in ("truth", "rtk"):
        run_inprocess(scenario, sensors=source, duration_s=0.2)  # warm-up: compile or load the kernels
    for repeat in range(repeats):
        for source in ("truth", "rtk"):  # alternating: the machine's speed drifts within minutes
            wall = run_inprocess(scenario, sensors=source, duration_s=duration).wall_s
            runs_out.append({"scenario": "paper-rtk", "sensors": source, "repeat": repeat, "duration_s": duration,
                             "wall_s": wall, "real_time_factor": duration / wall})
    median = {s: float(np.median([r["real_time_factor"] for r in runs_out if r["sensors"] == s]))
              for s in ("truth", "rtk")}
    return {"runs": runs_out, "median_real_time_factor": median, "ratio": median["rtk"] / median["truth"],
            "backend": jit.backend()}


def scale_runs(sizes: list[int], duration: float, repeats: int, directory: Path) -> list[dict]:
    """The scale scenarios (gcs_tools.sim.scale_scenario, depth-2 tree) of each size, fmnndo."""
    out = []
    for n in sizes:
        scenario = load_scenario(write_scale_scenario(directory / f"scale{n}.toml", n))
        run_inprocess(scenario, duration_s=0.2)
        recs = [run_inprocess(scenario, duration_s=duration) for _ in range(repeats)]
        best = min(recs, key=lambda r: r.wall_s)
        errors = formation_errors(best)
        out.append({
            "scenario": scenario.name, "controller": "fmnndo", "vehicles": n, "duration_s": duration,
            "wall_s_best": best.wall_s, "real_time_factor": duration / best.wall_s,
            "vehicle_steps_per_s": n * duration * 1000.0 / best.wall_s,
            "formation_error_max_last_2s_m": float(errors[best.t > duration - 2.0].max()),
            "repeats": repeats, "backend": jit.backend(),
        })
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scale", default="", metavar="N,N,...",
                        help="also the scale scenarios of these sizes, e.g. 1,4,16,64 (fmnndo, --scale-duration s)")
    parser.add_argument("--scale-duration", type=float, default=10.0)
    parser.add_argument("--scale-only", action="store_true", help="only the scale runs")
    parser.add_argument("--blocks-only", action="store_true", help="only the blocks")
    parser.add_argument("--sensors-pair", action="store_true",
                        help="only paper-rtk on truth and rtk side by side (--duration s, --repeats each)")
    args = parser.parse_args(argv)
    result: dict = {}
    if args.sensors_pair:
        result = {"sensors": sensor_pair(args.duration, args.repeats)}
    elif args.blocks_only:
        result = {"blocks": blocks()}
    elif not args.scale_only:
        result = {"runs": runs(args.duration, args.repeats), "blocks": blocks()}
    if args.scale:
        with tempfile.TemporaryDirectory() as tmp:
            sizes = [int(n) for n in args.scale.split(",")]
            result["scale"] = scale_runs(sizes, args.scale_duration, args.repeats, Path(tmp))
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    for r in result.get("scale", []):
        print(f"{r['scenario']:12s} RTF best {r['real_time_factor']:6.1f}, "
              f"{r['vehicle_steps_per_s']:9.0f} vehicle-steps/s, "
              f"error {r['formation_error_max_last_2s_m']:.1e} m  ({r['duration_s']} s simulated)")
    for r in result.get("runs", []):
        print(f"{r['controller']:12s} RTF best {r['real_time_factor']:6.1f}, median {r['real_time_factor_median']:6.1f}"
              f"  ({r['duration_s']} s simulated, {r['backend']})")
    if "sensors" in result:
        pair = result["sensors"]
        print(f"paper-rtk in process: RTF truth {pair['median_real_time_factor']['truth']:.1f}, rtk "
              f"{pair['median_real_time_factor']['rtk']:.1f} (medians), ratio {pair['ratio']:.2f}")
    for b in result.get("blocks", []):
        print(f"{b['block']:52s} {b['us_per_call']:7.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
