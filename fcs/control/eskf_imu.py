"""The IMU-rate kernels of the onboard estimator (``fcs.control.estimator``): PX4 EKF2's split of the rates.

EKF2 runs its filter (covariance prediction, history for delayed measurements, fusion) at a filter
period (``EKF2_PREDICT_US``, 10 ms) on IMU samples accumulated into a delta angle and a delta
velocity (``ImuDownSampler``), and an output predictor integrates the nominal state at every IMU
sample from the filter's (``OutputPredictor``), which the controller reads. Here:
:func:`eskf_imu_sample` does both for one sample (:func:`imu_sample_reference` is its numpy reference),
:func:`span_means` turns the accumulators into the mean samples of one filter step, :func:`eskf_output`
gives the controller's state, :func:`notch_step` the rate notch on it. Quaternions ``(w, x, y, z)``,
body FRD to NED, as in :mod:`fcs.control.eskf_math`.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.eskf_math import quat_exp, quat_matrix, quat_mul, rotation_at, turn_at
from heliform.jit import kernel
from heliform.kinematics import quaternion_to_euler

__all__ = ["eskf_imu_sample", "eskf_output", "eskf_span_means", "estimation_error_add", "imu_sample_reference",
           "integrate_nominal", "notch_step", "output_reference", "quat_log", "span_means"]

# -- the IMU rate: down-sampler and output predictor (EKF2's ImuDownSampler and OutputPredictor) ---------
def integrate_nominal(x: np.ndarray, dt: float, accel: np.ndarray, gyro: np.ndarray, gravity: float) -> None:
    """Nominal kinematics over ``dt`` in place (Sola eq. 260), numpy reference of the kernels' arithmetic.

    Parameters
    ----------
    x : (19,) float
        Nominal state ``[p, v, q, b_g, b_a, b_m]``; its biases are removed from the samples.
    dt : float
        s.
    accel, gyro : (3,) float
        Specific force m/s^2 and rate rad/s, FRD (biases not removed).
    gravity : float
        m/s^2, along +z NED.
    """
    a_n = quat_matrix(x[6:10]) @ (accel - x[13:16])
    a_n[2] += gravity
    x[0:3] += x[3:6] * dt + 0.5 * a_n * dt * dt
    x[3:6] += a_n * dt
    q = quat_mul(x[6:10], quat_exp((gyro - x[10:13]) * dt))
    x[6:10] = q / math.sqrt(float(q @ q))


def imu_sample_reference(x: np.ndarray, acc: np.ndarray, prev: np.ndarray, accel: np.ndarray, gyro: np.ndarray,
                         dt: float, gravity: float) -> float:
    """Numpy reference of :func:`eskf_imu_sample` (the same arguments and result)."""
    if prev[6] > 0.0:
        a_mid, w_mid = 0.5 * (accel + prev[0:3]), 0.5 * (gyro + prev[3:6])
    else:
        a_mid, w_mid = accel.copy(), gyro.copy()
    prev[0:3], prev[3:6], prev[6] = accel, gyro, 1.0
    a_b, w_b = a_mid - x[13:16], w_mid - x[10:13]
    R_before = quat_matrix(acc[4:8])
    q = quat_mul(acc[4:8], quat_exp(w_b * dt))
    acc[4:8] = q / math.sqrt(float(q @ q))
    acc[0] += dt
    acc[1:4] += 0.5 * (R_before + quat_matrix(acc[4:8])) @ a_b * dt
    integrate_nominal(x, dt, a_mid, w_mid, gravity)
    return float(acc[0])


def quat_log(q: np.ndarray) -> np.ndarray:
    """``Log(q)``: the rotation vector (rad) of a unit quaternion ``(w, x, y, z)``, the inverse of :func:`quat_exp`."""
    v = math.sqrt(float(q[1] * q[1] + q[2] * q[2] + q[3] * q[3]))
    if v < 1e-12:
        return 2.0 * np.array([q[1], q[2], q[3]])
    return 2.0 * math.atan2(v, float(q[0])) / v * np.array([q[1], q[2], q[3]])


def span_means(acc: np.ndarray, x: np.ndarray, accel: np.ndarray, gyro: np.ndarray) -> float:
    """The span ``T`` (s) of the accumulators ``acc`` (:func:`eskf_imu_sample`, then reset) and, into ``accel``
    and ``gyro`` (3,), its mean specific force and rate (the biases of ``x`` added back), such that a predict over
    ``T`` from the span's start gives its delta velocity and delta angle: ``dv / T + b_a``, ``Log(dq) / T + b_g``.
    Numpy reference of :func:`eskf_span_means`."""
    span = float(acc[0])
    accel[:] = acc[1:4] / span + x[13:16]
    gyro[:] = quat_log(acc[4:8]) / span + x[10:13]
    acc[:] = 0.0
    acc[4] = 1.0
    return span


@kernel
def eskf_imu_sample(x, acc, prev, accel, gyro, dt, gravity):
    """One IMU sample: its trapezoid into the filter's accumulators and the output predictor's state.

    The mean of the samples at both ends of the span ``dt`` (a trapezoid, second order in ``dt``), biases
    removed, integrates the output predictor's nominal state ``x`` over ``dt`` (EKF2's ``OutputPredictor``:
    the state the controller reads at every IMU sample) and is accumulated for the filter's next step
    (EKF2's ``ImuDownSampler``): the rotation ``dq`` since the span's start, and the delta velocity in
    the body frame of the span's start, each sample's rotated by the mean of ``dq`` before and after it
    (so a turning vehicle's specific force is not read in a frame up to a span old).

    Parameters
    ----------
    x : (19,) float
        The output predictor's nominal state, integrated in place (its biases are removed from the samples).
    acc : (8,) float
        ``[span s, delta velocity (3) m/s, dq (4)]`` since the filter's last step (``[0, 0, 0, 0, 1, 0, 0, 0]``
        at it), updated.
    prev : (7,) float
        The previous sample ``[accel(3), gyro(3), 1.0]`` (``prev[6] = 0``: none yet), replaced by this one.
    accel, gyro : (3,) float
        Specific force m/s^2 and rate rad/s, FRD, taken ``dt`` after the previous sample.
    dt : float
        s.
    gravity : float
        m/s^2, along +z NED.

    Returns
    -------
    float
        The span accumulated since the filter's last step, s.
    """
    a_mid = np.empty(3)
    w_mid = np.empty(3)
    has_prev = prev[6] > 0.0
    for i in range(3):
        a_mid[i] = 0.5 * (accel[i] + prev[i]) if has_prev else accel[i]
        w_mid[i] = 0.5 * (gyro[i] + prev[3 + i]) if has_prev else gyro[i]
        prev[i], prev[3 + i] = accel[i], gyro[i]
    prev[6] = 1.0
    a0, a1, a2 = a_mid[0] - x[13], a_mid[1] - x[14], a_mid[2] - x[15]
    t0, t1, t2 = (w_mid[0] - x[10]) * dt, (w_mid[1] - x[11]) * dt, (w_mid[2] - x[12]) * dt
    # the delta velocity, in the span's start frame: 0.5 (R(dq) + R(dq Exp(w dt))) a dt
    R = np.empty((3, 3))
    rotation_at(acc, 4, R)
    for i in range(3):
        acc[1 + i] += 0.5 * (R[i, 0] * a0 + R[i, 1] * a1 + R[i, 2] * a2) * dt
    turn_at(acc, 4, t0, t1, t2)
    rotation_at(acc, 4, R)
    for i in range(3):
        acc[1 + i] += 0.5 * (R[i, 0] * a0 + R[i, 1] * a1 + R[i, 2] * a2) * dt
    acc[0] += dt
    # the output predictor (as eskf_propagate's nominal part)
    rotation_at(x, 6, R)
    for i in range(3):
        a_n = R[i, 0] * a0 + R[i, 1] * a1 + R[i, 2] * a2
        if i == 2:
            a_n += gravity
        x[i] += x[3 + i] * dt + 0.5 * a_n * dt * dt
        x[3 + i] += a_n * dt
    turn_at(x, 6, t0, t1, t2)
    return acc[0]


@kernel
def eskf_span_means(acc, x, accel, gyro):
    """:func:`span_means`, compiled (the same arguments and result)."""
    span = acc[0]
    v = math.sqrt(acc[5] * acc[5] + acc[6] * acc[6] + acc[7] * acc[7])
    scale = 2.0 if v < 1e-12 else 2.0 * math.atan2(v, acc[4]) / v
    for i in range(3):
        accel[i] = acc[1 + i] / span + x[13 + i]
        gyro[i] = scale * acc[5 + i] / span + x[10 + i]
    for i in range(8):
        acc[i] = 1.0 if i == 4 else 0.0
    return span


@kernel
def estimation_error_add(t_s, x_hat, truth, after_s, counts, sq, top):
    """One sample of :class:`fcs.control.sensing.EstimationError`: ``|p_hat - p|``, ``|v_hat - v|`` and the
    attitude error angle (of the Z-Y-X Euler angles' quaternions) into the windows starting after ``after_s``.

    Parameters
    ----------
    t_s : float
        Time, s.
    x_hat, truth : (12,) float
        ``[p, v, euler, omega_b]``.
    after_s : (W,) float
        Window starts, s.
    counts, sq, top : (W,) and (W, 3) float
        Samples, sums of squares and maxima per window, updated.
    """
    dp = math.sqrt((x_hat[0] - truth[0]) ** 2 + (x_hat[1] - truth[1]) ** 2 + (x_hat[2] - truth[2]) ** 2)
    dv = math.sqrt((x_hat[3] - truth[3]) ** 2 + (x_hat[4] - truth[4]) ** 2 + (x_hat[5] - truth[5]) ** 2)
    qa = np.empty(4)
    qb = np.empty(4)
    _euler_quaternion(x_hat[6], x_hat[7], x_hat[8], qa)
    _euler_quaternion(truth[6], truth[7], truth[8], qb)
    dot = qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3]
    da = 2.0 * math.acos(min(1.0, abs(dot)))
    for w in range(after_s.shape[0]):
        if t_s > after_s[w]:
            counts[w] += 1.0
            for k, e in enumerate((dp, dv, da)):
                sq[w, k] += e * e
                if e > top[w, k]:
                    top[w, k] = e


@kernel
def _euler_quaternion(phi, theta, psi, q):
    """``q <-`` the quaternion of Z-Y-X Euler angles (``heliform.kinematics.euler_to_quaternion``)."""
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q[0] = cf * ct * cp + sf * st * sp
    q[1] = sf * ct * cp - cf * st * sp
    q[2] = cf * st * cp + sf * ct * sp
    q[3] = cf * ct * sp - sf * st * cp


@kernel
def eskf_output(x, gyro, out):
    """The controller's state ``out (12,) = [p, v, euler (Z-Y-X, rad), omega_b]`` of the nominal ``x (19,)``;
    ``omega_b`` is the last gyro sample ``gyro (3,)`` less the gyro bias (as ``heliform.kinematics``'s
    ``quaternion_to_euler``, the quaternion normalised first)."""
    for i in range(6):
        out[i] = x[i]
    w, qx, qy, qz = x[6], x[7], x[8], x[9]
    norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    w, qx, qy, qz = w / norm, qx / norm, qy / norm, qz / norm
    out[6] = math.atan2(2.0 * (w * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (w * qy - qz * qx)
    out[7] = math.asin(min(1.0, max(-1.0, s)))
    out[8] = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    for i in range(3):
        out[9 + i] = gyro[i] - x[10 + i]


def output_reference(x: np.ndarray, gyro: np.ndarray, out: np.ndarray) -> None:
    """Numpy reference of :func:`eskf_output` (the same arguments)."""
    out[0:6] = x[0:6]
    out[6:9] = quaternion_to_euler(*x[6:10].tolist())
    out[9:12] = gyro - x[10:13]


@kernel
def notch_step(coef, z, v, start):
    """A biquad notch on ``v[start:start + 3]`` in place (transposed direct form II; ``fcs.control.sensing.RateNotch``).

    Parameters
    ----------
    coef : (5,) float
        ``[b0, b1, b2, a1, a2]`` (``a0 = 1``).
    z : (7,) float
        ``[z1 (3), z2 (3), started]``; the first sample (``started = 0``) starts the filter in its steady state.
    v : (n,) float
        The vector holding the 3 samples, filtered in place.
    start : int
        Index of the first of them.
    """
    b0, b1, b2, a1, a2 = coef[0], coef[1], coef[2], coef[3], coef[4]
    for i in range(3):
        x = v[start + i]
        if z[6] == 0.0:
            z[3 + i] = (b2 - a2) * x
            z[i] = (b1 - a1) * x + z[3 + i]
        y = b0 * x + z[i]
        z[i] = b1 * x - a1 * y + z[3 + i]
        z[3 + i] = b2 * x - a2 * y
        v[start + i] = y
    z[6] = 1.0
