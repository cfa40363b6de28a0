"""Hover trim of one airframe (theory.md section 2.6).

Six equations, ``R(Theta) f^b(u) + m g e3 = 0`` and ``tau^b(u) = 0``, in the six unknowns
``(T_M, T_T, a, b, phi, theta)`` at a given heading ``psi``, solved with
``scipy.optimize.root``. The residual is evaluated with the plant's own kernels
(:mod:`sitl.model`), so the trim is exact for the plant that integrates it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from heliform.airframe import P_G, P_MASS, Airframe
from sitl.model import N_STATES, body_force, body_torque, rotation

__all__ = ["HoverTrim", "hover_trim", "trim_residual"]


@dataclass(frozen=True)
class HoverTrim:
    """An exact hover equilibrium.

    Attributes
    ----------
    T_M_N, T_T_N : float
        Main- and tail-rotor thrust, N.
    a_rad, b_rad : float
        Longitudinal and lateral flapping, rad.
    phi_rad, theta_rad, psi_rad : float
        Trim attitude, rad (Z-Y-X); ``psi_rad`` is the requested heading.
    residual : float
        Euclidean norm of the six trim equations at the solution, N and N m mixed.
    """

    T_M_N: float
    T_T_N: float
    a_rad: float
    b_rad: float
    phi_rad: float
    theta_rad: float
    psi_rad: float
    residual: float

    def inputs(self) -> np.ndarray:
        """``(4,)`` trim inputs ``[T_M N, T_T N, a rad, b rad]``."""
        return np.array([self.T_M_N, self.T_T_N, self.a_rad, self.b_rad])

    def state(self, p_ned: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """``(12,)`` hover state at ``p_ned`` (m, NED): zero velocity and rates, trim attitude."""
        x = np.zeros(N_STATES)
        x[0:3] = p_ned
        x[6:9] = (self.phi_rad, self.theta_rad, self.psi_rad)
        return x

    def as_dict(self) -> dict[str, float]:
        """The trim as a JSON-ready dict (the fields printed by ``heli-sitl trim --json``)."""
        return {
            "T_M_N": self.T_M_N,
            "T_T_N": self.T_T_N,
            "a_rad": self.a_rad,
            "b_rad": self.b_rad,
            "phi_rad": self.phi_rad,
            "theta_rad": self.theta_rad,
            "residual": self.residual,
        }


def trim_residual(z: np.ndarray, prm: np.ndarray, psi: float = 0.0) -> np.ndarray:
    """The six hover equations.

    Parameters
    ----------
    z : (6,) float
        ``[T_M N, T_T N, a rad, b rad, phi rad, theta rad]``.
    prm : (N_PARAMS,) float
        Airframe vector.
    psi : float
        Heading, rad.

    Returns
    -------
    (6,) float
        ``[R f^b + m g e3 (N, NED), tau^b (N m, body)]``.
    """
    u = np.ascontiguousarray(z[:4], dtype=float)
    R = np.empty((3, 3))
    f = np.empty(3)
    tau = np.empty(3)
    rotation(float(z[4]), float(z[5]), float(psi), R)
    body_force(u, prm, f)
    body_torque(u, prm, tau)
    force = R @ f
    force[2] += prm[P_MASS] * prm[P_G]
    return np.concatenate([force, tau])


@functools.lru_cache(maxsize=64)
def hover_trim(airframe: Airframe, psi: float = 0.0) -> HoverTrim:
    """Solve the hover trim of ``airframe`` at heading ``psi``.

    Parameters
    ----------
    airframe : Airframe
        The (true) airframe.
    psi : float
        Heading, rad.

    Returns
    -------
    HoverTrim
        The solution; cached per (airframe, psi).

    Raises
    ------
    RuntimeError
        When the solver does not converge to a residual below 1e-8.
    """
    prm = airframe.vector()
    weight = airframe.mass_kg * airframe.g_mps2
    z0 = np.array([weight, 0.0, 0.0, 0.0, 0.0, 0.0])
    sol = root(trim_residual, z0, args=(prm, psi), method="hybr", options={"xtol": 1e-14})
    res = float(np.linalg.norm(trim_residual(sol.x, prm, psi)))
    if not sol.success and res > 1e-8:
        raise RuntimeError(
            f"hover trim of {airframe.name} did not converge: {sol.message} (residual {res:.3g})"
        )
    T_M, T_T, a, b, phi, theta = (float(v) for v in sol.x)
    return HoverTrim(T_M, T_T, a, b, phi, theta, float(psi), res)
