"""The world's record of true states (``world_record.npz`` of ``heli-sitl serve --record``) as a :class:`Recording`.

The record is the ``.npz`` of a world that exited cleanly, or the raw stream a killed world
left (``world_record.stream``, :mod:`sitl.world_record`: all but its last simulated second);
:func:`load_world_record` reads either, and :func:`record_kept` says how much there is.

The metrics of a fleet run come from it, computed exactly as for an in-process run
(:mod:`gcs_tools.sim.metrics`); the controller's internals (observer estimates, commanded
attitude) live in the flight controllers, so those fields are ``None``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fcs.control.graph import CommGraph
from fcs.control.trajectory import trajectory_from_spec
from gcs_tools.sim.inprocess import Recording, build_slots, controller_config
from heliform.fleet import Fleet
from heliform.trajectory_spec import parse_trajectory
from sitl.world_record import read_record, stream_path

__all__ = ["load_world_record", "record_exists", "record_kept", "recording_from_world", "stream_path"]


def load_world_record(record_path: Path) -> dict[str, np.ndarray]:
    """The world's record at ``record_path`` (its ``.npz``, or the stream a killed world left):
    ``t``, ``x``, ``u``, ``on_ground``, ``system_ids``, ``dt_s`` and ``complete``
    (:func:`sitl.world_record.read_record`)."""
    return read_record(record_path)


def record_exists(record_path: Path) -> bool:
    """Whether the world left a record at ``record_path``: its ``.npz`` or its stream."""
    return Path(record_path).exists() or stream_path(record_path).exists()


def record_kept(data: dict[str, np.ndarray]) -> dict:
    """How much of the run a record (:func:`load_world_record`) kept, for the report:
    ``complete`` (False: the stream of a killed world), ``samples`` and ``kept_s`` (the
    simulated time of the last sample, s; None for none)."""
    t = data["t"]
    return {"complete": bool(data["complete"]), "samples": len(t),
            "kept_s": float(t[-1]) if len(t) else None}


def recording_from_world(fleet: Fleet, record_path: Path | dict[str, np.ndarray]) -> Recording:
    """A :class:`Recording` of the true states and inputs the world recorded (no controller internals).

    ``record_path``: the record's path (:func:`load_world_record`), or a record read already.
    """
    data = record_path if isinstance(record_path, dict) else load_world_record(record_path)
    t, x, u = data["t"], data["x"], data["u"]
    scenario = fleet.scenario
    slots = build_slots(scenario)
    delta = np.empty_like(x[:, :, 0:3])
    delta_dot = np.empty_like(delta)
    for k in range(len(t)):
        d, dd, _ = slots.sample(float(t[k]))
        delta[k], delta_dot[k] = d, dd
    config = controller_config(scenario, "fmnndo")
    inner_us, outer_us, _ = config.rates.periods_us()
    t_us = np.round(t * 1e6).astype(np.int64)
    airframe = scenario.true_airframe
    return Recording(
        t=t, x=x, u=u, theta_d=None, theta_ref=None,
        leader=trajectory_from_spec(parse_trajectory(scenario.table("leader"))).sample(t),
        delta=delta, delta_dot=delta_dot,
        outer_k=np.flatnonzero(t_us % outer_us == 0), inner_k=np.flatnonzero(t_us % inner_us == 0),
        outer_d_hat=None, outer_fgu=None, inner_d_hat=None, inner_fgu=None,
        outer_w_norm=None, outer_rho=None, inner_w_norm=None, inner_rho=None,
        graph=CommGraph(scenario.adjacency, scenario.leader_links),
        limits={"T_M_N": (airframe.T_M_min_N, airframe.T_M_max_N), "T_T_N": (airframe.T_T_min_N, airframe.T_T_max_N),
                "a_rad": (-airframe.a_max_rad, airframe.a_max_rad), "b_rad": (-airframe.b_max_rad, airframe.b_max_rad)},
        inner_period_s=inner_us * 1e-6, outer_period_s=outer_us * 1e-6,
        info={"plant_dt_s": float(t[1] - t[0]) if len(t) > 1 else 1e-3},
    )
