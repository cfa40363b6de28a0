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

With a sensor profile other than ``truth`` (``[sensors] profile``, ``heli-fleet sim --sensors``)
the followers fly on estimates: :class:`gcs_tools.sim.sensing.FleetSensing` reads each vehicle's
sensors and updates its estimator at every inner sample before the controllers run, and both a
follower's own state and the neighbour states it shares are the estimates (step 1 and 2 read
``x_hat`` instead of the true ``x``). The profile ``truth`` bypasses the estimators: the run is
bit for bit the one without sensors.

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
from gcs_tools.sim.sensing import FleetSensing, fleet_sensing
from heliform.config import ConfigError
from heliform.controller import ControllerConfig
from heliform.controller_config import load_controller_config
from heliform.scenario import Scenario
from heliform.sensor_profiles import SensorProfile
from heliform.trajectory_spec import parse_trajectory
from sitl.disturbances import disturbance_from_table
from sitl.fleet import FleetPlant
from sitl.start_state import initial_states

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
    x_hat : (K, N, 12) float or None
        The estimates the controllers flew on (None with the ``truth`` profile: the true ``x``).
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
    x_hat: np.ndarray | None = None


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


def run_inprocess(
    scenario: Scenario,
    variant: str = "fmnndo",
    duration_s: float | None = None,
    seed: int | None = None,
    config: ControllerConfig | None = None,
    progress: Callable[[float], None] | None = None,
    x0_perturbation: np.ndarray | None = None,
    sensors: str | SensorProfile | None = None,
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
    sensors : str or SensorProfile, optional
        Sensor profile flown on (default: the scenario's ``[sensors] profile``; ``truth``: the true states).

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
    _check_rates(scenario, config, plant_us)
    disturbance = disturbance_from_table(scenario.root, n, seed, dt)
    x0 = initial_states(scenario) if x0_perturbation is None else initial_states(scenario) + x0_perturbation
    plant = FleetPlant([scenario.true_airframe] * n, x0, dt=dt, disturbance=disturbance)
    buffers = FleetBuffers.allocate(n, config)
    controllers = [FollowerController(config, scenario.nominal, i, graph, slots, buffers) for i in range(n)]
    inner_us, outer_us, _ = config.rates.periods_us()
    sensing = fleet_sensing(sensors or scenario.sensor_profile, plant, seed, inner_us, g=scenario.true_airframe.g_mps2)

    steps = round(duration / dt)
    outer_samples = [k for k in range(steps) if (k * plant_us) % outer_us == 0]
    inner_samples = [k for k in range(steps) if (k * plant_us) % inner_us == 0]
    trace = _Trace.allocate(buffers, n, steps, len(outer_samples), len(inner_samples), observers=variant != "pid")
    tick = _NeighbourTick.allocate(n, config.neighbour_tick == "previous", outer_us * 1e-6)
    start = time.perf_counter()
    x_hat = None if sensing is None else np.empty((len(inner_samples), n, 12))  # the estimates flown on
    _fly(plant, controllers, buffers, trajectory, tick, trace, plant_us, config.rates.periods_us(), steps, progress,
         sensing, x_hat)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(1.0)

    t_axis = np.arange(steps) * dt
    delta, delta_dot = _slot_series(slots, t_axis, n)
    return Recording(
        t=t_axis, x=trace.x, u=trace.u, theta_d=trace.theta_d, theta_ref=trace.theta_ref,
        leader=trajectory.sample(t_axis), delta=delta, delta_dot=delta_dot,
        outer_k=np.array(outer_samples, dtype=int), inner_k=np.array(inner_samples, dtype=int),
        outer_d_hat=trace.out_dhat, outer_fgu=trace.out_fgu,
        inner_d_hat=trace.in_dhat, inner_fgu=trace.in_fgu,
        outer_w_norm=np.sqrt(trace.out_w2), outer_rho=trace.out_rho, inner_w_norm=np.sqrt(trace.in_w2),
        inner_rho=trace.in_rho, graph=graph, limits=_input_limits(scenario), inner_period_s=inner_us * 1e-6,
        outer_period_s=outer_us * 1e-6, wall_s=wall, info=_info(variant, seed, duration, dt, config, sensing, sensors),
        x_hat=None if x_hat is None else _held(x_hat, inner_samples, steps),
    )


def _held(at_inner: np.ndarray, inner_samples: list[int], steps: int) -> np.ndarray:
    """``(steps, ...)``: at every step the row of ``at_inner`` of its last inner sample (step 0 is one)."""
    return at_inner[np.searchsorted(inner_samples, np.arange(steps), side="right") - 1]


def _info(variant: str, seed: int, duration: float, dt: float, config: ControllerConfig,
          sensing: FleetSensing | None, sensors: str | SensorProfile | None) -> dict:
    """``Recording.info``: what was flown, at which rates, on which sensors."""
    if sensing is not None:
        on = sensing.summary()
    else:
        on = {"profile": sensors.name if isinstance(sensors, SensorProfile) else (sensors or "truth")}
    return {"variant": variant, "seed": seed, "duration_s": duration, "plant_dt_s": dt,
            "rates_hz": {"inner": config.rates.inner_hz, "outer": config.rates.outer_hz,
                         "filter": config.rates.filter_hz},
            "sensors": on}


def _check_rates(scenario: Scenario, config: ControllerConfig, plant_us: int) -> None:
    """Every loop period must be a whole number of plant periods (``plant_us``, us): a ConfigError."""
    for name, period in zip(("inner", "outer", "filter"), config.rates.periods_us(), strict=True):
        if period % plant_us:
            raise ConfigError(scenario.root.source, None, f"controller.rates.{name}_hz",
                              f"period {period} us is not a multiple of the plant period {plant_us} us")


@dataclass
class _NeighbourTick:
    """What the followers read at an outer tick, by the ``[neighbours] tick`` rule.

    ``shared (N, NEIGHBOUR_FIELDS)`` and ``leader (LEADER_FIELDS,)`` are this tick's; ``*_prev``
    the previous tick's (``shared_prev2`` the one before); ``shared_in`` and ``leader_in`` what
    the law reads. ``ticks`` counts the outer ticks formed so far.
    """

    previous_rule: bool
    outer_dt: float
    shared: np.ndarray
    leader: np.ndarray
    shared_prev: np.ndarray
    leader_prev: np.ndarray
    shared_in: np.ndarray
    leader_in: np.ndarray
    shared_prev2: np.ndarray
    ticks: int = 0

    @classmethod
    def allocate(cls, n: int, previous_rule: bool, outer_dt: float) -> _NeighbourTick:
        def rows() -> np.ndarray:
            return np.zeros((n, NEIGHBOUR_FIELDS))

        return cls(previous_rule, outer_dt, rows(), np.zeros(LEADER_FIELDS), rows(), np.zeros(LEADER_FIELDS),
                   rows(), np.zeros(LEADER_FIELDS), rows())

    def form(self, trajectory: Trajectory, t_us: int, x: np.ndarray, controllers: list[FollowerController]) -> None:
        """This tick's shared states (positions, velocities of ``x``; each follower's last ``a_cmd``)
        and the leader at ``t_us``; then what the law reads (this tick's, or the previous predicted)."""
        leader_vector(trajectory, t_us * 1e-6, self.leader)
        self.shared[:, 0:6] = x[:, 0:6]
        for i in range(len(controllers)):
            self.shared[i, 6:9] = controllers[i].a_cmd
        if self.previous_rule and self.ticks > 0:
            predict_previous_tick(self.shared_prev, self.shared_prev2 if self.ticks > 1 else None, self.leader_prev,
                                  self.outer_dt, self.shared_in, self.leader_in)
        else:
            self.shared_in[...] = self.shared
            self.leader_in[...] = self.leader

    def advance(self) -> None:
        """After the controllers ran: this tick becomes the previous one."""
        self.shared_prev2[...] = self.shared_prev
        self.shared_prev[...] = self.shared
        self.leader_prev[...] = self.leader
        self.ticks += 1


@dataclass
class _Trace:
    """The preallocated record of one run (the :class:`Recording` arrays) and what it samples.

    ``out_w2`` and ``in_w2`` hold the sums of squares of W_hat (the norms are taken after the run).
    ``views`` are taken from the buffers once, before the run: the held inputs ``(N, 4)``, the outer
    and inner observer estimates and model terms ``(N, 3)`` each, and W_hat of every follower,
    flattened ``(N, -1)`` (outer, inner).
    """

    buffers: FleetBuffers
    observers: bool
    views: tuple[np.ndarray, ...]
    x: np.ndarray
    u: np.ndarray
    theta_d: np.ndarray
    theta_ref: np.ndarray
    out_dhat: np.ndarray
    out_fgu: np.ndarray
    in_dhat: np.ndarray
    in_fgu: np.ndarray
    out_w2: np.ndarray
    out_rho: np.ndarray
    in_w2: np.ndarray
    in_rho: np.ndarray
    ko: int = 0
    ki: int = 0

    @classmethod
    def allocate(cls, buffers: FleetBuffers, n: int, K: int, Ko: int, Ki: int, observers: bool) -> _Trace:
        views = (buffers.u, buffers.outer_work[:, W_DHAT:W_DHAT + 3], buffers.outer_work[:, W_FGU:W_FGU + 3],
                 buffers.inner_work[:, A_DHAT:A_DHAT + 3], buffers.inner_work[:, A_FGU:A_FGU + 3],
                 buffers.outer_W.reshape(n, -1), buffers.inner_W.reshape(n, -1))
        return cls(buffers, observers, views, np.empty((K, n, 12)), np.empty((K, n, 4)), np.empty((Ko, n, 3)),
                   np.empty((Ki, n, 3)), np.zeros((Ko, n, 3)), np.zeros((Ko, n, 3)), np.zeros((Ki, n, 3)),
                   np.zeros((Ki, n, 3)), np.zeros((Ko, n)), np.zeros((Ko, n)), np.zeros((Ko, n)), np.zeros((Ko, n)))

    def record(self, k: int, x: np.ndarray, outer_due: bool, inner_due: bool) -> None:
        """Sample step ``k``: the states ``x`` before it, the inputs, and at outer/inner ticks the loops."""
        b = self.buffers
        u_cmd, outer_d_hat, outer_fgu, inner_d_hat, inner_fgu, outer_W, inner_W = self.views
        self.x[k] = x
        self.u[k] = u_cmd
        if outer_due:
            ko = self.ko
            self.theta_d[ko] = b.theta_d
            if self.observers:
                self.out_dhat[ko] = outer_d_hat
                self.out_fgu[ko] = outer_fgu
                np.einsum("ij,ij->i", outer_W, outer_W, out=self.out_w2[ko])
                self.out_rho[ko] = b.outer_state[:, S_RHO]
                np.einsum("ij,ij->i", inner_W, inner_W, out=self.in_w2[ko])
                self.in_rho[ko] = b.inner_state[:, S_RHO]
            self.ko += 1
        if inner_due:
            self.theta_ref[self.ki] = b.ref[:, :, 0]
            if self.observers:
                self.in_dhat[self.ki] = inner_d_hat
                self.in_fgu[self.ki] = inner_fgu
            self.ki += 1


def _fly(plant: FleetPlant, controllers: list[FollowerController], buffers: FleetBuffers, trajectory: Trajectory,
         tick: _NeighbourTick, trace: _Trace, plant_us: int, periods_us: tuple[int, int, int], steps: int,
         progress: Callable[[float], None] | None, sensing: FleetSensing | None = None,
         x_hat: np.ndarray | None = None) -> None:
    """The loop: ``steps`` plant steps of ``plant_us`` us, the loops due at each (module docstring).

    With ``sensing`` the controllers read its estimates, recorded at each inner sample into ``x_hat (K, N, 12)``.
    """
    inner_us, outer_us, filter_us = periods_us
    neighbour_index = [c.neighbours for c in controllers]
    u_cmd = buffers.u  # every controller holds its input in its row
    x = plant.x
    xs = x if sensing is None else sensing.x_hat  # what the controllers read
    report_every = max(1, steps // 100)
    inner = 0  # inner samples recorded
    for k in range(steps):
        t_us = k * plant_us
        outer_due = t_us % outer_us == 0
        inner_due = t_us % inner_us == 0
        d_now = None  # the disturbance the sensing read now, which the plant's step holds
        if sensing is not None and inner_due:
            d_now = sensing.step(t_us, plant)
        if outer_due:
            tick.form(trajectory, t_us, xs, controllers)
        if outer_due or inner_due or t_us % filter_us == 0:  # otherwise every input is held
            for i in range(len(controllers)):
                nb = tick.shared_in[neighbour_index[i]] if outer_due else None
                controllers[i].step(t_us, xs[i], nb, tick.leader_in)
        if outer_due:
            tick.advance()
        trace.record(k, x, outer_due, inner_due)
        if x_hat is not None and inner_due:
            x_hat[inner] = xs
            inner += 1
        plant.step(u_cmd, d_now)
        if progress is not None and k % report_every == 0:
            progress(k / steps)


def _slot_series(slots: FormationSlots, t_axis: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(K, N, 3)`` formation slots and their rates at the times ``t_axis``."""
    delta = np.empty((len(t_axis), n, 3))
    delta_dot = np.empty((len(t_axis), n, 3))
    for k in range(len(t_axis)):
        d, dd, _ = slots.sample(t_axis[k])
        delta[k] = d
        delta_dot[k] = dd
    return delta, delta_dot


def _input_limits(scenario: Scenario) -> dict[str, tuple[float, float]]:
    """The true airframe's input limits: N for the thrusts, rad for the flapping angles."""
    a = scenario.true_airframe
    return {
        "T_M_N": (a.T_M_min_N, a.T_M_max_N),
        "T_T_N": (a.T_T_min_N, a.T_T_max_N),
        "a_rad": (-a.a_max_rad, a.a_max_rad),
        "b_rad": (-a.b_max_rad, a.b_max_rad),
    }
