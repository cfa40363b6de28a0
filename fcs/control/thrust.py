"""From the commanded specific force to thrust and attitude (theory 3.2).

The outer loop commands ``u = -(T_M / m_hat) R(Theta_d) e3`` (m/s^2, NED). For a commanded
yaw psi_d, with u_z < 0 (thrust up):

.. code-block:: text

    T_M     = m_hat |u|
    phi_d   = asin( -(u_x sin psi_d - u_y cos psi_d) / |u| )
    theta_d = atan2( -(u_x cos psi_d + u_y sin psi_d), -u_z )
"""

from __future__ import annotations

import math

from heliform.jit import kernel

__all__ = ["saturate_specific_force", "thrust_attitude"]


@kernel
def saturate_specific_force(u, g: float, xy_max_g: float, z_min_g: float, z_max_g: float) -> None:
    """Clip ``u (3,)`` in place: ``|u_x|, |u_y| <= xy_max_g g``, ``u_z in [z_min_g g, z_max_g g]``.

    The reference limits are 0.5 g horizontally and ``u_z in [-2 g, -0.3 g]`` (theory 3.2).
    """
    lim = xy_max_g * g
    for k in range(2):
        if u[k] > lim:
            u[k] = lim
        elif u[k] < -lim:
            u[k] = -lim
    lo, hi = z_min_g * g, z_max_g * g
    if u[2] < lo:
        u[2] = lo
    elif u[2] > hi:
        u[2] = hi


@kernel
def thrust_attitude(u, psi_d: float, m_hat: float, tilt_max: float, out) -> None:
    """Main-rotor thrust and attitude command realising ``u``.

    Parameters
    ----------
    u : (3,) float
        Commanded specific force, m/s^2, NED; u_z < 0.
    psi_d : float
        Commanded yaw, rad.
    m_hat : float
        Nominal mass, kg.
    tilt_max : float
        Clip of |phi_d| and |theta_d|, rad.
    out : (3,) float
        Receives [T_M (N), phi_d (rad), theta_d (rad)].
    """
    norm = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    s, c = math.sin(psi_d), math.cos(psi_d)
    arg = -(u[0] * s - u[1] * c) / norm
    arg = min(1.0, max(-1.0, arg))
    phi = math.asin(arg)
    theta = math.atan2(-(u[0] * c + u[1] * s), -u[2])
    out[0] = m_hat * norm
    out[1] = min(tilt_max, max(-tilt_max, phi))
    out[2] = min(tilt_max, max(-tilt_max, theta))
