"""Reference trajectories of the virtual leader, as data.

Each trajectory is a pure function of time returning position, velocity and acceleration
in NED plus a heading. Built by :func:`trajectory_from_spec` from a scenario's ``[leader]``
table as :func:`heliform.trajectory_spec.parse_trajectory` validates it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # a type only: fcs.control reads no configuration
    from heliform.trajectory_spec import TrajectorySpec


__all__ = ["ArcTrajectory", "FigureEightTrajectory", "HoverTrajectory", "Trajectory", "trajectory_from_spec"]


class Trajectory:
    """Interface: ``sample(t) -> (..., 9)`` [p_ned (m), v_ned (m/s), a_ned (m/s^2)] for a time or an
    array of times (s), and ``heading(t)`` (rad)."""

    def sample(self, t: float | np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def heading(self, t: float) -> float:
        return 0.0


@dataclass(frozen=True)
class ArcTrajectory(Trajectory):
    """The paper scenario's gentle climbing arc (theory 9.2)."""

    radius_m: float = 8.0
    omega_rad_s: float = 0.1
    z0_m: float = -10.0
    climb_rate_mps: float = 0.2

    def sample(self, t: float | np.ndarray) -> np.ndarray:
        R, w, vz = self.radius_m, self.omega_rad_s, self.climb_rate_mps
        if isinstance(t, float | int):  # one time (the leader at every tick): plain floats, the same values
            s, c = math.sin(w * t), math.cos(w * t)
            return np.array([R * s, R * (1.0 - c), self.z0_m - vz * t, R * w * c, R * w * s, -vz,
                             -R * w * w * s, R * w * w * c, 0.0])
        t = np.asarray(t, dtype=float)
        s, c = np.sin(w * t), np.cos(w * t)
        one = np.ones_like(t)
        return np.stack([
            R * s, R * (1.0 - c), self.z0_m - self.climb_rate_mps * t,
            R * w * c, R * w * s, -self.climb_rate_mps * one,
            -R * w * w * s, R * w * w * c, 0.0 * one,
        ], axis=-1)


@dataclass(frozen=True)
class FigureEightTrajectory(Trajectory):
    """A level lemniscate ``p0 = [A sin(w t), (B/2) sin(2 w t), z0]``: aggressive when A w is large."""

    a_m: float = 10.0
    b_m: float = 6.0
    omega_rad_s: float = 0.3
    z0_m: float = -10.0

    def sample(self, t: float | np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        A, B, w = self.a_m, self.b_m, self.omega_rad_s
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        zero = np.zeros_like(t)
        return np.stack([
            A * s1, 0.5 * B * s2, self.z0_m + zero,
            A * w * c1, B * w * c2, zero,
            -A * w * w * s1, -2.0 * B * w * w * s2, zero,
        ], axis=-1)


@dataclass(frozen=True)
class HoverTrajectory(Trajectory):
    """A fixed point, NED."""

    position_ned_m: tuple[float, float, float] = (0.0, 0.0, -10.0)

    def sample(self, t: float | np.ndarray) -> np.ndarray:
        out = np.zeros((*np.shape(t), 9))
        out[..., 0:3] = self.position_ned_m
        return out


def trajectory_from_spec(spec: TrajectorySpec) -> Trajectory:
    """Build a leader trajectory from its validated spec (:func:`heliform.trajectory_spec.parse_trajectory`)."""
    kinds: dict[str, type[Trajectory]] = {
        "arc": ArcTrajectory, "figure8": FigureEightTrajectory, "hover": HoverTrajectory,
    }
    return kinds[spec.kind](**spec.params)
