"""Deterministic disturbances: the paper's gust and torque (theory 9.2), steady wind, the 1-cosine gust."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from heliform.jit import kernel
from sitl.disturbances.base import QUANTITIES, Disturbance, DisturbanceSample, target

__all__ = ["OneCosineGust", "PaperGust", "PaperTorque", "SteadyWind"]


@kernel
def _paper_gust_add(t: float, scale: float, first_index: float, out: np.ndarray) -> None:
    for k in range(out.shape[0]):
        i = first_index + k
        out[k, 0] += scale * 0.5 * math.sin(0.4 * t + i)
        out[k, 1] += scale * 0.4 * math.cos(0.3 * t + 0.5 * i)
        out[k, 2] += scale * 0.3 * math.sin(0.5 * t)


@kernel
def _paper_torque_add(t: float, scale: float, first_index: float, out: np.ndarray) -> None:
    for k in range(out.shape[0]):
        i = first_index + k
        out[k, 0] += scale * 0.1 * math.sin(t + i)
        out[k, 1] += scale * 0.1 * math.cos(0.8 * t)
        out[k, 2] += scale * 0.05 * math.sin(0.5 * t)


class PaperGust(Disturbance):
    """Gust acceleration of theory 9.2 for vehicle ``i`` (row ``k`` has ``i = first_index + k``)::

        d_p,i(t) = scale * [0.5 sin(0.4 t + i), 0.4 cos(0.3 t + 0.5 i), 0.3 sin(0.5 t)]  m/s^2, NED

    Parameters
    ----------
    scale : float
        Multiplier (2.0 = the "gusts x2" case of theory 9.3).
    first_index : int
        Index i of the first row (followers are numbered from 1).
    """

    def __init__(self, scale: float = 1.0, first_index: int = 1) -> None:
        self.scale = float(scale)
        self.first_index = float(first_index)

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        _paper_gust_add(t, self.scale, self.first_index, out.acc_ned)


class PaperTorque(Disturbance):
    """Torque disturbance of theory 9.2 for vehicle ``i`` (row ``k`` has ``i = first_index + k``)::

        d_tau,i(t) = scale * [0.1 sin(t + i), 0.1 cos(0.8 t), 0.05 sin(0.5 t)]  N m, body

    Parameters
    ----------
    scale : float
        Multiplier.
    first_index : int
        Index i of the first row.
    """

    def __init__(self, scale: float = 1.0, first_index: int = 1) -> None:
        self.scale = float(scale)
        self.first_index = float(first_index)

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        _paper_torque_add(t, self.scale, self.first_index, out.tau_b)


class SteadyWind(Disturbance):
    """Constant wind, the same for every vehicle.

    Parameters
    ----------
    wind_ned : (3,) float
        Wind velocity (where the air moves to), m/s, NED.
    """

    def __init__(self, wind_ned: Sequence[float] | np.ndarray) -> None:
        self.wind_ned = np.asarray(wind_ned, dtype=float).reshape(3)

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        out.wind_ned += self.wind_ned

    @property
    def makes_wind(self) -> bool:
        return bool(np.any(self.wind_ned != 0.0))


class OneCosineGust(Disturbance):
    """Discrete 1-cosine gust, common to all vehicles::

        d(t) = amplitude * (1 - cos(2 pi (t - start_s) / duration_s)) / 2

    for ``start_s <= t <= start_s + duration_s``, zero otherwise; the peak, ``amplitude``, is reached
    at mid-duration.

    Parameters
    ----------
    amplitude : (3,) float
        Peak value: m/s^2 NED (acceleration), m/s NED (wind) or N m body (torque).
    start_s, duration_s : float
        Start time and length of the gust, s.
    quantity : {"acceleration", "wind", "torque"}
        What the gust is.
    """

    def __init__(
        self,
        amplitude: Sequence[float] | np.ndarray,
        start_s: float,
        duration_s: float,
        quantity: str = "acceleration",
    ) -> None:
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity = {quantity!r}: must be one of {', '.join(QUANTITIES)}")
        if not duration_s > 0.0:
            raise ValueError(f"duration_s = {duration_s}: must be > 0")
        self.amplitude = np.asarray(amplitude, dtype=float).reshape(3)
        self.start_s = float(start_s)
        self.duration_s = float(duration_s)
        self.quantity = quantity

    def value(self, t: float) -> np.ndarray:
        """``(3,)`` gust at time t (same for every vehicle)."""
        s = (t - self.start_s) / self.duration_s
        if s < 0.0 or s > 1.0:
            return np.zeros(3)
        return self.amplitude * (0.5 * (1.0 - math.cos(2.0 * math.pi * s)))

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        s = (t - self.start_s) / self.duration_s
        if 0.0 <= s <= 1.0:
            target(out, self.quantity)[:] += self.amplitude * (0.5 * (1.0 - math.cos(2.0 * math.pi * s)))

    @property
    def makes_wind(self) -> bool:
        return self.quantity == "wind"

