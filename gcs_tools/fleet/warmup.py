"""``heli-fleet warmup``: compile every numba kernel once, before anything waits on them.

numba compiles a kernel at its first call and keeps it in an on-disk cache
(:mod:`heliform.jit`). On a fresh clone that first call takes seconds per kernel, minutes on a
loaded machine; in a fleet it would happen in every process at once, while the world and the
ground station wait. :func:`warm_up_kernels` makes those first calls here, in one process, so
that every later process loads the kernels from the cache: a short in-process flight of each
controller variant (plant, disturbances, laws, observers, formation: what ``heli-fleet sim`` and
``heli-fcs`` run), one step of a controller on its own (solo, as ``heli-fcs``'s warm-up does) and
the onboard estimator's IMU sample, filter step, updates and output
(:func:`fcs.control.sensing.warm_up_estimator`), the world's plant warm-up
(:func:`sitl.world.warm_up_plant`), one IMU sample of its sensor models
(:func:`sitl.sensors.imu_sample`) and one sample of the in-process runner's sensing of a fleet
(:func:`gcs_tools.sim.sensing_kernel.sense_fleet`, after its pre-roll). A fleet launch
(:func:`gcs_tools.missions.flight.run_mission_fleet`, ``heli-fleet up``) calls it first.

A warm-up that completes writes a stamp into numba's cache folder (:data:`STAMP`: the kernel
sources' digest, the checkout's path, the numba and Python versions and the variants flown). The
folder is named by the same digest (:mod:`heliform.jit`), so any edit of a kernel source starts a
new folder without a stamp; the path is in the stamp because numba files each kernel's entries
under the path of its source's folder, so another checkout of the same code (a second clone)
shares the folder but none of its entries. A later launch that finds a matching stamp skips the
calls: every kernel it needs is in that cache already, and each process loads its own at its
first call.
``heli-fleet warmup`` always makes the calls.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["STAMP", "warm_up_kernels"]

#: File name of the stamp a completed warm-up leaves in numba's cache folder.
STAMP = "heliform-warm.json"


def _stamp(variants: tuple[str, ...]) -> dict:
    """What a cache folder must have been warmed with to serve this installation."""
    import numba

    from heliform import jit

    # numba files a kernel's entries under the absolute path of its source's folder: a checkout elsewhere with the
    # same sources shares the folder the digest names but finds none of its entries there
    root = str(Path(jit.__file__).resolve().parent.parent)
    return {"sources": jit._source_digest(), "root": root, "numba": numba.__version__, "python": sys.version,
            "variants": sorted(variants)}


def _stamped(cache: str | None, want: dict) -> bool:
    """True when ``cache`` holds the stamp of a completed warm-up that covers ``want``."""
    if not cache:
        return False
    try:
        have = json.loads((Path(cache) / STAMP).read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(have, dict) and all(have.get(k) == want[k] for k in ("sources", "root", "numba", "python"))
            and set(want["variants"]) <= set(have.get("variants") or ()))


def warm_up_kernels(say: Callable[[str], None] = print, variants: tuple[str, ...] | None = None,
                    force: bool = True) -> dict:
    """Call every kernel once (compiling it, or loading it from numba's cache).

    Parameters
    ----------
    say : callable
        Receives a progress line before each part and one at the end.
    variants : tuple of str, optional
        Controller variants to fly (default: all of :data:`heliform.controller.VARIANTS`).
    force : bool
        Make the calls even when the cache folder holds a matching :data:`STAMP` (False: a
        stamped cache is used as it is).

    Returns
    -------
    dict
        ``backend`` ("numba" or "python"), ``seconds`` (wall s taken), ``cache`` (numba's cache
        folder, or None), ``stamped`` (True when the calls were skipped for the stamp).
    """
    from heliform import jit

    if not jit.ENABLED:
        say("warmup: numba is not in use (not installed, or HELIFORM_JIT=0): nothing to compile")
        return {"backend": jit.backend(), "seconds": 0.0, "cache": None, "stamped": False}
    from heliform.controller import VARIANTS

    variants = tuple(variants or VARIANTS)
    cache = os.environ.get("NUMBA_CACHE_DIR")
    want = _stamp(variants)
    if not force and _stamped(cache, want):
        say(f"warmup: kernels already compiled in {cache}")
        return {"backend": "numba", "seconds": 0.0, "cache": cache, "stamped": True}
    from fcs.control.vehicle import LEADER_FIELDS, FollowerController
    from gcs_tools.sim.inprocess import build_graph, build_slots, controller_config, run_inprocess
    from heliform.scenario import load_scenario
    from sitl.fleet import FleetPlant
    from sitl.start_state import initial_states
    from sitl.world import warm_up_plant

    started = time.perf_counter()
    scenario = load_scenario("paper")
    for variant in variants:
        say(f"warmup: kernels of controller {variant} (a first run compiles them: up to minutes; then cached)")
        run_inprocess(scenario, variant, duration_s=0.1)
        solo = FollowerController(controller_config(scenario, variant), scenario.nominal, 0, build_graph(scenario),
                                  build_slots(scenario))
        solo.set_solo(True)
        x = np.zeros(12)
        x[2] = -10.0
        solo.step(0, x, None, np.zeros(LEADER_FIELDS))
    # the reference gains do not adapt, so no flight above reaches the filter bound's adaptive update (theory 5.7)
    from fcs.control.levant import follow_bound

    follow_bound(np.full(3, 50.0), np.full(3, 50.0), np.full(3, 200.0), 0.0)
    say("warmup: the onboard estimator's kernels (IMU sample, filter step, updates, output)")
    from fcs.control.sensing import warm_up_estimator

    warm_up_estimator()
    say("warmup: the world's plant and sensor kernels")
    warm_up_plant(FleetPlant([scenario.true_airframe], initial_states(scenario)[:1], dt=1e-3, ground=True))
    from heliform.sensor_profiles import load_sensor_profile
    from sitl.sensors import SensorSuite

    x = np.zeros(12)
    suite = SensorSuite(load_sensor_profile("rtk"), 0, 2e-3)
    suite.imu(0.0, x, np.zeros(3))
    suite.gnss(0.0, x)
    say("warmup: the in-process sensing of a fleet (its pre-roll and one sample)")
    from gcs_tools.sim.sensing import fleet_sensing

    plant = FleetPlant([scenario.true_airframe] * 2, initial_states(scenario)[:2], dt=1e-3)
    fleet_sensing(load_sensor_profile("rtk"), plant, 1, 2000).step(0, plant)
    seconds = time.perf_counter() - started
    if cache:
        with contextlib.suppress(OSError):  # a read-only cache (a baked image) works, unstamped
            (Path(cache) / STAMP).write_text(json.dumps(want))
    say(f"warmup: kernels ready in {seconds:.1f} s (cache {cache})")
    return {"backend": "numba", "seconds": round(seconds, 3), "cache": cache, "stamped": False}
