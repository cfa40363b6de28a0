"""Paths the virtual leader flies on command from the ground, starting where it is, from rest.

A mission (:func:`mission_legs`) is a :class:`MissionPath` of rest-to-rest legs, one per move, hold,
climb or descent its items ask for.

Each path is a :class:`fcs.control.trajectory.Trajectory` (``sample(t) -> (9,)`` p, v, a in NED;
``heading(t)``) whose speed ramps up over ``ramp_s`` with a quintic smoothstep, so velocity and
acceleration start at zero and stay continuous: the followers see no step.

With the phase rate ``w(t) = w_max s((t - t0) / ramp)``, ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``,
the phase is ``w_max ramp (2.5 tau^4 - 3 tau^5 + tau^6)`` during the ramp and grows at ``w_max``
after it (the ramp covers half the phase a full-rate start would).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from fcs.control.trajectory import Trajectory
from fcs.mission_items import MissionStep, StepKind

__all__ = ["Leg", "MissionPath", "RampedCircle", "RampedFigureEight", "WaypointPath", "leg_to", "mission_legs",
           "ramped_phase"]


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


@dataclass(frozen=True)
class Leg:
    """One rest-to-rest leg of a :class:`MissionPath`: to ``end_ned_m`` (m) in ``duration_s``; ``seq`` is the
    mission item it flies, ``arrival`` says the item is reached at its end (a hold is a leg that stays put)."""

    end_ned_m: tuple[float, float, float]
    duration_s: float
    seq: int
    arrival: bool


def leg_to(start, end, speed_mps: float, seq: int, arrival: bool = True) -> Leg:
    """The quintic leg from ``start`` to ``end`` (m) at peak speed ``speed_mps`` (it takes 1.875 d / speed)."""
    distance = float(np.linalg.norm(np.asarray(end, dtype=float) - np.asarray(start, dtype=float)))
    return Leg(tuple(float(v) for v in end), max(1.875 * distance / speed_mps, 1e-3), seq, arrival)


class MissionPath(Trajectory):
    """Rest-to-rest quintic legs (NED, m), one after the other: the reference of a mission.

    Parameters
    ----------
    start_ned_m : (3,) float
        Where the reference is at ``t0``, m.
    legs : list of Leg
        In order.
    t0 : float
        Start time, s.
    heading_rad : float
        Constant heading handed to the followers, rad.
    """

    def __init__(self, start_ned_m, legs: list[Leg], t0: float, heading_rad: float = 0.0) -> None:
        self.legs = list(legs)
        self.points = np.vstack([np.asarray(start_ned_m, dtype=float), *(np.array(g.end_ned_m) for g in legs)])
        self.durations = np.array([g.duration_s for g in legs])
        self.starts = t0 + np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])
        self.end_s = float(self.starts[-1] + self.durations[-1])
        self._ends = self.starts + self.durations
        self._heading = heading_rad

    def leg(self, t: float) -> int:
        """Index of the leg flown at time t (the last one after the end)."""
        return min(max(int(np.searchsorted(self.starts, float(t), side="right")) - 1, 0), len(self.durations) - 1)

    def reached_items(self, t: float) -> list[int]:
        """The items reached by time t (their ``seq``), in order."""
        return [g.seq for g, end in zip(self.legs, self._ends, strict=True) if g.arrival and end <= t]

    def reached(self, t: float) -> int:
        """How many items have been reached by time t."""
        return len(self.reached_items(t))

    def sample(self, t: float) -> np.ndarray:
        t = float(t)
        k = self.leg(t)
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


class WaypointPath(MissionPath):
    """Rest-to-rest quintic moves through waypoints (NED, m), one after the other, at a peak speed.

    Parameters
    ----------
    start_ned_m : (3,) float
        Where the leader is at ``t0``, m.
    waypoints_ned_m : (k, 3) float
        The points to visit in order, m (waypoint k is item k).
    t0 : float
        Start time, s.
    speed_mps : float
        Peak speed of each move, m/s (a move of distance d takes 1.875 d / speed).
    heading_rad : float
        Constant heading handed to the followers, rad.
    """

    def __init__(self, start_ned_m, waypoints_ned_m, t0: float, speed_mps: float, heading_rad: float = 0.0) -> None:
        points = np.vstack([np.asarray(start_ned_m, dtype=float), np.asarray(waypoints_ned_m, dtype=float)])
        legs = [leg_to(a, b, speed_mps, k) for k, (a, b) in enumerate(itertools.pairwise(points))]
        super().__init__(points[0], legs, t0, heading_rad)


def mission_legs(steps: list[MissionStep], start_ned_m, speed_mps: float, floor_m: float) -> list[Leg]:
    """The legs the leader's reference flies for a mission's ``steps`` (:mod:`fcs.mission_items`), from rest at
    ``start_ned_m`` (m), at ``speed_mps`` until a SPEED step changes it.

    The leader has no helicopter, and the followers fly their slots around its reference, so nothing brings
    that reference below ``floor_m`` (m above ground: the leader's GF_ALT_MIN):

    - WAYPOINT: to the point, then stays ``hold_s``; TAKEOFF: straight up (or down) to the item's altitude;
    - LAND: to the point at the altitude it has, then down to ``floor_m`` (the formation comes down with it;
      landing the followers is their own LAND);
    - RTL: back over where the mission started at the altitude it has, then to that point;
    - SPEED changes the speed of the legs after it; HOME (the home row of a QGC WPL file) is reached at once.

    North and east NaN in a step's point mean "where the reference is then", a NaN down its altitude then.
    """
    start = np.asarray(start_ned_m, dtype=float)
    here = start.copy()
    legs: list[Leg] = []

    def go(end, seq: int, arrival: bool = True) -> None:
        nonlocal here
        legs.append(leg_to(here, end, speed_mps, seq, arrival))
        here = np.asarray(end, dtype=float)

    for step in steps:
        n, e, d = step.target_ned_m
        if math.isnan(n) or math.isnan(e):
            n, e = here[0], here[1]
        d = here[2] if math.isnan(d) else d
        if step.kind == StepKind.SPEED:
            speed_mps = step.speed_mps if math.isfinite(step.speed_mps) else speed_mps
        elif step.kind == StepKind.HOME:
            legs.append(Leg(tuple(here), 1e-3, step.seq, True))
        elif step.kind == StepKind.WAYPOINT:
            go((n, e, d), step.seq)
            if step.hold_s > 0.0:
                legs.append(Leg(tuple(here), step.hold_s, step.seq, False))
        elif step.kind == StepKind.TAKEOFF:
            go((here[0], here[1], d), step.seq)
        elif step.kind == StepKind.LAND:
            go((n, e, here[2]), step.seq, arrival=False)
            go((n, e, -floor_m), step.seq)
        elif step.kind == StepKind.RTL:
            go((start[0], start[1], here[2]), step.seq, arrival=False)
            go(start, step.seq)
    return legs
