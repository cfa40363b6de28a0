"""The math kernels of the error-state Kalman filter (``fcs.control.estimator``): plain float/ndarray code.

Quaternions are ``(w, x, y, z)``, Hamilton, rotating body FRD to NED (``heliform.kinematics``); the
error state is ``[dp, dv, dtheta, db_g, db_a]`` (15) with the attitude error local (body). Equation
numbers refer to J. Sola, "Quaternion kinematics for the error-state Kalman filter" (2017).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "N_ERR",
    "align_attitude",
    "heading",
    "process_noise",
    "quat_exp",
    "quat_matrix",
    "quat_mul",
    "skew",
    "transition_matrix",
]

N_ERR = 15
_P, _V, _TH, _BG, _BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
_I3 = np.eye(3)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]x``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body -> NED of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a (x) b``."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_exp(theta: np.ndarray) -> np.ndarray:
    """``Exp(theta)``: the quaternion of the rotation vector ``theta`` (rad), Sola eq. 101."""
    angle = math.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    if angle < 1e-12:
        return np.array([1.0, 0.5 * theta[0], 0.5 * theta[1], 0.5 * theta[2]])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * theta[0], s * theta[1], s * theta[2]])


def _rot_exp(theta: np.ndarray) -> np.ndarray:
    """Rotation matrix ``Exp([theta]x)`` (Rodrigues, Sola eq. 77)."""
    angle = math.sqrt(float(theta @ theta))
    K = skew(theta)
    if angle < 1e-12:
        return _I3 + K
    return _I3 + math.sin(angle) / angle * K + (1.0 - math.cos(angle)) / (angle * angle) * (K @ K)


def transition_matrix(dt: float, R: np.ndarray, accel_b: np.ndarray, gyro_b: np.ndarray) -> np.ndarray:
    """Error-state transition ``F_x`` over ``dt`` (Sola eq. 269, our order ``dp, dv, dtheta, db_g, db_a``).

    Parameters
    ----------
    dt : float
        s.
    R : (3, 3) float
        Attitude body -> NED at the start of the span.
    accel_b, gyro_b : (3,) float
        Bias-corrected specific force (m/s^2) and rate (rad/s), FRD.

    Returns
    -------
    (15, 15) ndarray
    """
    F = np.eye(N_ERR)
    F[_P, _V] = _I3 * dt
    F[_V, _TH] = -(R @ skew(accel_b)) * dt
    F[_V, _BA] = -R * dt
    F[_TH, _TH] = _rot_exp(gyro_b * dt).T
    F[_TH, _BG] = -_I3 * dt
    return F


def process_noise(dt: float, accel_noise: float, gyro_noise: float, gyro_bias_walk: float,
                  accel_bias_walk: float) -> np.ndarray:
    """Diagonal of ``F_i Q_i F_i^T`` over ``dt`` (Sola eq. 262 with noise densities), ``(15,)``.

    Parameters
    ----------
    dt : float
        s.
    accel_noise, gyro_noise : float
        White-noise densities, m/s^2/sqrt(Hz) and rad/s/sqrt(Hz).
    gyro_bias_walk, accel_bias_walk : float
        Bias random walks, rad/s/sqrt(s) and m/s^2/sqrt(s).
    """
    q = np.empty(N_ERR)
    q[_P] = 0.0
    q[_V] = accel_noise * accel_noise * dt
    q[_TH] = gyro_noise * gyro_noise * dt
    q[_BG] = gyro_bias_walk * gyro_bias_walk * dt
    q[_BA] = accel_bias_walk * accel_bias_walk * dt
    return q


def align_attitude(accel_frd: np.ndarray, mag_frd: np.ndarray | None,
                   earth_field: tuple[float, float, float]) -> tuple[float, float, float]:
    """Attitude of a vehicle at rest from its averaged accelerometer and magnetometer.

    At rest ``f_b = -g R^T e3``, so roll and pitch follow from the direction of ``f_b``; the yaw
    is the declination of ``earth_field`` minus the direction of the field levelled by them.

    Parameters
    ----------
    accel_frd : (3,) float
        Mean specific force, m/s^2, FRD.
    mag_frd : (3,) float or None
        Mean magnetic field, FRD (any unit); None gives yaw 0.
    earth_field : (3,) float
        Earth field NED, same unit.

    Returns
    -------
    (phi, theta, psi) : float
        Z-Y-X Euler angles, rad.
    """
    fx, fy, fz = float(accel_frd[0]), float(accel_frd[1]), float(accel_frd[2])
    phi = math.atan2(-fy, -fz)
    theta = math.atan2(fx, math.hypot(fy, fz))
    if mag_frd is None:
        return phi, theta, 0.0
    return phi, theta, heading(phi, theta, mag_frd, earth_field)


def heading(phi: float, theta: float, mag_frd: np.ndarray, earth_field: tuple[float, float, float]) -> float:
    """Yaw of a magnetometer sample given roll and pitch, rad in (-pi, pi]."""
    mx, my, mz = float(mag_frd[0]), float(mag_frd[1]), float(mag_frd[2])
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    # levelled field Ry(theta) Rx(phi) m_b = Rz(psi)^T m_ned
    level_x = ct * mx + st * (sf * my + cf * mz)
    level_y = cf * my - sf * mz
    psi = math.atan2(earth_field[1], earth_field[0]) - math.atan2(level_y, level_x)
    return math.atan2(math.sin(psi), math.cos(psi))
