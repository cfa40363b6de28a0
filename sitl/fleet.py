"""The plant of a fleet: N helicopters on one simulated clock.

:class:`FleetPlant` owns the true states, the actuators and the disturbance, and advances all
vehicles together by fixed RK4 steps (theory 9.2: 1 ms). Per step: actuators -> disturbance sample
at the current time and state -> one RK4 step with inputs and disturbance held -> the ground
contact (optional, :mod:`sitl.ground`) -> ``t += dt``.
Pure computation: no clock, no sockets; whoever calls :meth:`FleetPlant.step` owns time.
"""

from __future__ import annotations

import warnings

import numpy as np

from heliform.airframe import P_DRAG, Airframe
from sitl.actuators import Actuators
from sitl.disturbances import Disturbance, DisturbanceSample
from sitl.ground import ground_contact
from sitl.model import N_STATES, derivative, rk4_step_fleet, rk4_work
from sitl.trim import hover_trim

__all__ = ["FleetPlant"]


class FleetPlant:
    """N vehicles, their actuators and their disturbance, stepped together.

    Parameters
    ----------
    airframes : list of Airframe
        The true airframe of each vehicle (N of them).
    x0 : (N, 12) float
        Initial states ``[p_ned m, v_ned m/s, euler rad, omega_b rad/s]``.
    dt : float
        Integration step, s.
    disturbance : Disturbance, optional
        External disturbance; None for none. Wind acts through drag only: a wind-making
        disturbance on airframes without drag raises a warning.
    t0 : float
        Initial time, s.
    u0 : (N, 4) float, optional
        Inputs assumed applied before ``t0`` (fills the servo delay line and the slew and lag
        states); defaults to each airframe's hover trim.
    ground : bool
        Apply the ground contact of :mod:`sitl.ground` (flat ground at ``z_ned = 0``) after every
        step and once at construction. False (the default) leaves the fleet in free flight.

    Attributes
    ----------
    t : float
        Current time, s (``t0 + k dt`` after k steps).
    x : (N, 12) float
        Current states; updated in place (keep the reference, do not write to it).
    u_applied : (N, 4) float
        Inputs applied during the last step, ``[T_M N, T_T N, a rad, b rad]``.
    last_disturbance : DisturbanceSample
        The disturbance held during the last step (zeros before the first).
    prm : (N, N_PARAMS) float
        Airframe vectors.
    steps : int
        Number of steps taken.
    on_ground : (N,) bool
        Vehicles in contact with the ground after the last step (all False without ``ground``).
    touched : (N,) bool
        Vehicles in contact at some step since the caller last cleared it (the world's IMUs,
        :mod:`sitl.contact_motion`).
    """

    def __init__(
        self,
        airframes: list[Airframe],
        x0: np.ndarray,
        dt: float = 1e-3,
        disturbance: Disturbance | None = None,
        t0: float = 0.0,
        u0: np.ndarray | None = None,
        ground: bool = False,
    ) -> None:
        self.airframes = list(airframes)
        n = len(self.airframes)
        x0 = np.array(x0, dtype=np.float64)
        if x0.shape != (n, N_STATES):
            raise ValueError(f"x0 has shape {x0.shape}, expected ({n}, {N_STATES}) for {n} airframes")
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0 must be finite")
        if not dt > 0.0:
            raise ValueError(f"dt = {dt}: must be > 0")
        self.dt = float(dt)
        self.t0 = float(t0)
        self.t = self.t0
        self.steps = 0
        self.x = x0
        self.prm = np.stack([a.vector() for a in self.airframes])
        self.actuators = Actuators(self.airframes, self.dt)
        if u0 is None:
            u0 = np.stack([hover_trim(a).inputs() for a in self.airframes])
        self.actuators.reset(u0)
        self.u_applied = self.actuators.applied
        self.disturbance = disturbance
        if disturbance is not None:
            disturbance.check_step(self.dt, n)
            if disturbance.makes_wind and not np.any(self.prm[:, P_DRAG] > 0.0):
                warnings.warn(
                    "the disturbance makes wind, but no airframe has drag (drag_kg_per_m = 0): no effect",
                    stacklevel=2,
                )
        self.last_disturbance = DisturbanceSample.zeros(n)
        self._now = DisturbanceSample.zeros(n)
        self._work = rk4_work()
        self._p = self.x[:, 0:3]
        self._v = self.x[:, 3:6]
        self.ground = bool(ground)
        self.on_ground = np.zeros(n, dtype=np.bool_)
        self._x_before = np.empty_like(self.x) if self.ground else None
        if self.ground:
            ground_contact(self.x, self.x, self.u_applied, self.prm, self.on_ground)
        self.touched = self.on_ground.copy()

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles N."""
        return self.x.shape[0]

    def step(self, u_cmd: np.ndarray, disturbance: DisturbanceSample | None = None) -> None:
        """Advance every vehicle by one step ``dt``.

        Parameters
        ----------
        u_cmd : (N, 4) float
            Commanded inputs ``[T_M N, T_T N, a rad, b rad]`` (through :class:`Actuators`).
        disturbance : DisturbanceSample, optional
            The disturbance at the current time and state when the caller has just read it
            (:meth:`disturbance_now`, the state unchanged since): held over the step rather than sampled again.
        """
        u = self.actuators.apply(u_cmd)
        d = self.last_disturbance
        if disturbance is self._now:  # this plant's own, from disturbance_now: taken, and its buffer swapped
            self.last_disturbance, self._now = disturbance, d
            d = disturbance
        elif disturbance is not None:
            np.copyto(d.acc_ned, disturbance.acc_ned)
            np.copyto(d.tau_b, disturbance.tau_b)
            np.copyto(d.wind_ned, disturbance.wind_ned)
        elif self.disturbance is not None:
            self.disturbance.sample(self.t, self._p, self._v, d)
        if self.ground:
            self._x_before[:] = self.x
        rk4_step_fleet(self.x, u, self.prm, d.acc_ned, d.tau_b, d.wind_ned, self.dt, self._work)
        if self.ground:
            ground_contact(self.x, self._x_before, u, self.prm, self.on_ground)
            np.logical_or(self.touched, self.on_ground, out=self.touched)
        self.steps += 1
        self.t = self.t0 + self.steps * self.dt

    def disturbance_now(self) -> DisturbanceSample:
        """The disturbance at the current time and state (what the next step will hold).

        Returns
        -------
        DisturbanceSample
            A buffer owned by the plant, overwritten by the next call.
        """
        if self.disturbance is None:
            self._now.clear()
            return self._now
        return self.disturbance.sample(self.t, self._p, self._v, self._now)

    def derivative_now(self, u: np.ndarray | None = None) -> np.ndarray:
        """State derivative at the current state and disturbance.

        Parameters
        ----------
        u : (N, 4) float, optional
            Inputs to evaluate with; defaults to :attr:`u_applied` (those of the last step).

        Returns
        -------
        (N, 12) float
            dx/dt, a new array; ``[:, 3:6]`` is the true acceleration (m/s^2, NED) and
            ``[:, 9:12]`` the true angular acceleration (rad/s^2, body).
        """
        u = self.u_applied if u is None else np.asarray(u, dtype=np.float64)
        if u.shape != (self.n_vehicles, 4):
            raise ValueError(f"u has shape {u.shape}, expected ({self.n_vehicles}, 4)")
        d = self.disturbance_now()
        out = np.empty_like(self.x)
        for i in range(self.n_vehicles):
            derivative(self.x[i], u[i], self.prm[i], d.acc_ned[i], d.tau_b[i], d.wind_ned[i], out[i])
        return out
