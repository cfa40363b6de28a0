"""Ground contact: a flat ground at ``z_ned = 0`` that a fleet can stand on.

Pure computation (a :func:`heliform.jit.kernel`), applied to the states *after* each RK4 step
(:class:`sitl.fleet.FleetPlant` with ``ground=True``). Per vehicle, with ``z = p_ned[2]`` (m,
positive down) and ``w = v_ned[2]`` (m/s, positive down):

- **free** when ``z < 0`` (above the ground) or ``w < 0`` (moving up): untouched;
- otherwise the vehicle is **in contact** (at or below the ground, not moving up):

  - if the vertical component of its main-rotor force does not exceed its weight,
    ``T_up <= m g``, it is **held**: ``z = 0``, ``v_ned = 0``, ``omega_b = 0``,
    ``phi = theta = 0``; ``psi``, north and east are kept (those of the step's end when it just
    touched down, those of the step's start when it was already on the ground, so a vehicle
    standing on the ground does not creep or turn under the torques and side forces of a
    step);
  - if it does (it is lifting but a disturbance pushed it down), only the normal reaction acts:
    ``z = 0`` and ``w = 0``, the rest untouched. From rest, such a vehicle climbs away in the
    next step.

``T_up = -(R f_M)_z`` with the main-rotor force ``f_M = [-T_M sin a, T_M sin b, -T_M cos a cos b]``
(theory 2.2, body FRD, without the tail rotor) and ``R`` the body -> NED rotation at the current
attitude: for a held (level) vehicle ``T_up = T_M cos a cos b``. A vehicle resting on the ground
with zero thrust therefore stays at ``z = 0`` exactly, and one given more than hover thrust lifts off.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.airframe import P_G, P_MASS
from heliform.jit import kernel

__all__ = ["ground_contact", "main_rotor_lift"]


@kernel
def main_rotor_lift(x: np.ndarray, u: np.ndarray) -> float:
    """Upward (``-z_ned``) component of the main-rotor force of one vehicle.

    Parameters
    ----------
    x : (12,) float
        State ``[p_ned m, v_ned m/s, euler rad, omega_b rad/s]``; only the attitude is used.
    u : (4,) float
        Applied inputs ``[T_M N, T_T N, a rad, b rad]``.

    Returns
    -------
    float
        ``-(R f_M)_z``, N (positive up).
    """
    T_M = u[0]
    a = u[2]
    b = u[3]
    fx = -T_M * math.sin(a)
    fy = T_M * math.sin(b)
    fz = -T_M * math.cos(a) * math.cos(b)
    cf = math.cos(x[6])
    sf = math.sin(x[6])
    ct = math.cos(x[7])
    st = math.sin(x[7])
    return -(-st * fx + sf * ct * fy + cf * ct * fz)


@kernel
def ground_contact(x: np.ndarray, x_before: np.ndarray, u: np.ndarray, prm: np.ndarray,
                   on_ground: np.ndarray) -> None:
    """Apply the ground to N vehicles, in place (see the module docstring).

    Parameters
    ----------
    x : (N, 12) float
        States after the step; contact rows are overwritten.
    x_before : (N, 12) float
        States at the start of the step (north, east and psi of a vehicle that was on the
        ground are taken from here); may be ``x`` itself outside a step.
    u : (N, 4) float
        Inputs applied during the step ``[T_M N, T_T N, a rad, b rad]``.
    prm : (N, N_PARAMS) float
        Airframe vectors (mass ``P_MASS`` kg and gravity ``P_G`` m/s^2 are used).
    on_ground : (N,) bool
        In: contact before the step; out: contact after it.
    """
    for i in range(x.shape[0]):
        xi = x[i]
        if xi[2] < 0.0 or xi[5] < 0.0:
            on_ground[i] = False
            continue
        was_on_ground = on_ground[i]
        on_ground[i] = True
        xi[2] = 0.0
        xi[5] = 0.0
        if main_rotor_lift(xi, u[i]) > prm[i, P_MASS] * prm[i, P_G]:
            continue
        if was_on_ground:
            xi[0] = x_before[i, 0]
            xi[1] = x_before[i, 1]
            xi[8] = x_before[i, 8]
        xi[3] = 0.0
        xi[4] = 0.0
        xi[6] = 0.0
        xi[7] = 0.0
        xi[9] = 0.0
        xi[10] = 0.0
        xi[11] = 0.0
