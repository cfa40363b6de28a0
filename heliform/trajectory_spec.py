"""The leader's reference trajectory as read from a scenario's ``[leader]`` table (plain data).

.. code-block:: toml

    [leader]
    type = "arc"            # theory 9.2: p0 = [R sin(w t), R (1 - cos(w t)), z0 + vz t]
    radius_m = 8.0
    omega_rad_s = 0.1
    z0_m = -10.0
    climb_rate_mps = 0.2    # positive climbs (z decreases)

:func:`parse_trajectory` validates the table into a :class:`TrajectorySpec`;
``fcs.control.trajectory.trajectory_from_spec`` builds the trajectory (the mathematics) from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from heliform.config import Table

__all__ = ["TRAJECTORY_TYPES", "TrajectorySpec", "parse_trajectory"]

#: The ``type`` values of a ``[leader]`` table.
TRAJECTORY_TYPES = ("arc", "figure8", "hover")


@dataclass(frozen=True)
class TrajectorySpec:
    """A validated leader trajectory: its type and its parameters.

    Attributes
    ----------
    kind : str
        One of :data:`TRAJECTORY_TYPES`.
    params : dict of str to float or tuple of float
        The fields of that trajectory, by name (``radius_m`` m, ``omega_rad_s`` rad/s, ``z0_m``
        m (NED, negative is up), ``climb_rate_mps`` m/s; ``a_m``, ``b_m`` m; ``position_ned_m``
        (3,) m), defaults filled in.
    """

    kind: str
    params: dict[str, Any] = field(default_factory=dict)


def parse_trajectory(t: Table) -> TrajectorySpec:
    """Validate a ``[leader]`` table (field errors name their line)."""
    kind = t.string("type", choices=TRAJECTORY_TYPES)
    if kind == "arc":
        t.reject_unknown({"type", "radius_m", "omega_rad_s", "z0_m", "climb_rate_mps"})
        return TrajectorySpec(kind, {
            "radius_m": t.number("radius_m", 8.0, ge=0.0), "omega_rad_s": t.number("omega_rad_s", 0.1),
            "z0_m": t.number("z0_m", -10.0), "climb_rate_mps": t.number("climb_rate_mps", 0.2),
        })
    if kind == "figure8":
        t.reject_unknown({"type", "a_m", "b_m", "omega_rad_s", "z0_m"})
        return TrajectorySpec(kind, {
            "a_m": t.number("a_m", 10.0, ge=0.0), "b_m": t.number("b_m", 6.0, ge=0.0),
            "omega_rad_s": t.number("omega_rad_s", 0.3), "z0_m": t.number("z0_m", -10.0),
        })
    t.reject_unknown({"type", "position_ned_m"})
    p = t.vector("position_ned_m", 3, default=[0.0, 0.0, -10.0])
    return TrajectorySpec(kind, {"position_ned_m": (p[0], p[1], p[2])})
