"""The math kernels of the error-state Kalman filter (``fcs.control.estimator``): plain float/ndarray code.

Quaternions are ``(w, x, y, z)``, Hamilton, rotating body FRD to NED (``heliform.kinematics``); the
error state is ``[dp, dv, dtheta, db_g, db_a, db_m]`` (18: the standard 15 and the magnetometer's
hard-iron offset) with the attitude error local (body). Equation
numbers refer to J. Sola, "Quaternion kinematics for the error-state Kalman filter" (2017).
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.eskf_linalg import gain_transposed, sandwich_block, sandwich_transition, symmetrise, times_transpose
from heliform.jit import kernel

__all__ = [
    "N_ERR",
    "align_attitude",
    "coast_covariance",
    "correct_reference",
    "eskf_correct",
    "eskf_fuse_mag",
    "eskf_gate",
    "eskf_innovation",
    "eskf_propagate",
    "eskf_update",
    "heading",
    "mag_measurement",
    "mag_measurement_reference",
    "process_noise",
    "quat_exp",
    "quat_matrix",
    "quat_mul",
    "skew",
    "transition_matrix",
    "turn_at",
]

N_ERR = 18
_P, _V, _TH, _BG, _BA, _BM = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18)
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
    """Error-state transition ``F_x`` over ``dt`` (Sola eq. 269, our order ``dp, dv, dtheta, db_g, db_a, db_m``;
    the hard-iron offset ``db_m`` is constant).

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
    (18, 18) ndarray
    """
    F = np.eye(N_ERR)
    F[_P, _V] = _I3 * dt
    F[_V, _TH] = -(R @ skew(accel_b)) * dt
    F[_V, _BA] = -R * dt
    F[_TH, _TH] = _rot_exp(gyro_b * dt).T
    F[_TH, _BG] = -_I3 * dt
    return F


def process_noise(dt: float, accel_noise: float, gyro_noise: float, gyro_bias_walk: float,
                  accel_bias_walk: float, mag_bias_walk: float = 0.0) -> np.ndarray:
    """Diagonal of ``F_i Q_i F_i^T`` over ``dt`` (Sola eq. 262 with noise densities), ``(18,)``.

    Parameters
    ----------
    dt : float
        s.
    accel_noise, gyro_noise : float
        White-noise densities, m/s^2/sqrt(Hz) and rad/s/sqrt(Hz).
    gyro_bias_walk, accel_bias_walk, mag_bias_walk : float
        Bias random walks, rad/s/sqrt(s), m/s^2/sqrt(s) and gauss/sqrt(s).
    """
    q = np.empty(N_ERR)
    q[_P] = 0.0
    q[_V] = accel_noise * accel_noise * dt
    q[_TH] = gyro_noise * gyro_noise * dt
    q[_BG] = gyro_bias_walk * gyro_bias_walk * dt
    q[_BA] = accel_bias_walk * accel_bias_walk * dt
    q[_BM] = mag_bias_walk * mag_bias_walk * dt
    return q


def coast_covariance(P: np.ndarray, dt: float, accel_sigma: float, rate_sigma: float) -> np.ndarray:
    """The covariance after ``dt`` without IMU samples: position on the velocity, velocity and attitude
    variances grown by a 1-sigma unknown acceleration ``accel_sigma`` (m/s^2) and rate ``rate_sigma`` (rad/s)."""
    F = np.eye(N_ERR)
    F[_P, _V] = _I3 * dt
    P = F @ P @ F.T
    P[_V, _V] += _I3 * (accel_sigma * dt) ** 2
    P[_TH, _TH] += _I3 * (rate_sigma * dt) ** 2
    return 0.5 * (P + P.T)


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


# -- compiled kernels ------------------------------------------------------------------------------
# The predict step runs every filter period for every follower (and again for every step of the
# history a delayed fix rewinds), and its numpy form (a dozen small-array allocations and two dense
# 18x18 products) would dominate the cost of a sensor feed. These kernels do the same arithmetic with
# scalar loops; ``fcs.control.estimator`` calls them when ``heliform.jit`` compiles, and keeps the
# numpy code above as the reference path otherwise (the loops would be slow as plain Python).
# Products skip the structural zeros of F, I - K H and G: adding an exact zero changes no sum.


@kernel
def rotation_at(v, k, R):
    """``R <- `` the rotation matrix of the unit quaternion ``v[k:k + 4]``."""
    qw, qx, qy, qz = v[k], v[k + 1], v[k + 2], v[k + 3]
    R[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    R[0, 1] = 2.0 * (qx * qy - qw * qz)
    R[0, 2] = 2.0 * (qx * qz + qw * qy)
    R[1, 0] = 2.0 * (qx * qy + qw * qz)
    R[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
    R[1, 2] = 2.0 * (qy * qz - qw * qx)
    R[2, 0] = 2.0 * (qx * qz - qw * qy)
    R[2, 1] = 2.0 * (qy * qz + qw * qx)
    R[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)


@kernel
def eskf_propagate(x, P, dt, accel, gyro, gravity, q_diag):
    """Nominal kinematics and covariance over ``dt`` in place (Sola eqs. 260 and 269-270).

    Parameters
    ----------
    x : (19,) float
        Nominal state ``[p, v, q, b_g, b_a, b_m]``, updated in place.
    P : (18, 18) float
        Error-state covariance, updated in place (symmetrised).
    dt : float
        s.
    accel, gyro : (3,) float
        Specific force m/s^2 and rate rad/s, FRD (biases not removed).
    gravity : float
        m/s^2, along +z NED.
    q_diag : (18,) float
        Diagonal process noise over ``dt`` (:func:`process_noise`).
    """
    n = P.shape[0]
    R = np.empty((3, 3))
    rotation_at(x, 6, R)
    a0, a1, a2 = accel[0] - x[13], accel[1] - x[14], accel[2] - x[15]
    w0, w1, w2 = gyro[0] - x[10], gyro[1] - x[11], gyro[2] - x[12]
    for i in range(3):
        a_n = R[i, 0] * a0 + R[i, 1] * a1 + R[i, 2] * a2
        if i == 2:
            a_n += gravity
        x[i] += x[3 + i] * dt + 0.5 * a_n * dt * dt
        x[3 + i] += a_n * dt
    t0, t1, t2 = w0 * dt, w1 * dt, w2 * dt
    angle = _turn_quaternion(x, t0, t1, t2)
    # F (Sola eq. 269) is the identity but for its rows 0-8: dt on dv (rows 0-2), A = -R [a_b]x dt on dtheta and
    # B = -R dt on db_a (rows 3-5), E = Exp([w dt]x)^T on dtheta and -dt on db_g (rows 6-8)
    A, B, E = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    K = np.empty((3, 3))  # skew(a_b)
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -a2, a1
    K[1, 0], K[1, 1], K[1, 2] = a2, 0.0, -a0
    K[2, 0], K[2, 1], K[2, 2] = -a1, a0, 0.0
    for i in range(3):
        for j in range(3):
            A[i, j] = -(R[i, 0] * K[0, j] + R[i, 1] * K[1, j] + R[i, 2] * K[2, j]) * dt
            B[i, j] = -R[i, j] * dt
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -t2, t1
    K[1, 0], K[1, 1], K[1, 2] = t2, 0.0, -t0
    K[2, 0], K[2, 1], K[2, 2] = -t1, t0, 0.0
    if angle < 1e-12:
        c1, c2 = 1.0, 0.0
    else:
        c1, c2 = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    for j in range(3):  # Rodrigues
        for i in range(3):
            kk = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            E[j, i] = (1.0 if i == j else 0.0) + c1 * K[i, j] + c2 * kk
    sandwich_transition(P, dt, A, B, E)
    for i in range(n):
        P[i, i] += q_diag[i]
    symmetrise(P)


@kernel
def eskf_innovation(P, H, noise_var, PHt, S):
    """``P H^T`` and the innovation covariance ``S = H P H^T + diag(noise_var)``.

    Parameters
    ----------
    P : (18, 18) float
    H : (m, 18) float
    noise_var : (m,) float
    PHt : (18, m) float
        Receives ``P H^T``.
    S : (m, m) float
        Receives ``S``.
    """
    n, m = P.shape[0], H.shape[0]
    times_transpose(P, H, PHt)
    for r in range(m):
        for c in range(m):
            acc = 0.0
            for k in range(n):
                h = H[r, k]
                if h != 0.0:
                    acc += h * PHt[k, c]
            S[r, c] = acc + (noise_var[r] if r == c else 0.0)


@kernel
def eskf_gate(P, H, residual, noise_var, gate, PHt, S, variance, ratio):
    """:func:`eskf_innovation`, then EKF2's test ratios ``residual^2 / (gate^2 variance)``; True if all are <= 1.

    Parameters
    ----------
    P, H, noise_var, PHt, S
        As :func:`eskf_innovation`.
    residual : (m,) float
        Measurement minus prediction.
    gate : float
        Gate, standard deviations.
    variance, ratio : (m,) float
        Receive the innovation variances ``diag(S)`` and the test ratios.
    """
    eskf_innovation(P, H, noise_var, PHt, S)
    accepted = True
    for r in range(H.shape[0]):
        variance[r] = S[r, r]
        ratio[r] = residual[r] * residual[r] / (gate * gate * S[r, r])
        if not ratio[r] <= 1.0:
            accepted = False
    return accepted


def mag_measurement_reference(x: np.ndarray, earth_field: np.ndarray, mag: np.ndarray, H: np.ndarray,
                              residual: np.ndarray) -> None:
    """Numpy reference of :func:`mag_measurement` (the same arguments)."""
    m0 = quat_matrix(x[6:10]).T @ earth_field
    H[:, _TH] = skew(m0)
    H[:, _BM] = _I3
    residual[:] = mag - (m0 + x[16:19])


@kernel
def mag_measurement(x, earth_field, mag, H, residual):
    """The field vector's model (``fcs.control.estimator.Estimator._fuse_mag_now``): ``residual = mag - (R^T m_n
    + b_m)`` and the non-zero blocks of ``H`` (3, 18): ``[R^T m_n]x`` on ``dtheta``, ``I`` on ``db_m``.

    Parameters
    ----------
    x : (19,) float
        Nominal state.
    earth_field, mag : (3,) float
        Earth field NED and the sample FRD, gauss.
    H : (3, 18) float
        Zero outside the blocks written.
    residual : (3,) float
        Receives the residual.
    """
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    e0, e1, e2 = earth_field[0], earth_field[1], earth_field[2]
    # m0 = R^T e (the columns of R dotted with e)
    m0 = (1.0 - 2.0 * (qy * qy + qz * qz)) * e0 + 2.0 * (qx * qy + qw * qz) * e1 + 2.0 * (qx * qz - qw * qy) * e2
    m1 = 2.0 * (qx * qy - qw * qz) * e0 + (1.0 - 2.0 * (qx * qx + qz * qz)) * e1 + 2.0 * (qy * qz + qw * qx) * e2
    m2 = 2.0 * (qx * qz + qw * qy) * e0 + 2.0 * (qy * qz - qw * qx) * e1 + (1.0 - 2.0 * (qx * qx + qy * qy)) * e2
    H[0, 6], H[0, 7], H[0, 8] = 0.0, -m2, m1
    H[1, 6], H[1, 7], H[1, 8] = m2, 0.0, -m0
    H[2, 6], H[2, 7], H[2, 8] = -m1, m0, 0.0
    for i in range(3):
        H[i, 15 + i] = 1.0
    residual[0] = mag[0] - (m0 + x[16])
    residual[1] = mag[1] - (m1 + x[17])
    residual[2] = mag[2] - (m2 + x[18])


@kernel
def eskf_correct(x, P, H, residual, noise_var, PHt, S):
    """Fuse an accepted measurement in place: gain, injection, reset (Sola 6.1-6.3), Joseph form.

    Parameters
    ----------
    x : (19,) float
        Nominal state, updated in place.
    P : (18, 18) float
        Covariance, updated in place.
    H : (m, 18) float
    residual, noise_var : (m,) float
    PHt, S : (18, m), (m, m) float
        As given by :func:`eskf_innovation`.
    """
    n, m = P.shape[0], H.shape[0]
    B = gain_transposed(PHt, S)  # K^T (m, n)
    dx = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for r in range(m):
            acc += B[r, i] * residual[r]
        dx[i] = acc
    # Joseph form (I - K H) P (I - K H)^T + K R K^T, in O(m n^2) and in place: M = (I - K H) P = P - K (P H^T)^T
    # (P is symmetric; H P kept aside), then M (I - K H)^T + K R K^T = M - (M H^T - K R) K^T
    # (each element's terms are taken in increasing r; the loops over j run along rows, and vectorise)
    HP = PHt.T.copy()  # (m, n)
    for i in range(n):
        for r in range(m):
            b = B[r, i]
            for j in range(n):
                P[i, j] -= b * HP[r, j]
    C = np.empty((n, m))
    times_transpose(P, H, C)
    for i in range(n):
        for r in range(m):
            C[i, r] -= B[r, i] * noise_var[r]
    for i in range(n):
        for r in range(m):
            c = C[i, r]
            for j in range(n):
                P[i, j] -= c * B[r, j]
    # injection
    for i in range(6):
        x[i] += dx[i]
    t0, t1, t2 = dx[6], dx[7], dx[8]
    _turn_quaternion(x, t0, t1, t2)
    for i in range(n - 9):  # the biases: gyro, accel, hard iron
        x[10 + i] += dx[9 + i]
    # reset Jacobian G = I with I - [dtheta/2]x in the attitude block: G P G^T changes rows and columns 6-8 only
    h0, h1, h2 = 0.5 * t0, 0.5 * t1, 0.5 * t2
    G = np.empty((3, 3))
    G[0, 0], G[0, 1], G[0, 2] = 1.0, h2, -h1
    G[1, 0], G[1, 1], G[1, 2] = -h2, 1.0, h0
    G[2, 0], G[2, 1], G[2, 2] = h1, -h0, 1.0
    sandwich_block(6, G, P)
    symmetrise(P)


def correct_reference(x: np.ndarray, P: np.ndarray, H: np.ndarray, residual: np.ndarray, noise_var: np.ndarray,
                      PHt: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Numpy reference of :func:`eskf_correct`: ``x`` updated in place, the new covariance returned."""
    K = np.linalg.solve(S, PHt.T).T
    dx = K @ residual
    IKH = np.eye(N_ERR) - K @ H
    P = IKH @ P @ IKH.T + (K * noise_var) @ K.T
    x[0:6] += dx[0:6]
    q = quat_mul(x[6:10], quat_exp(dx[_TH]))
    x[6:10] = q / math.sqrt(float(q @ q))
    x[10:19] += dx[9:18]
    G = np.eye(N_ERR)
    G[_TH, _TH] = _I3 - skew(0.5 * dx[_TH])
    P = G @ P @ G.T
    return 0.5 * (P + P.T)


@kernel
def _turn_quaternion(x, t0, t1, t2):
    """``q <- q (x) Exp(theta)`` normalised, ``q = x[6:10]`` (quat_mul of quat_exp); returns ``|theta|``."""
    return turn_at(x, 6, t0, t1, t2)


@kernel
def turn_at(x, k, t0, t1, t2):
    """``q <- q (x) Exp(theta)`` normalised, ``q = x[k:k + 4]``; returns ``|theta|``."""
    angle = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if angle < 1e-12:
        ew, ex, ey, ez = 1.0, 0.5 * t0, 0.5 * t1, 0.5 * t2
    else:
        s = math.sin(0.5 * angle) / angle
        ew, ex, ey, ez = math.cos(0.5 * angle), s * t0, s * t1, s * t2
    qw, qx, qy, qz = x[k], x[k + 1], x[k + 2], x[k + 3]
    nw = qw * ew - qx * ex - qy * ey - qz * ez
    nx = qw * ex + qx * ew + qy * ez - qz * ey
    ny = qw * ey - qx * ez + qy * ew + qz * ex
    nz = qw * ez + qx * ey - qy * ex + qz * ew
    norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    x[k], x[k + 1], x[k + 2], x[k + 3] = nw / norm, nx / norm, ny / norm, nz / norm
    return angle


@kernel
def eskf_update(x, P, H, residual, noise_var, gate, variance, ratio):
    """``Estimator._update``'s compiled part: gate (:func:`eskf_gate`, ``variance`` and
    ``ratio`` (m,) written) and, when accepted, correct ``x`` and ``P`` (``eskf_correct``); True if accepted."""
    m, n = H.shape[0], P.shape[0]
    PHt, S = np.empty((n, m)), np.empty((m, m))
    accepted = eskf_gate(P, H, residual, noise_var, gate, PHt, S, variance, ratio)
    if accepted:
        eskf_correct(x, P, H, residual, noise_var, PHt, S)
    return accepted


@kernel
def eskf_fuse_mag(x, P, earth_field, mag, noise_var, gate, residual, variance, ratio):
    """``Estimator._fuse_mag_now``'s compiled part: the field's model (:func:`mag_measurement`, ``residual`` (3,)
    written), then :func:`eskf_update`; True if accepted."""
    H = np.zeros((3, P.shape[0]))
    mag_measurement(x, earth_field, mag, H, residual)
    return eskf_update(x, P, H, residual, noise_var, gate, variance, ratio)
