"""The safety envelope of one follower, as pure checks on NED positions (no I/O).

The envelope is the ``GF_*`` parameters (:mod:`heliform.param_table`, PX4's geofence in spirit):

============== ===============================================================================
``GF_ALT_MIN``  floor, m above the ground (NED z = 0); not applied in TAKEOFF and LAND
``GF_ALT_MAX``  ceiling, m above the ground
``GF_MAX_HOR_DIST``  horizontal fence: distance from home (the NED origin), m
``GF_MIN_SEP``  minimum 3-D distance to a neighbour, m
``GF_ACTION``   on a breach in flight: 0 warn, 1 hold at the nearest point inside, 2 land, 3 return to launch
============== ===============================================================================

Everything a vehicle accepts (setpoints, takeoff altitudes, formation slots) is checked with
:meth:`Envelope.refusal` when it arrives; the reference a solo mode flies is clamped with
:meth:`Envelope.clamp`, and the true position is watched with :meth:`Envelope.breach`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = ["Envelope", "EnvelopeAction"]


class EnvelopeAction(IntEnum):
    """``GF_ACTION``: what a breach in flight does."""

    WARN = 0
    HOLD = 1
    LAND = 2
    RTL = 3


@dataclass(frozen=True)
class Envelope:
    """Limits of one vehicle (m).

    Attributes
    ----------
    alt_min_m, alt_max_m : float
        Floor and ceiling, m above the ground (altitude = -z NED).
    max_hor_dist_m : float
        Horizontal distance from the NED origin, m.
    min_sep_m : float
        Minimum distance to a neighbour, m.
    action : EnvelopeAction
        Breach action in flight.
    """

    alt_min_m: float = 1.0
    alt_max_m: float = 120.0
    max_hor_dist_m: float = 1000.0
    min_sep_m: float = 1.0
    action: EnvelopeAction = EnvelopeAction.HOLD

    @classmethod
    def from_params(cls, service) -> Envelope:
        """The envelope of a parameter store's ``service`` accessor (``ParamStore.service``)."""
        return cls(service("gf_alt_min_m"), service("gf_alt_max_m"), service("gf_max_hor_dist_m"),
                   service("gf_min_sep_m"), EnvelopeAction(int(service("gf_action"))))

    def refusal(self, p_ned: np.ndarray, floor: bool = True) -> str | None:
        """Why position ``p_ned`` (m, NED) is outside the envelope (the limit named), or None.

        ``floor=False`` skips ``GF_ALT_MIN`` (the ground ends of takeoff and landing).
        """
        p = np.asarray(p_ned, dtype=float)
        if not np.all(np.isfinite(p)):
            return "position not finite"
        alt = -float(p[2])
        if floor and alt < self.alt_min_m:
            return f"altitude {alt:.1f} m below GF_ALT_MIN {self.alt_min_m:g} m"
        if alt > self.alt_max_m:
            return f"altitude {alt:.1f} m above GF_ALT_MAX {self.alt_max_m:g} m"
        hor = math.hypot(float(p[0]), float(p[1]))
        if hor > self.max_hor_dist_m:
            return f"{hor:.1f} m from home beyond GF_MAX_HOR_DIST {self.max_hor_dist_m:g} m"
        return None

    def clamp(self, p_ned: np.ndarray, floor: bool = True) -> np.ndarray:
        """The nearest point of the envelope to ``p_ned`` (m, NED): ``p_ned`` itself when inside."""
        p = np.array(p_ned, dtype=float)
        low = self.alt_min_m if floor else 0.0  # never below the ground
        alt = min(max(-p[2], low), self.alt_max_m)
        p[2] = -alt
        hor = math.hypot(p[0], p[1])
        if hor > self.max_hor_dist_m:
            p[0:2] *= self.max_hor_dist_m / hor
        return p

    def too_close(self, p_ned: np.ndarray, others_ned: np.ndarray) -> tuple[int, float] | None:
        """(row, distance m) of the nearest of ``others_ned`` (M, 3) closer than ``GF_MIN_SEP``, or None."""
        others = np.asarray(others_ned, dtype=float).reshape(-1, 3)
        if not len(others) or self.min_sep_m <= 0.0:
            return None
        d = np.linalg.norm(others - np.asarray(p_ned, dtype=float)[None, :], axis=1)
        d[~np.isfinite(d)] = math.inf  # never heard from: NaN rows
        k = int(np.argmin(d))
        return (k, float(d[k])) if d[k] < self.min_sep_m else None
