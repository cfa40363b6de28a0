"""Attitude kinematics shared by the plant and the controller (theory 1.3, 1.4).

Z-Y-X Euler angles ``(phi, theta, psi)``; ``R = Rz(psi) Ry(theta) Rx(phi)`` maps body (FRD) to
NED; ``Theta_dot = W(Theta) omega_b``. The plant (``sitl.model``) integrates with these and
the controller (``fcs.control.attitude``) inverts them, so both use this one definition.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.jit import kernel

__all__ = ["euler_rate_matrix", "euler_rate_matrix_dot", "euler_to_quaternion", "quaternion_to_euler", "rotation"]


@kernel
def rotation(phi: float, theta: float, psi: float, out33: np.ndarray) -> None:
    """Rotation matrix body -> NED, ``R = Rz(psi) Ry(theta) Rx(phi)`` (theory 1.3).

    Parameters
    ----------
    phi, theta, psi : float
        Roll, pitch, yaw, rad (Z-Y-X).
    out33 : (3, 3) float
        Written with R; ``v_ned = R @ v_body``.
    """
    cf = math.cos(phi)
    sf = math.sin(phi)
    ct = math.cos(theta)
    st = math.sin(theta)
    cp = math.cos(psi)
    sp = math.sin(psi)
    out33[0, 0] = ct * cp
    out33[0, 1] = sf * st * cp - cf * sp
    out33[0, 2] = cf * st * cp + sf * sp
    out33[1, 0] = ct * sp
    out33[1, 1] = sf * st * sp + cf * cp
    out33[1, 2] = cf * st * sp - sf * cp
    out33[2, 0] = -st
    out33[2, 1] = sf * ct
    out33[2, 2] = cf * ct


@kernel
def euler_rate_matrix(phi: float, theta: float, out33: np.ndarray) -> None:
    """Euler-rate matrix W with ``Theta_dot = W omega_b`` (theory 1.4).

    Parameters
    ----------
    phi, theta : float
        Roll and pitch, rad; singular at ``theta = +-pi/2``.
    out33 : (3, 3) float
        Written with W, 1/1 (rad/s per rad/s).
    """
    cf = math.cos(phi)
    sf = math.sin(phi)
    ct = math.cos(theta)
    tt = math.tan(theta)
    out33[0, 0] = 1.0
    out33[0, 1] = sf * tt
    out33[0, 2] = cf * tt
    out33[1, 0] = 0.0
    out33[1, 1] = cf
    out33[1, 2] = -sf
    out33[2, 0] = 0.0
    out33[2, 1] = sf / ct
    out33[2, 2] = cf / ct


@kernel
def euler_rate_matrix_dot(
    phi: float, theta: float, phidot: float, thetadot: float, out33: np.ndarray
) -> None:
    """Analytic time derivative of W (theory 1.4), needed for ``Theta_ddot``.

    Parameters
    ----------
    phi, theta : float
        Roll and pitch, rad.
    phidot, thetadot : float
        Their rates, rad/s.
    out33 : (3, 3) float
        Written with dW/dt, 1/s.
    """
    cf = math.cos(phi)
    sf = math.sin(phi)
    ct = math.cos(theta)
    st = math.sin(theta)
    tt = st / ct
    sec2 = 1.0 / (ct * ct)
    out33[0, 0] = 0.0
    out33[0, 1] = cf * phidot * tt + sf * sec2 * thetadot
    out33[0, 2] = -sf * phidot * tt + cf * sec2 * thetadot
    out33[1, 0] = 0.0
    out33[1, 1] = -sf * phidot
    out33[1, 2] = -cf * phidot
    out33[2, 0] = 0.0
    out33[2, 1] = (cf * phidot + sf * tt * thetadot) / ct
    out33[2, 2] = (-sf * phidot + cf * tt * thetadot) / ct


def euler_to_quaternion(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Unit quaternion ``(w, x, y, z)`` of the Z-Y-X Euler angles (rotation body -> NED, MAVLink order)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles ``(phi, theta, psi)`` of a quaternion ``(w, x, y, z)`` (normalised first)."""
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm > 0.0:
        raise ValueError("quaternion of zero norm")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = s if s < 1.0 else 1.0  # max(-1, min(1, s)) without the calls (a hot path)
    theta = math.asin(s if s > -1.0 else -1.0)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi
