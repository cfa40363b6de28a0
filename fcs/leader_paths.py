"""Paths the virtual leader flies on command from the ground, starting where it is, from rest.

Each path is a :class:`fcs.control.trajectory.Trajectory` (``sample(t) -> (9,)`` p, v, a in NED;
``heading(t)``) whose speed ramps up over ``ramp_s`` with a quintic smoothstep, so velocity and
acceleration start at zero and stay continuous: the followers see no step.

With the phase rate ``w(t) = w_max s((t - t0) / ramp)``, ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``,
the phase is ``w_max ramp (2.5 tau^4 - 3 tau^5 + tau^6)`` during the ramp and grows at ``w_max``
after it (the ramp covers half the phase a full-rate start would).
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.trajectory import Trajectory

__all__ = ["RampedCircle", "RampedFigureEight", "WaypointPath", "ramped_phase"]


def ramped_phase(t: float, t0: float, rate: float, ramp_s: float) -> tuple[float, float, float]:
    """(phase, phase rate, phase acceleration) at t of a phase whose rate ramps from 0 to ``rate``."""
    if t <= t0:
        return 0.0, 0.0, 0.0
    tau = (t - t0) / ramp_s
    if tau >= 1.0:
        return rate * (0.5 * ramp_s + (t - t0 - ramp_s)), rate, 0.0
    s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
    ds = 30 * tau**2 * (1 - tau) ** 2 / ramp_s
    return rate * ramp_s * (2.5 * tau**4 - 3 * tau**5 + tau**6), rate * s, rate * ds


class RampedCircle(Trajectory):
    """A level circle through ``start_ned_m``, centre ``radius_m`` north of it.

    Parameters
    ----------
    start_ned_m : (3,) float
        Where the leader is at ``t0`` (the circle's southern point), m.
    t0 : float
        Start time, s.
    radius_m : float
        Radius, m (> 0).
    speed_mps : float
        Speed along the circle, m/s; positive clockwise seen from above (north to east).
    ramp_s : float
        Time to reach the speed, s (> 0).
    heading_rad : float
        Constant heading handed to the followers, rad.
    """

    def __init__(self, start_ned_m, t0: float, radius_m: float, speed_mps: float, ramp_s: float,
                 heading_rad: float = 0.0) -> None:
        self.centre = np.asarray(start_ned_m, dtype=float) + np.array([radius_m, 0.0, 0.0])
        self.t0, self.radius, self.speed, self.ramp = t0, radius_m, speed_mps, ramp_s
        self._heading = heading_rad

    def sample(self, t: float) -> np.ndarray:
        arc, speed, accel = ramped_phase(float(t), self.t0, self.speed, self.ramp)
        R = self.radius
        theta, dtheta, ddtheta = math.pi + arc / R, speed / R, accel / R
        c, s = math.cos(theta), math.sin(theta)
        out = np.zeros(9)
        out[0:3] = self.centre + np.array([R * c, R * s, 0.0])
        out[3:5] = R * dtheta * -s, R * dtheta * c
        out[6:8] = R * (ddtheta * -s - dtheta**2 * c), R * (ddtheta * c - dtheta**2 * s)
        return out

    def heading(self, t: float) -> float:
        return self._heading


class RampedFigureEight(Trajectory):
    """A level figure eight ``p = c + [A sin(psi), (B/2) sin(2 psi), 0]`` crossing at ``start_ned_m``.

    ``speed_mps`` is the speed at the crossing: the phase rate is ``speed / sqrt(A^2 + B^2)``.
    """

    def __init__(self, start_ned_m, t0: float, a_m: float, b_m: float, speed_mps: float, ramp_s: float,
                 heading_rad: float = 0.0) -> None:
        self.centre = np.asarray(start_ned_m, dtype=float)
        self.t0, self.a, self.b, self.ramp = t0, a_m, b_m, ramp_s
        self.rate = speed_mps / math.hypot(a_m, b_m)
        self._heading = heading_rad

    def sample(self, t: float) -> np.ndarray:
        psi, dpsi, ddpsi = ramped_phase(float(t), self.t0, self.rate, self.ramp)
        A, B = self.a, self.b
        s1, c1, s2, c2 = math.sin(psi), math.cos(psi), math.sin(2 * psi), math.cos(2 * psi)
        out = np.zeros(9)
        out[0:3] = self.centre + np.array([A * s1, 0.5 * B * s2, 0.0])
        out[3:5] = A * c1 * dpsi, B * c2 * dpsi
        out[6:8] = A * (c1 * ddpsi - s1 * dpsi**2), B * (c2 * ddpsi - 2 * s2 * dpsi**2)
        return out

    def heading(self, t: float) -> float:
        return self._heading


class WaypointPath(Trajectory):
    """Rest-to-rest quintic moves through waypoints (NED, m), one after the other, at a peak speed.

    Parameters
    ----------
    start_ned_m : (3,) float
        Where the leader is at ``t0``, m.
    waypoints_ned_m : (k, 3) float
        The points to visit in order, m.
    t0 : float
        Start time, s.
    speed_mps : float
        Peak speed of each move, m/s (a move of distance d takes 1.875 d / speed).
    heading_rad : float
        Constant heading handed to the followers, rad.
    """

    def __init__(self, start_ned_m, waypoints_ned_m, t0: float, speed_mps: float, heading_rad: float = 0.0) -> None:
        points = np.vstack([np.asarray(start_ned_m, dtype=float), np.asarray(waypoints_ned_m, dtype=float)])
        self.points = points
        lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
        self.durations = np.maximum(1.875 * lengths / speed_mps, 1e-3)
        self.starts = t0 + np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])
        self.end_s = float(self.starts[-1] + self.durations[-1])
        self._heading = heading_rad

    def reached(self, t: float) -> int:
        """How many waypoints have been reached by time t."""
        return int(np.count_nonzero(self.starts + self.durations <= t))

    def sample(self, t: float) -> np.ndarray:
        t = float(t)
        k = min(max(int(np.searchsorted(self.starts, t, side="right")) - 1, 0), len(self.durations) - 1)
        duration = self.durations[k]
        tau = min(max((t - self.starts[k]) / duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
        ds = 30 * tau**2 * (1 - tau) ** 2 / duration
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2
        diff = self.points[k + 1] - self.points[k]
        out = np.zeros(9)
        out[0:3], out[3:6], out[6:9] = self.points[k] + s * diff, ds * diff, dds * diff
        return out

    def heading(self, t: float) -> float:
        return self._heading
