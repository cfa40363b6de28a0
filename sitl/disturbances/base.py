"""The disturbance interface: :class:`Disturbance` and the :class:`DisturbanceSample` it adds to."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["QUANTITIES", "Disturbance", "DisturbanceSample", "target"]


@dataclass
class DisturbanceSample:
    """The disturbance acting on N vehicles during one plant step.

    Attributes
    ----------
    acc_ned : (N, 3) float
        Acceleration, m/s^2, NED.
    tau_b : (N, 3) float
        Torque, N m, body FRD.
    wind_ned : (N, 3) float
        Wind velocity, m/s, NED.
    """

    acc_ned: np.ndarray
    tau_b: np.ndarray
    wind_ned: np.ndarray

    @classmethod
    def zeros(cls, n_vehicles: int) -> DisturbanceSample:
        """An all-zero sample for ``n_vehicles``."""
        return cls(np.zeros((n_vehicles, 3)), np.zeros((n_vehicles, 3)), np.zeros((n_vehicles, 3)))

    def clear(self) -> None:
        """Set all three arrays to zero, in place."""
        self.acc_ned.fill(0.0)
        self.tau_b.fill(0.0)
        self.wind_ned.fill(0.0)

    def copy(self) -> DisturbanceSample:
        """An independent copy."""
        return DisturbanceSample(self.acc_ned.copy(), self.tau_b.copy(), self.wind_ned.copy())


class Disturbance:
    """Interface of every disturbance model.

    Subclasses implement :meth:`accumulate`, which *adds* their contribution to a sample; the
    public :meth:`sample` clears a buffer and calls it.
    """

    _buffer: DisturbanceSample | None = None

    def sample(
        self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample | None = None
    ) -> DisturbanceSample:
        """The disturbance at time t.

        Parameters
        ----------
        t : float
            Time, s.
        p_ned : (N, 3) float
            Positions, m, NED.
        v_ned : (N, 3) float
            Velocities, m/s, NED.
        out : DisturbanceSample, optional
            Written in place and returned. Without it, a buffer owned by this object is reused:
            copy the result to keep it past the next call.

        Returns
        -------
        DisturbanceSample
        """
        if out is None:
            n = p_ned.shape[0]
            out = self._buffer
            if out is None or out.acc_ned.shape[0] != n:
                out = self._buffer = DisturbanceSample.zeros(n)
        out.clear()
        self.accumulate(t, p_ned, v_ned, out)
        return out

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        """Add this model's contribution at time t to ``out`` (same arguments as :meth:`sample`)."""
        raise NotImplementedError

    def check_step(self, dt: float, n_vehicles: int) -> None:
        """Raise ValueError if this model cannot run with plant step ``dt`` (s) and N vehicles."""

    @property
    def makes_wind(self) -> bool:
        """True when the model produces wind (which needs a drag coefficient to act)."""
        return False


QUANTITIES = ("acceleration", "torque", "wind")


def target(out: DisturbanceSample, quantity: str) -> np.ndarray:
    """The array of ``out`` that ``quantity`` (one of :data:`QUANTITIES`) adds to."""
    if quantity == "acceleration":
        return out.acc_ned
    if quantity == "torque":
        return out.tau_b
    return out.wind_ned
