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

Modules, one concept each: :mod:`~sitl.disturbances.base` (the interface and the sample),
:mod:`~sitl.disturbances.deterministic` (the paper's gust and torque, steady wind, the 1-cosine
gust), :mod:`~sitl.disturbances.turbulence` (filtered noise, Dryden), :mod:`~sitl.disturbances.composite`
(:class:`Sum`, :class:`FleetRows`) and :mod:`~sitl.disturbances.table` (the ``[[disturbance]]`` builder).
Every public name is importable from ``sitl.disturbances``.
"""

from sitl.disturbances.base import Disturbance, DisturbanceSample
from sitl.disturbances.composite import FleetRows, Sum
from sitl.disturbances.deterministic import OneCosineGust, PaperGust, PaperTorque, SteadyWind
from sitl.disturbances.table import disturbance_from_table
from sitl.disturbances.turbulence import DrydenTurbulence, FilteredNoise, dryden_parameters, dryden_psd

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
