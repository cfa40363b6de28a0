"""One follower's multi-rate controller: the object both heli-fcs and the in-process runner step.

Per plant sample at integer time ``t_us``, :meth:`FollowerController.step` runs whichever
loops are due (their periods divide ``t_us``), in the order of theory 11:

1. outer (formation law + outer FMNNDO) -> T_M, phi_d, theta_d       every outer period
2. filter (Levant) on Theta_d = [phi_d, theta_d, psi_d]              every filter period
3. inner (attitude NFTSM + inner FMNNDO + allocation) -> a, b, T_T   every inner period

and returns the held input ``u = [T_M (N), T_T (N), a (rad), b (rad)]``. Time is an
argument, never read from a clock, so the same object runs under lockstep or wall time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcs.control.attitude import N_WORK as N_INNER_WORK
from fcs.control.attitude import AttitudeController
from fcs.control.buffers import buffer
from fcs.control.fmnndo import N_STATE, S_ADAPT
from fcs.control.formation import N_WORK as N_OUTER_WORK
from fcs.control.formation import FormationLaw
from fcs.control.graph import CommGraph
from fcs.control.levant import LevantFilter, follow_bound
from fcs.control.offsets import FormationSlots
from fcs.control.pid import N_QWORK, N_RWORK, PidAttitude, PidFormation
from heliform.airframe import Airframe
from heliform.controller import ControllerConfig

__all__ = ["LEADER_FIELDS", "NEIGHBOUR_FIELDS", "FleetBuffers", "FollowerController"]

#: A neighbour's shared state: p_ned (3), v_ned (3), commanded acceleration (3).
NEIGHBOUR_FIELDS = 9
#: The leader's shared state: p_ned (3), v_ned (3), a_ned (3), heading (1).
LEADER_FIELDS = 10


@dataclass
class FleetBuffers:
    """Fleet-wide arrays whose rows hold each follower's controller state (caller-owned buffers).

    Attributes
    ----------
    u : (n, 4) float
        Held inputs [T_M, T_T, a, b].
    theta_d : (n, 3) float
        Raw attitude commands, rad.
    ref : (n, 3, 3) float
        Filter outputs per axis (value, rate, acceleration).
    outer_work, inner_work : (n, ...) float
        Work vectors of the outer and inner loops (layouts of ``formation``/``attitude``, or
        of ``pid`` for the PID variant).
    outer_state, inner_state : (n, N_STATE) float
        Packed observer states (unused by PID).
    outer_W, inner_W : (n, nodes, 3) float
        NN weights (unused by PID).
    """

    u: np.ndarray
    theta_d: np.ndarray
    ref: np.ndarray
    outer_work: np.ndarray
    inner_work: np.ndarray
    outer_state: np.ndarray
    inner_state: np.ndarray
    outer_W: np.ndarray
    inner_W: np.ndarray

    @classmethod
    def allocate(cls, n: int, config: ControllerConfig) -> FleetBuffers:
        """Zeroed buffers for n followers flying ``config``."""
        pid = config.variant == "pid"
        return cls(
            u=np.zeros((n, 4)),
            theta_d=np.zeros((n, 3)),
            ref=np.zeros((n, 3, 3)),
            outer_work=np.zeros((n, N_QWORK if pid else N_OUTER_WORK)),
            inner_work=np.zeros((n, N_RWORK if pid else N_INNER_WORK)),
            outer_state=np.zeros((n, N_STATE)),
            inner_state=np.zeros((n, N_STATE)),
            outer_W=np.zeros((n, config.outer_rbf.nodes, 3)),
            inner_W=np.zeros((n, config.inner_rbf.nodes, 3)),
        )


class FollowerController:
    """The complete controller of follower ``index`` (0-based).

    Parameters
    ----------
    config : ControllerConfig
        Gains, rates and variant.
    nominal : Airframe
        The controller's model of the helicopter.
    index : int
        This follower's index in the graph and the slots.
    graph : CommGraph
        Communication graph (only row ``index`` is used).
    slots : FormationSlots
        Offsets of all followers over time.
    buffers : FleetBuffers, optional
        Fleet-wide arrays to keep this follower's state in (row ``index``); by default the
        controller allocates its own.

    Attributes
    ----------
    u : (4,) float
        Held input [T_M, T_T, a, b].
    theta_d : (3,) float
        Latest raw attitude command [phi_d, theta_d, psi_d], rad.
    ref : (3, 3) float
        Latest filter output per axis (value, rate, acceleration).
    a_cmd : (3,) float
        Commanded acceleration ``u_i + g e3`` (m/s^2, NED), shared with neighbours.
    """

    def __init__(
        self,
        config: ControllerConfig,
        nominal: Airframe,
        index: int,
        graph: CommGraph,
        slots: FormationSlots,
        buffers: FleetBuffers | None = None,
    ) -> None:
        self.config = config
        self.index = index
        self.slots = slots
        self.g = nominal.g_mps2
        self.inner_us, self.outer_us, self.filter_us = config.rates.periods_us()

        def row(name: str) -> np.ndarray | None:
            """This follower's row of a fleet buffer, or None: the block allocates its own."""
            return None if buffers is None else getattr(buffers, name)[index]

        if config.variant == "pid":
            self.outer: FormationLaw | PidFormation = PidFormation(config, nominal.mass_kg, self.g, row("outer_work"))
            self.inner: AttitudeController | PidAttitude = PidAttitude(config, nominal, row("inner_work"))
        else:
            self.outer = FormationLaw(
                config, nominal.mass_kg, self.g, row("outer_work"), row("outer_state"), row("outer_W")
            )
            self.inner = AttitudeController(config, nominal, row("inner_work"), row("inner_state"), row("inner_W"))
        self.filter = LevantFilter(
            config.filter_L_array(), self.filter_us * 1e-6, angle_axes=[1.0, 1.0, 1.0], out=row("ref")
        )
        # With an adaptive outer observer the filter bound follows its gain scale (theory 5.7):
        # a larger switching gain makes a faster attitude command, which a static L cannot follow.
        self._follow = config.filter_follows_gain and config.variant != "pid"
        if self._follow:
            self._L_low = config.filter_L_array()
            self._L_high = config.filter_scale_max * self._L_low
            self._scale_span = config.outer_observer.adapt_max - 1.0
        self.set_graph(graph)
        self.solo = False
        self._no_nb = np.zeros((0, NEIGHBOUR_FIELDS))
        self._no_idx = np.zeros(0, dtype=np.int64)
        self._no_w = np.zeros(0)
        self._solo_leader = np.zeros(LEADER_FIELDS)
        self.u = buffer(row("u"), (4,))
        self.u[0] = nominal.mass_kg * self.g
        self.theta_d = buffer(row("theta_d"), (3,))
        self.ref = self.filter.out
        self.a_cmd = np.zeros(3)

    def set_solo(self, solo: bool) -> None:
        """Fly the vehicle's own reference (``leader`` argument of :meth:`step`) with no neighbours.

        Used by the TAKEOFF, HOLD and LAND modes: the formation law with c_i = 1 and the
        reference as its leader is an NFTSM position controller with its FMNNDO.
        """
        self.solo = solo

    def set_graph(self, graph: CommGraph) -> None:
        """Use row ``index`` of a (new) graph: in-neighbours, their weights and the leader weight."""
        if graph.n != self.slots.n:
            raise ValueError(f"graph has {graph.n} followers, slots have {self.slots.n}")
        self.neighbours = graph.in_neighbours(self.index)
        self.nb_w = np.ascontiguousarray(graph.adjacency[self.index, self.neighbours], dtype=float)
        self.a_i0 = float(graph.leader[self.index])
        self.c_i = float(self.nb_w.sum()) + self.a_i0  # the law's degree term, fixed with the graph

    def due(self, t_us: int) -> tuple[bool, bool, bool]:
        """Which of (outer, filter, inner) run at ``t_us``."""
        return t_us % self.outer_us == 0, t_us % self.filter_us == 0, t_us % self.inner_us == 0

    def outer_due(self, t_us: int) -> bool:
        """True when the outer loop (which needs neighbour states) runs at ``t_us``."""
        return t_us % self.outer_us == 0

    def step(self, t_us: int, x, neighbours=None, leader=None) -> np.ndarray:
        """Advance the controller to sample ``t_us`` and return the input to hold.

        Parameters
        ----------
        t_us : int
            Sample time, microseconds (simulated in lockstep, wall clock in real time).
        x : (12,) float
            Own state [p_ned, v_ned, euler, omega_b].
        neighbours : (k, NEIGHBOUR_FIELDS) float, optional
            In-neighbours' shared states, in the order of ``self.neighbours``; required
            when the outer loop is due (ignored in solo mode).
        leader : (LEADER_FIELDS,) float, optional
            Leader state; required when the outer loop is due. In solo mode
            (:meth:`set_solo`): the vehicle's own reference p, v, a and heading.

        Returns
        -------
        (4,) float
            [T_M (N), T_T (N), a (rad), b (rad)] (internal buffer).
        """
        run_outer, run_filter, run_inner = self.due(t_us)
        if run_outer:
            if leader is None or (neighbours is None and not self.solo):
                raise ValueError("the outer loop is due: neighbour and leader states are required")
            self._outer(t_us * 1e-6, x, neighbours, leader)
        if run_filter:
            if self._follow:
                excess = self.outer.observer.state[S_ADAPT]
                follow_bound(self.filter.L, self._L_low, self._L_high, excess / self._scale_span)
            self.filter.step(self.theta_d)
        if run_inner:
            ua = self.inner.step(x[6:9], x[9:12], self.ref, self.u[0], self.u[1])
            self.u[1], self.u[2], self.u[3] = ua[2], ua[0], ua[1]
        return self.u

    def _outer(self, t: float, x, neighbours, leader) -> None:
        delta, delta_dot, delta_ddot = self.slots.sample(t)
        psi_d = float(leader[9])
        if self.solo:  # the reference is this vehicle's own: the law subtracts the slot, so take it off too
            ref = self._solo_leader
            ref[:] = leader
            ref[0:3] -= delta[self.index]
            ref[3:6] -= delta_dot[self.index]
            ref[6:9] -= delta_ddot[self.index]
            cmd = self.outer.step(
                x, self.index, delta, delta_dot, delta_ddot, self._no_nb, self._no_idx, self._no_w, 1.0, ref, psi_d,
                c_i=1.0,
            )
        else:
            cmd = self.outer.step(
                x, self.index, delta, delta_dot, delta_ddot, neighbours, self.neighbours, self.nb_w, self.a_i0,
                leader, psi_d, c_i=self.c_i,
            )
        self.u[0] = cmd[0]
        self.theta_d[0], self.theta_d[1], self.theta_d[2] = cmd[1], cmd[2], psi_d
        self.a_cmd[:] = self.outer.u
        self.a_cmd[2] += self.g
