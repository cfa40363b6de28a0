"""Where a fleet starts: the followers' initial states, shared by every runner.

The world (:mod:`sitl.world`) and the in-process runner (:mod:`gcs_tools.sim.inprocess`) start
their plants from :func:`initial_states`, so a SITL run and an in-process run begin bit for bit
alike. Pure numpy: the leader's start comes from the scenario's ``[leader]`` table, not from the
controller package's trajectories (the plant does not import ``fcs``).
"""

from __future__ import annotations

import numpy as np

from heliform.scenario import Scenario

__all__ = ["START_MODES", "initial_states", "leader_start_ned"]

#: ``scenario``: airborne where the scenario starts; ``ground``: the same place, on the ground.
START_MODES = ("scenario", "ground")


def leader_start_ned(scenario: Scenario) -> np.ndarray:
    """The leader's position at t = 0, m, NED, from the scenario's ``[leader]`` table.

    The plant does not import the controller package, where the trajectories live
    (``fcs.control.trajectory``); their start points are simple (``arc`` and ``figure8``
    start at ``[0, 0, z0_m]``, ``hover`` at ``position_ned_m``), and a test checks this against
    the trajectories themselves for every shipped scenario.
    """
    t = scenario.table("leader")
    kind = t.string("type", choices=("arc", "figure8", "hover"))
    if kind == "hover":
        return np.array(t.vector("position_ned_m", 3, default=[0.0, 0.0, -10.0]))
    return np.array([0.0, 0.0, t.number("z0_m", -10.0)])


def initial_states(scenario: Scenario, start: str = "scenario") -> np.ndarray:
    """``(N, 12)`` initial states of the followers.

    Parameters
    ----------
    scenario : Scenario
    start : {"scenario", "ground"}
        ``scenario``: leader start + slot + the scenario's initial offset, at rest and level;
        ``ground``: the same north and east, ``z = 0``, at rest and level (an idle fleet on the
        ground).

    Returns
    -------
    (N, 12) float
        Per follower: position NED (m), velocity NED (m/s), Euler angles (rad), body rates (rad/s).
    """
    if start not in START_MODES:
        raise ValueError(f"start = {start!r}: expected one of {START_MODES}")
    x0 = np.zeros((scenario.n, 12))
    x0[:, 0:3] = leader_start_ned(scenario) + scenario.slots_ned_m + scenario.initial_offsets_ned_m
    if start == "ground":
        x0[:, 2] = 0.0
    return x0
