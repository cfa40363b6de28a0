"""``heli-fleet warmup``: compile every numba kernel once, before anything waits on them.

numba compiles a kernel at its first call and keeps it in an on-disk cache
(:mod:`heliform.jit`). On a fresh clone that first call takes seconds per kernel, minutes on a
loaded machine; in a fleet it would happen in every process at once, while the world and the
ground station wait. :func:`warm_up_kernels` makes those first calls here, in one process, so
that every later process loads the kernels from the cache: a short in-process flight of each
controller variant (plant, disturbances, laws, observers, formation: what ``heli-fleet sim`` and
``heli-fcs`` run), one step of a controller on its own (solo, as ``heli-fcs``'s warm-up does) and
the onboard estimator's predict and update (:func:`fcs.control.estimator.warm_up_estimator`) and the world's plant
warm-up (:func:`sitl.world.warm_up_plant`). A fleet launch
(:func:`gcs_tools.missions.flight.run_mission_fleet`, ``heli-fleet up``) calls it first; with the
cache warm it costs the time to load the kernels.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

__all__ = ["warm_up_kernels"]


def warm_up_kernels(say: Callable[[str], None] = print, variants: tuple[str, ...] | None = None) -> dict:
    """Call every kernel once (compiling it, or loading it from numba's cache).

    Parameters
    ----------
    say : callable
        Receives a progress line before each part and one at the end.
    variants : tuple of str, optional
        Controller variants to fly (default: all of :data:`heliform.controller.VARIANTS`).

    Returns
    -------
    dict
        ``backend`` ("numba" or "python"), ``seconds`` (wall s taken), ``cache`` (numba's cache
        folder, or None).
    """
    import os

    from heliform import jit

    if not jit.ENABLED:
        say("warmup: numba is not in use (not installed, or HELIFORM_JIT=0): nothing to compile")
        return {"backend": jit.backend(), "seconds": 0.0, "cache": None}
    from fcs.control.vehicle import LEADER_FIELDS, FollowerController
    from gcs_tools.sim.inprocess import build_graph, build_slots, controller_config, run_inprocess
    from heliform.controller import VARIANTS
    from heliform.scenario import load_scenario
    from sitl.fleet import FleetPlant
    from sitl.start_state import initial_states
    from sitl.world import warm_up_plant

    started = time.perf_counter()
    scenario = load_scenario("paper")
    for variant in variants or VARIANTS:
        say(f"warmup: kernels of controller {variant} (a first run compiles them: up to minutes; then cached)")
        run_inprocess(scenario, variant, duration_s=0.1)
        solo = FollowerController(controller_config(scenario, variant), scenario.nominal, 0, build_graph(scenario),
                                  build_slots(scenario))
        solo.set_solo(True)
        x = np.zeros(12)
        x[2] = -10.0
        solo.step(0, x, None, np.zeros(LEADER_FIELDS))
    say("warmup: the onboard estimator's kernels (predict, update)")
    from fcs.control.estimator import warm_up_estimator

    warm_up_estimator()
    say("warmup: the world's plant kernels")
    warm_up_plant(FleetPlant([scenario.true_airframe], initial_states(scenario)[:1], dt=1e-3, ground=True))
    seconds = time.perf_counter() - started
    cache = os.environ.get("NUMBA_CACHE_DIR")
    say(f"warmup: kernels ready in {seconds:.1f} s (cache {cache})")
    return {"backend": "numba", "seconds": round(seconds, 3), "cache": cache}
