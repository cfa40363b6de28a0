"""Composite disturbances: the :class:`Sum` of several, and :class:`FleetRows` (some vehicles of a larger fleet)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sitl.disturbances.base import Disturbance, DisturbanceSample

__all__ = ["FleetRows", "Sum"]


class Sum(Disturbance):
    """The sum of several disturbances.

    Parameters
    ----------
    components : sequence of Disturbance
        Summed in order (an empty sum is no disturbance).
    """

    def __init__(self, components: Sequence[Disturbance]) -> None:
        self.components = tuple(components)

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        for c in self.components:
            c.accumulate(t, p_ned, v_ned, out)

    def check_step(self, dt: float, n_vehicles: int) -> None:
        for c in self.components:
            c.check_step(dt, n_vehicles)

    @property
    def makes_wind(self) -> bool:
        return any(c.makes_wind for c in self.components)


class FleetRows(Disturbance):
    """The disturbance of some vehicles of a larger fleet (one world of several).

    ``full`` is evaluated for the whole fleet of ``n`` (the others' positions and velocities
    zero) and the rows of ``rows`` are taken, so a vehicle gets, bit for bit, what it would get
    in a world simulating the whole fleet: the index-dependent components see its index, the
    stochastic ones draw the whole fleet's numbers. Components that depend on the positions
    act per vehicle, so the zeros of the others do not reach these rows.

    Parameters
    ----------
    full : Disturbance
        The fleet's disturbance (:func:`disturbance_from_table` with ``n`` vehicles).
    n : int
        Vehicles of the fleet.
    rows : sequence of int
        The fleet rows (0-based) this plant simulates, in its row order.
    """

    def __init__(self, full: Disturbance, n: int, rows: Sequence[int]) -> None:
        self.full = full
        self.rows = np.asarray(rows, dtype=np.intp)
        if self.rows.size == 0 or self.rows.min() < 0 or self.rows.max() >= n:
            raise ValueError(f"rows {list(rows)} outside a fleet of {n}")
        self._p = np.zeros((n, 3))
        self._v = np.zeros((n, 3))
        self._all = DisturbanceSample.zeros(n)
        self.n = n

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        rows = self.rows
        self._p[rows] = p_ned
        self._v[rows] = v_ned
        self._all.clear()
        self.full.accumulate(t, self._p, self._v, self._all)
        out.acc_ned += self._all.acc_ned[rows]
        out.tau_b += self._all.tau_b[rows]
        out.wind_ned += self._all.wind_ned[rows]

    def check_step(self, dt: float, n_vehicles: int) -> None:
        self.full.check_step(dt, self.n)

    @property
    def makes_wind(self) -> bool:
        return self.full.makes_wind
