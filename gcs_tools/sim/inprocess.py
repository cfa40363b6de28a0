"""The in-process fleet simulation: leader, followers and plant in one loop.

The runner is the one place where the plant (``sitl``) and the controllers (``fcs.control``)
meet without a link. Per plant step k (time ``t_us = k * plant_period_us``):

1. at an outer tick, the neighbour states every follower may read are formed by the
   ``[neighbours] tick`` rule (docs/neighbours.md section 3), exactly as a SITL fleet shares
   them (positions and velocities of the tick, commanded accelerations of the previous outer
   sample). ``same`` (the default): this step's, and the leader sampled now. ``previous``:
   those shared at the previous outer tick, predicted over one outer period
   (:mod:`fcs.control.prediction`), and likewise the leader's. The first outer tick has no
   previous one and uses its own instant under both rules;
2. each follower's :class:`fcs.control.vehicle.FollowerController` runs the loops due at
   ``t_us`` and returns its held input;
3. the plant takes one RK4 step.

Everything is recorded in preallocated arrays; :mod:`gcs_tools.sim.metrics` turns them into
the report's numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fcs.control.attitude import A_DHAT, A_FGU
from fcs.control.fmnndo import S_RHO
from fcs.control.formation import W_DHAT, W_FGU
from fcs.control.graph import CommGraph, GraphError
from fcs.control.offsets import FormationSlots, Reshape
from fcs.control.prediction import predict_previous_tick
from fcs.control.trajectory import Trajectory, trajectory_from_spec
from fcs.control.vehicle import LEADER_FIELDS, NEIGHBOUR_FIELDS, FleetBuffers, FollowerController
from heliform.config import ConfigError
from heliform.controller import ControllerConfig
from heliform.controller_config import load_controller_config
from heliform.scenario import Scenario
from heliform.trajectory_spec import parse_trajectory
from sitl.disturbances import disturbance_from_table
from sitl.fleet import FleetPlant

__all__ = ["Recording", "build_graph", "run_inprocess"]


@dataclass
class Recording:
    """Everything one run recorded.

    Attributes
    ----------
    t : (K,) float
        Plant sample times, s.
    x : (K, N, 12) float
        True states at each sample (before the step).
    u : (K, N, 4) float
        Inputs commanded at each sample.
    theta_d : (Ko, N, 3) float
        Raw attitude command (outer-loop output) at the outer samples, rad.
    theta_ref : (Ki, N, 3) float
        Filtered attitude command z0 used by the inner samples, rad.
    leader : (K, 9) float
        Leader p, v, a.
    delta, delta_dot : (K, N, 3) float
        Formation slots and their rate.
    outer_k, inner_k : (Ko,), (Ki,) int
        Sample indices of the outer and inner observer samples.
    outer_d_hat, outer_fgu : (Ko, N, 3) float
        Outer estimate of Delta_i and its model term c_i (u_i + g e3).
    inner_d_hat, inner_fgu : (Ki, N, 3) float
        Inner estimate of D_Theta and its model term f_Theta + G tau.
    outer_w_norm, outer_rho, inner_w_norm, inner_rho : (Ko, N) float
        Adaptive parameters |W_hat|_F and rho_hat (sampled at the outer rate).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    theta_d: np.ndarray
    theta_ref: np.ndarray
    leader: np.ndarray
    delta: np.ndarray
    delta_dot: np.ndarray
    outer_k: np.ndarray
    inner_k: np.ndarray
    outer_d_hat: np.ndarray
    outer_fgu: np.ndarray
    inner_d_hat: np.ndarray
    inner_fgu: np.ndarray
    outer_w_norm: np.ndarray
    outer_rho: np.ndarray
    inner_w_norm: np.ndarray
    inner_rho: np.ndarray
    graph: CommGraph
    limits: dict[str, tuple[float, float]]
    inner_period_s: float
    outer_period_s: float
    wall_s: float = 0.0
    info: dict = field(default_factory=dict)


def build_graph(scenario: Scenario) -> CommGraph:
    """The scenario's graph, validated; an unreachable follower is a ConfigError at ``[graph]``."""
    try:
        return CommGraph(scenario.adjacency, scenario.leader_links)
    except GraphError as exc:
        raise ConfigError(scenario.root.source, scenario.root.line("graph"), "graph", str(exc)) from None


def build_slots(scenario: Scenario) -> FormationSlots:
    """The scenario's formation slots over time."""
    return FormationSlots(
        scenario.slots_ned_m, [Reshape(r.start_s, r.duration_s, r.slots_ned_m) for r in scenario.reshapes]
    )


def controller_config(scenario: Scenario, variant: str) -> ControllerConfig:
    """Reference gains with the scenario's ``[controller]`` overrides, for ``variant``."""
    override = scenario.table("controller") if "controller" in scenario.root else None
    return load_controller_config(override, variant=variant)


def leader_vector(trajectory: Trajectory, t: float, out: np.ndarray) -> np.ndarray:
    """Fill ``out (LEADER_FIELDS,)`` with the leader's p, v, a and heading at t."""
    out[0:9] = trajectory.sample(t)
    out[9] = trajectory.heading(t)
    return out


def initial_states(scenario: Scenario, trajectory: Trajectory) -> np.ndarray:
    """``(N, 12)`` initial states: leader start + slot + the scenario's offset; at rest, level."""
    x0 = np.zeros((scenario.n, 12))
    p0 = trajectory.sample(0.0)[0:3]
    x0[:, 0:3] = p0 + scenario.slots_ned_m + scenario.initial_offsets_ned_m
    return x0


def run_inprocess(
    scenario: Scenario,
    variant: str = "fmnndo",
    duration_s: float | None = None,
    seed: int | None = None,
    config: ControllerConfig | None = None,
    progress: Callable[[float], None] | None = None,
    x0_perturbation: np.ndarray | None = None,
) -> Recording:
    """Fly a scenario in one process and record it.

    Parameters
    ----------
    scenario : Scenario
        What to fly.
    variant : str
        Controller variant: ``fmnndo``, ``no-observer``, ``no-nn`` or ``pid``.
    duration_s : float, optional
        Simulated time, s (default: the scenario's).
    seed : int, optional
        Seed of the stochastic disturbances (default: the scenario's).
    config : ControllerConfig, optional
        Controller parameters (default: reference + the scenario's overrides).
    progress : callable, optional
        Called with the fraction done (0..1) about 100 times.
    x0_perturbation : (N, 12) float, optional
        Added to the initial states (for sensitivity studies).

    Returns
    -------
    Recording
    """
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    seed = scenario.seed if seed is None else int(seed)
    config = config or controller_config(scenario, variant)
    graph = build_graph(scenario)
    slots = build_slots(scenario)
    trajectory = trajectory_from_spec(parse_trajectory(scenario.table("leader")))
    n = scenario.n
    plant_us = round(1e6 / scenario.plant_rate_hz)
    dt = plant_us * 1e-6
    for name, period in zip(("inner", "outer", "filter"), config.rates.periods_us(), strict=True):
        if period % plant_us:
            raise ConfigError(scenario.root.source, None, f"controller.rates.{name}_hz",
                              f"period {period} us is not a multiple of the plant period {plant_us} us")
    disturbance = disturbance_from_table(scenario.root, n, seed, dt)
    x0 = initial_states(scenario, trajectory)
    if x0_perturbation is not None:
        x0 = x0 + x0_perturbation
    plant = FleetPlant([scenario.true_airframe] * n, x0, dt=dt, disturbance=disturbance)
    buffers = FleetBuffers.allocate(n, config)
    controllers = [FollowerController(config, scenario.nominal, i, graph, slots, buffers) for i in range(n)]
    neighbour_index = [c.neighbours for c in controllers]

    steps = round(duration / dt)
    inner_us, outer_us, filter_us = config.rates.periods_us()
    outer_samples = [k for k in range(steps) if (k * plant_us) % outer_us == 0]
    inner_samples = [k for k in range(steps) if (k * plant_us) % inner_us == 0]
    K, Ko, Ki = steps, len(outer_samples), len(inner_samples)
    rec_x = np.empty((K, n, 12))
    rec_u = np.empty((K, n, 4))
    rec_theta_d = np.empty((Ko, n, 3))
    rec_theta_ref = np.empty((Ki, n, 3))
    out_dhat = np.zeros((Ko, n, 3))
    out_fgu = np.zeros((Ko, n, 3))
    in_dhat = np.zeros((Ki, n, 3))
    in_fgu = np.zeros((Ki, n, 3))
    out_w2 = np.zeros((Ko, n))  # sum of squares of W_hat (its norm is taken after the run)
    out_rho = np.zeros((Ko, n))
    in_w2 = np.zeros((Ko, n))
    in_rho = np.zeros((Ko, n))

    shared = np.zeros((n, NEIGHBOUR_FIELDS))  # what the followers share at this outer tick
    leader = np.zeros(LEADER_FIELDS)
    previous_rule = config.neighbour_tick == "previous"
    outer_dt = outer_us * 1e-6
    shared_prev = np.zeros((n, NEIGHBOUR_FIELDS))  # shared at the previous outer tick
    leader_prev = np.zeros(LEADER_FIELDS)
    shared_in = np.zeros((n, NEIGHBOUR_FIELDS))  # what the law reads at this outer tick
    leader_in = np.zeros(LEADER_FIELDS)
    shared_prev2 = np.zeros((n, NEIGHBOUR_FIELDS))  # and at the one before
    u_cmd = buffers.u  # every controller holds its input in its row
    x = plant.x
    observers = variant != "pid"
    outer_d_hat = buffers.outer_work[:, W_DHAT:W_DHAT + 3]
    outer_fgu = buffers.outer_work[:, W_FGU:W_FGU + 3]
    inner_d_hat = buffers.inner_work[:, A_DHAT:A_DHAT + 3]
    inner_fgu = buffers.inner_work[:, A_FGU:A_FGU + 3]
    outer_W = buffers.outer_W.reshape(n, -1)  # views: W_hat of every follower, flattened
    inner_W = buffers.inner_W.reshape(n, -1)
    report_every = max(1, steps // 100)
    ko = ki = 0
    start = time.perf_counter()
    for k in range(steps):
        t_us = k * plant_us
        outer_due = t_us % outer_us == 0
        inner_due = t_us % inner_us == 0
        if outer_due:
            leader_vector(trajectory, t_us * 1e-6, leader)
            shared[:, 0:6] = x[:, 0:6]
            for i in range(n):
                shared[i, 6:9] = controllers[i].a_cmd
            if previous_rule and ko > 0:
                predict_previous_tick(shared_prev, shared_prev2 if ko > 1 else None, leader_prev, outer_dt,
                                      shared_in, leader_in)
            else:
                shared_in[...] = shared
                leader_in[...] = leader
        if outer_due or inner_due or t_us % filter_us == 0:  # otherwise every input is held
            for i in range(n):
                nb = shared_in[neighbour_index[i]] if outer_due else None
                controllers[i].step(t_us, x[i], nb, leader_in)
        if outer_due:
            shared_prev2[...] = shared_prev
            shared_prev[...] = shared
            leader_prev[...] = leader
        rec_x[k] = x
        rec_u[k] = u_cmd
        if outer_due:
            rec_theta_d[ko] = buffers.theta_d
            if observers:
                out_dhat[ko] = outer_d_hat
                out_fgu[ko] = outer_fgu
                np.einsum("ij,ij->i", outer_W, outer_W, out=out_w2[ko])
                out_rho[ko] = buffers.outer_state[:, S_RHO]
                np.einsum("ij,ij->i", inner_W, inner_W, out=in_w2[ko])
                in_rho[ko] = buffers.inner_state[:, S_RHO]
            ko += 1
        if inner_due:
            rec_theta_ref[ki] = buffers.ref[:, :, 0]
            if observers:
                in_dhat[ki] = inner_d_hat
                in_fgu[ki] = inner_fgu
            ki += 1
        plant.step(u_cmd)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(1.0)

    t_axis = np.arange(K) * dt
    rec_leader = trajectory.sample(t_axis)
    delta = np.empty((K, n, 3))
    delta_dot = np.empty((K, n, 3))
    for k in range(K):
        d, dd, _ = slots.sample(t_axis[k])
        delta[k] = d
        delta_dot[k] = dd
    a = scenario.true_airframe
    limits = {
        "T_M_N": (a.T_M_min_N, a.T_M_max_N),
        "T_T_N": (a.T_T_min_N, a.T_T_max_N),
        "a_rad": (-a.a_max_rad, a.a_max_rad),
        "b_rad": (-a.b_max_rad, a.b_max_rad),
    }
    return Recording(
        t=t_axis, x=rec_x, u=rec_u, theta_d=rec_theta_d, theta_ref=rec_theta_ref, leader=rec_leader,
        delta=delta, delta_dot=delta_dot,
        outer_k=np.array(outer_samples, dtype=int), inner_k=np.array(inner_samples, dtype=int),
        outer_d_hat=out_dhat, outer_fgu=out_fgu,
        inner_d_hat=in_dhat, inner_fgu=in_fgu,
        outer_w_norm=np.sqrt(out_w2), outer_rho=out_rho, inner_w_norm=np.sqrt(in_w2), inner_rho=in_rho,
        graph=graph, limits=limits, inner_period_s=inner_us * 1e-6, outer_period_s=outer_us * 1e-6, wall_s=wall,
        info={"variant": variant, "seed": seed, "duration_s": duration, "plant_dt_s": dt,
              "rates_hz": {"inner": config.rates.inner_hz, "outer": config.rates.outer_hz,
                           "filter": config.rates.filter_hz}},
    )
