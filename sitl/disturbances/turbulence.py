"""Stochastic disturbances: low-pass Gaussian noise (theory 13.3) and Dryden turbulence (MIL-F-8785C).

Both are a :class:`sitl.shaping.ShapingFilter` advanced by whole plant steps: the sample at time t
is that of step ``round((t - t_first) / dt)``, so sampling twice at the same t returns the same
value, and the same seed gives the same sequence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sitl.disturbances.base import QUANTITIES, Disturbance, DisturbanceSample, target
from sitl.shaping import ShapingFilter

__all__ = ["KNOT_MPS", "DrydenTurbulence", "FilteredNoise", "dryden_parameters", "dryden_psd"]

KNOT_MPS = 0.514444  # m/s per knot
_FT = 0.3048  # m per foot


class _SteppedNoise(Disturbance):
    """A :class:`ShapingFilter` advanced by whole plant steps of its own ``dt``."""

    filter: ShapingFilter
    quantity: str
    _t_first: float | None = None

    def _step_index(self, t: float) -> int:
        if self._t_first is None:
            self._t_first = t
        return round((t - self._t_first) / self.filter.dt)

    def accumulate(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray, out: DisturbanceSample) -> None:
        self.filter.advance_to(self._step_index(t))
        self.filter.add_output(target(out, self.quantity))

    def check_step(self, dt: float, n_vehicles: int) -> None:
        if abs(dt - self.filter.dt) > 1e-9 * dt:
            raise ValueError(
                f"{type(self).__name__} was built for a step of {self.filter.dt} s, the plant steps {dt} s"
            )
        if n_vehicles != self.filter.n_vehicles:
            raise ValueError(
                f"{type(self).__name__} was built for {self.filter.n_vehicles} vehicles, "
                f"the plant has {n_vehicles}"
            )

    def stationary_rms(self) -> np.ndarray:
        """``(3,)`` exact stationary RMS of each output axis."""
        return np.sqrt(self.filter.output_variance())

    @property
    def makes_wind(self) -> bool:
        return self.quantity == "wind"


class FilteredNoise(_SteppedNoise):
    """Second-order low-pass Gaussian noise per vehicle and axis (theory 13.3).

    Each axis is white noise through ``H(s) = 1 / (1 + tau s)^2`` with ``tau = time_scale_s / 2``
    (the integral time scale of that process, ``int_0^inf rho(t) dt``, is ``2 tau``), sampled
    exactly at the plant step and scaled to an exact stationary RMS.

    Parameters
    ----------
    rms : (3,) float
        Stationary RMS per axis: m/s^2 NED (acceleration), N m body (torque), m/s NED (wind).
        Theory 13.3 level G2: ``[1.0, 1.0, 0.5]`` m/s^2 and ``[0.1, 0.1, 0.05]`` N m.
    time_scale_s : float
        Integral time scale, s (theory: 1.5 s).
    n_vehicles : int
        Number of vehicles N.
    dt : float
        Plant step, s.
    seed : int or numpy.random.SeedSequence
        Root of the random streams (one per vehicle).
    quantity : {"acceleration", "torque", "wind"}
        What the noise is.
    """

    def __init__(
        self,
        rms: Sequence[float] | np.ndarray,
        time_scale_s: float,
        n_vehicles: int,
        dt: float = 1e-3,
        seed: int | np.random.SeedSequence = 0,
        quantity: str = "acceleration",
    ) -> None:
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity = {quantity!r}: must be one of {', '.join(QUANTITIES)}")
        rms = np.asarray(rms, dtype=float).reshape(3)
        if np.any(rms < 0.0):
            raise ValueError(f"rms = {rms.tolist()}: must be >= 0")
        if not time_scale_s > 0.0:
            raise ValueError(f"time_scale_s = {time_scale_s}: must be > 0")
        self.quantity = quantity
        self.time_scale_s = float(time_scale_s)
        tau = 0.5 * self.time_scale_s
        A = np.zeros((6, 6))
        B = np.zeros((6, 3))
        C = np.zeros((3, 6))
        for ax in range(3):
            z1, z2 = 2 * ax, 2 * ax + 1
            # tau^2 z1'' + 2 tau z1' + z1 = w
            A[z1, z2] = 1.0
            A[z2, z1] = -1.0 / tau**2
            A[z2, z2] = -2.0 / tau
            B[z2, ax] = 1.0 / tau**2
            C[ax, z1] = 1.0
        self.filter = ShapingFilter(A, B, C, dt, n_vehicles, seed, output_std=rms)


def dryden_parameters(altitude_m: float, wind20_mps: float) -> dict[str, float]:
    """MIL-F-8785C low-altitude turbulence scales and intensities (altitude below 1000 ft).

    ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` (h in ft, clipped to >= 10 ft),
    ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``.

    Parameters
    ----------
    altitude_m : float
        Height above ground, m.
    wind20_mps : float
        Wind speed at 20 ft, m/s (light 15 kt = 7.7 m/s, moderate 30 kt, severe 45 kt).

    Returns
    -------
    dict
        ``L_u_m, L_v_m, L_w_m`` (m) and ``sigma_u_mps, sigma_v_mps, sigma_w_mps`` (m/s).
    """
    h_ft = max(altitude_m / _FT, 10.0)
    if h_ft > 1000.0:
        raise ValueError(
            f"altitude_m = {altitude_m}: the low-altitude Dryden form holds below 1000 ft (304.8 m)"
        )
    base = 0.177 + 0.000823 * h_ft
    L_uv = h_ft / base**1.2 * _FT
    sigma_w = 0.1 * wind20_mps
    sigma_uv = sigma_w / base**0.4
    return {
        "L_u_m": L_uv,
        "L_v_m": L_uv,
        "L_w_m": h_ft * _FT,
        "sigma_u_mps": sigma_uv,
        "sigma_v_mps": sigma_uv,
        "sigma_w_mps": sigma_w,
    }


def dryden_psd(f_hz: np.ndarray, sigma: float, L: float, V: float, axis: str) -> np.ndarray:
    """One-sided Dryden power spectral density in time frequency, (m/s)^2 / Hz.

    With ``Omega = 2 pi f L / V``: longitudinal ``S = 4 sigma^2 (L/V) / (1 + Omega^2)``; lateral and
    vertical ``S = 2 sigma^2 (L/V) (1 + 3 Omega^2) / (1 + Omega^2)^2``. Both integrate to sigma^2
    over ``f in [0, inf)``.

    Parameters
    ----------
    f_hz : (K,) float
        Frequencies, Hz.
    sigma, L, V : float
        Intensity (m/s), scale length (m), airspeed (m/s).
    axis : {"u", "v", "w"}
        Longitudinal, lateral or vertical.
    """
    T = L / V
    om2 = (2.0 * np.pi * np.asarray(f_hz) * T) ** 2
    if axis == "u":
        return 4.0 * sigma**2 * T / (1.0 + om2)
    return 2.0 * sigma**2 * T * (1.0 + 3.0 * om2) / (1.0 + om2) ** 2


class DrydenTurbulence(_SteppedNoise):
    """Dryden turbulence velocity (MIL-F-8785C, low altitude), per vehicle, as wind.

    The continuous shaping filters, with ``T = L / V`` (frozen-turbulence hypothesis)::

        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2      (w alike)

    are discretised exactly at the plant step (:class:`sitl.shaping.ShapingFilter`) and scaled so
    the stationary RMS equals sigma exactly. The spectra are those of :func:`dryden_psd`. The
    components are longitudinal along the horizontal direction ``heading_rad`` (from north,
    clockwise), lateral to its right, vertical down; they act on the plant through the drag
    coefficient only. A helicopter near hover has no airspeed of its own, so the speed V at which
    the frozen field is swept past the vehicle is a parameter (``airspeed_mps``), not the vehicle's
    speed; scales and intensities use a fixed ``altitude_m``.

    Parameters
    ----------
    n_vehicles : int
        Number of vehicles N (independent fields).
    dt : float
        Plant step, s.
    seed : int or numpy.random.SeedSequence
        Root of the random streams.
    altitude_m : float
        Height above ground for the scales, m.
    wind20_mps : float
        Wind speed at 20 ft, m/s (sets the intensity).
    airspeed_mps : float
        Sweep speed V, m/s.
    heading_rad : float
        Direction of the longitudinal component, rad from north.
    """

    def __init__(
        self,
        n_vehicles: int,
        dt: float = 1e-3,
        seed: int | np.random.SeedSequence = 0,
        altitude_m: float = 10.0,
        wind20_mps: float = 15.0 * KNOT_MPS,
        airspeed_mps: float = 5.0,
        heading_rad: float = 0.0,
    ) -> None:
        if not airspeed_mps > 0.0:
            raise ValueError(f"airspeed_mps = {airspeed_mps}: must be > 0")
        if wind20_mps < 0.0:
            raise ValueError(f"wind20_mps = {wind20_mps}: must be >= 0")
        self.quantity = "wind"
        self.airspeed_mps = float(airspeed_mps)
        self.params = dryden_parameters(altitude_m, wind20_mps)
        V = self.airspeed_mps
        Tu = self.params["L_u_m"] / V
        Tv = self.params["L_v_m"] / V
        Tw = self.params["L_w_m"] / V
        A = np.zeros((5, 5))
        B = np.zeros((5, 3))
        C = np.zeros((3, 5))
        A[0, 0] = -1.0 / Tu
        B[0, 0] = 1.0 / Tu
        C[0, 0] = 1.0
        for ax, (T, z1) in enumerate(((Tv, 1), (Tw, 3)), start=1):
            z2 = z1 + 1
            A[z1, z2] = 1.0
            A[z2, z1] = -1.0 / T**2
            A[z2, z2] = -2.0 / T
            B[z2, ax] = 1.0 / T**2
            C[ax, z1] = 1.0
            C[ax, z2] = math.sqrt(3.0) * T
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        rotate = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        sigmas = np.array(
            [self.params["sigma_u_mps"], self.params["sigma_v_mps"], self.params["sigma_w_mps"]]
        )
        self.filter = ShapingFilter(A, B, C, dt, n_vehicles, seed, output_std=sigmas, rotate=rotate)

