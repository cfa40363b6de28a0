"""Formation slots: each follower's offset delta_i from the leader, constant or reshaping.

A reshape blends from one set of slots to the next over a transition with a quintic
smoothstep, so delta, delta_dot and delta_ddot stay continuous (the observer absorbs the
extra ``-c_i dd_i + sum_j a_ij dd_j`` term of theory 4.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FormationSlots", "Reshape"]


@dataclass(frozen=True)
class Reshape:
    """Change to ``slots_ned_m (n, 3)`` starting at ``start_s`` over ``duration_s``."""

    start_s: float
    duration_s: float
    slots_ned_m: np.ndarray


class FormationSlots:
    """Offsets of every follower over time.

    Parameters
    ----------
    initial_ned_m : (n, 3) array_like
        Slots at t = 0, m, NED, relative to the leader.
    reshapes : list of Reshape, optional
        Later shapes, in time order, non-overlapping.
    """

    def __init__(self, initial_ned_m, reshapes: list[Reshape] | None = None) -> None:
        self.initial = np.array(initial_ned_m, dtype=float)
        if self.initial.ndim != 2 or self.initial.shape[1] != 3:
            raise ValueError(f"slots must have shape (n, 3), got {self.initial.shape}")
        self.reshapes = sorted(
            (Reshape(r.start_s, r.duration_s, np.array(r.slots_ned_m, dtype=float)) for r in reshapes or []),
            key=lambda r: r.start_s,
        )
        self._zero = np.zeros_like(self.initial)
        end = -np.inf
        for r in self.reshapes:
            if r.start_s < end:
                raise ValueError(f"reshape at {r.start_s} s overlaps the previous one")
            if r.duration_s <= 0:
                raise ValueError(f"reshape at {r.start_s} s: duration must be > 0")
            if np.asarray(r.slots_ned_m).shape != self.initial.shape:
                raise ValueError(f"reshape at {r.start_s} s: slots must have shape {self.initial.shape}")
            end = r.start_s + r.duration_s

    @property
    def n(self) -> int:
        return int(self.initial.shape[0])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(delta, delta_dot, delta_ddot)``, each ``(n, 3)``, at time t (s).

        Outside a transition the arrays returned are shared and must not be written to.
        """
        current = self.initial
        for r in self.reshapes:
            if t < r.start_s:
                break
            tau = (t - r.start_s) / r.duration_s
            if tau >= 1.0:
                current = r.slots_ned_m
                continue
            s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
            ds = 30 * tau**2 * (1 - tau) ** 2 / r.duration_s
            dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / r.duration_s**2
            diff = r.slots_ned_m - current
            return current + s * diff, ds * diff, dds * diff
        return current, self._zero, self._zero
