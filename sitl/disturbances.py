"""External disturbances of the plant: gusts, torques, wind and turbulence.

One interface, :class:`Disturbance`: ``sample(t, p_ned, v_ned) -> DisturbanceSample``, called
once per plant step (the plant holds the sample over the RK4 step). A sample holds three
``(N, 3)`` arrays, which enter :func:`sitl.model.derivative` as

- ``acc_ned`` : acceleration d_p, m/s^2, NED (added to v_dot);
- ``tau_b``   : torque d_tau, N m, body FRD (added to J omega_dot);
- ``wind_ned``: wind velocity w, m/s, NED (acts only through the drag ``-k (v - w)|v - w|``,
  so it does nothing on an airframe with ``drag_kg_per_m = 0``).

Models: :class:`PaperGust` and :class:`PaperTorque` (theory 9.2), :class:`SteadyWind`,
:class:`DrydenTurbulence` (MIL-F-8785C, low altitude), :class:`FilteredNoise` (theory 13.3),
:class:`OneCosineGust`, and the composite :class:`Sum`. :func:`disturbance_from_table` builds a
composite from the ``[[disturbance]]`` tables of a scenario file.

The stochastic models advance by whole plant steps: the sample at time t is that of step
``round((t - t_first) / dt)``, so sampling twice at the same t returns the same value, and the same
seed gives the same sequence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from heliform.config import Table
from heliform.jit import kernel
from sitl.shaping import ShapingFilter

__all__ = [
    "Disturbance",
    "DisturbanceSample",
    "DrydenTurbulence",
    "FilteredNoise",
    "FleetRows",
    "OneCosineGust",
    "PaperGust",
    "PaperTorque",
    "SteadyWind",
    "Sum",
    "disturbance_from_table",
    "dryden_parameters",
    "dryden_psd",
]

_KT = 0.514444  # m/s per knot
_FT = 0.3048  # m per foot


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


# -- deterministic models --------------------------------------------------------------------------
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


_QUANTITIES = ("acceleration", "torque", "wind")


def _target(out: DisturbanceSample, quantity: str) -> np.ndarray:
    if quantity == "acceleration":
        return out.acc_ned
    if quantity == "torque":
        return out.tau_b
    return out.wind_ned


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
        if quantity not in _QUANTITIES:
            raise ValueError(f"quantity = {quantity!r}: must be one of {', '.join(_QUANTITIES)}")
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
            _target(out, self.quantity)[:] += self.amplitude * (0.5 * (1.0 - math.cos(2.0 * math.pi * s)))

    @property
    def makes_wind(self) -> bool:
        return self.quantity == "wind"


# -- stochastic models -----------------------------------------------------------------------------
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
        self.filter.add_output(_target(out, self.quantity))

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
        if quantity not in _QUANTITIES:
            raise ValueError(f"quantity = {quantity!r}: must be one of {', '.join(_QUANTITIES)}")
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
        wind20_mps: float = 15.0 * _KT,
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


# -- composition and configuration -----------------------------------------------------------------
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


_TYPES = ("paper_gust", "paper_torque", "steady_wind", "filtered_noise", "one_cosine", "dryden")


def _one_from_table(t: Table, n_vehicles: int, dt: float, seed: np.random.SeedSequence) -> Disturbance:
    kind = t.string("type", choices=_TYPES)
    if kind in ("paper_gust", "paper_torque"):
        t.reject_unknown({"type", "scale", "first_index"})
        cls = PaperGust if kind == "paper_gust" else PaperTorque
        return cls(scale=t.number("scale", 1.0), first_index=t.integer("first_index", 1))
    if kind == "steady_wind":
        t.reject_unknown({"type", "wind_ned_mps"})
        return SteadyWind(t.vector("wind_ned_mps", 3))
    if kind == "filtered_noise":
        t.reject_unknown({"type", "quantity", "rms", "time_scale_s"})
        quantity = t.string("quantity", choices=_QUANTITIES)
        rms = t.vector("rms", 3)
        if min(rms) < 0.0:
            raise t.error("rms", f"= {rms}: elements must be >= 0")
        return FilteredNoise(rms, t.number("time_scale_s", gt=0.0), n_vehicles, dt, seed, quantity)
    if kind == "one_cosine":
        t.reject_unknown({"type", "quantity", "start_s", "duration_s", "amplitude"})
        quantity = t.string("quantity", choices=_QUANTITIES)
        return OneCosineGust(
            t.vector("amplitude", 3), t.number("start_s"), t.number("duration_s", gt=0.0), quantity
        )
    # dryden
    t.reject_unknown({"type", "altitude_m", "wind20_mps", "airspeed_mps", "heading_rad"})
    return DrydenTurbulence(
        n_vehicles,
        dt,
        seed,
        altitude_m=t.number("altitude_m", 10.0, ge=0.0, le=304.8),
        wind20_mps=t.number("wind20_mps", 15.0 * _KT, ge=0.0),
        airspeed_mps=t.number("airspeed_mps", 5.0, gt=0.0),
        heading_rad=t.number("heading_rad", 0.0),
    )


def disturbance_from_table(root: Table, n_vehicles: int, seed: int, dt: float = 1e-3) -> Disturbance:
    """Build the disturbance of a scenario from its ``[[disturbance]]`` tables.

    Each table has a ``type`` and that type's fields::

        type = "paper_gust"      scale = 1.0, first_index = 1              (optional)
        type = "paper_torque"    scale = 1.0, first_index = 1              (optional)
        type = "steady_wind"     wind_ned_mps = [n, e, d]
        type = "filtered_noise"  quantity = "acceleration"|"torque"|"wind", rms = [x, y, z], time_scale_s
        type = "one_cosine"      quantity, start_s, duration_s, amplitude = [x, y, z]
        type = "dryden"          altitude_m = 10, wind20_mps = 7.7, airspeed_mps = 5, heading_rad = 0

    Parameters
    ----------
    root : Table
        The whole scenario file; only ``root.tables("disturbance")`` is read.
    n_vehicles : int
        Number of vehicles N.
    seed : int
        Root seed; component k draws from ``SeedSequence(seed).spawn(K)[k]``.
    dt : float
        Plant step, s (the stochastic components advance by it).

    Returns
    -------
    Disturbance
        A :class:`Sum` of the components, in file order (empty when there are none).

    Raises
    ------
    ConfigError
        Unknown type, unknown field, or a missing or bad value, with its field and line.
    """
    tables = root.tables("disturbance")
    seeds = np.random.SeedSequence(seed).spawn(len(tables))
    return Sum([_one_from_table(t, n_vehicles, dt, s) for t, s in zip(tables, seeds, strict=True)])
