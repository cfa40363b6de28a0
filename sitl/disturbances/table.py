"""The ``[[disturbance]]`` tables of a scenario file: :func:`disturbance_from_table`."""

from __future__ import annotations

import numpy as np

from heliform.config import Table
from sitl.disturbances.base import QUANTITIES, Disturbance
from sitl.disturbances.composite import Sum
from sitl.disturbances.deterministic import OneCosineGust, PaperGust, PaperTorque, SteadyWind
from sitl.disturbances.turbulence import KNOT_MPS, DrydenTurbulence, FilteredNoise

__all__ = ["disturbance_from_table"]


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
        quantity = t.string("quantity", choices=QUANTITIES)
        rms = t.vector("rms", 3)
        if min(rms) < 0.0:
            raise t.error("rms", f"= {rms}: elements must be >= 0")
        return FilteredNoise(rms, t.number("time_scale_s", gt=0.0), n_vehicles, dt, seed, quantity)
    if kind == "one_cosine":
        t.reject_unknown({"type", "quantity", "start_s", "duration_s", "amplitude"})
        quantity = t.string("quantity", choices=QUANTITIES)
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
        wind20_mps=t.number("wind20_mps", 15.0 * KNOT_MPS, ge=0.0),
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
