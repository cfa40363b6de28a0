"""The motion an IMU senses across a ground contact: pure math, no I/O.

The ground (:mod:`sitl.ground`) is a constraint: within one plant step it zeroes a vehicle's vertical
velocity (and, when it holds the vehicle, its velocity, rates, roll and pitch) with no force that the
dynamics' acceleration (``sitl.model.derivative``) or the state's body rates carry. An IMU sampled from
those alone would never feel a touchdown: the estimator would keep descending through the ground at the
touchdown speed, and keep a tilt the ground levelled.

A real IMU integrates its motion between samples (delta velocity and delta angle, as PX4's EKF2 takes
them). So for a vehicle that was in contact at any plant step since its previous IMU sample,
:func:`contact_motion` gives the sample the interval's mean motion: the acceleration
``(v - v_prev) / dt`` (NED, m/s^2) and the body rate of the rotation from the previous attitude to the
current one over ``dt`` (body FRD, rad/s). In free flight the instantaneous values are kept (the limit
of the mean for smooth motion), so flights that never touch the ground read exactly what they read
without this. Held still on the ground, both means are zero: the accelerometer reads ``-g`` and the
gyro zero, as before. A touchdown's mean can exceed the accelerometer's range; the sensor model clips
it there (``sitl.sensors.imu_sample``), as a hard landing clips a real one.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.kinematics import rotation

__all__ = ["contact_motion", "mean_body_rate"]


def mean_body_rate(euler_prev: np.ndarray, euler: np.ndarray, dt_s: float, out: np.ndarray) -> None:
    """The constant body rate that turns attitude ``euler_prev`` into ``euler`` in ``dt_s``.

    Parameters
    ----------
    euler_prev, euler : (3,) float
        ZYX Euler angles ``[phi, theta, psi]``, rad (body FRD -> NED).
    dt_s : float
        Interval, s (> 0).
    out : (3,) float
        Receives the rate, rad/s, body FRD: ``log(R_prev^T R) / dt_s``.
    """
    R0, R1 = np.empty((3, 3)), np.empty((3, 3))
    rotation(euler_prev[0], euler_prev[1], euler_prev[2], R0)
    rotation(euler[0], euler[1], euler[2], R1)
    D = R0.T @ R1  # the current body axes in the previous body frame
    c = max(-1.0, min(1.0, 0.5 * (D[0, 0] + D[1, 1] + D[2, 2] - 1.0)))
    angle = math.acos(c)
    axis = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]])
    # log map: angle / (2 sin angle) * vee(D - D^T), with its small-angle limit 1/2
    scale = 0.5 if angle < 1e-6 else angle / (2.0 * math.sin(angle))
    out[:] = scale * axis / dt_s


def contact_motion(x: np.ndarray, x_prev: np.ndarray, dt_s: float, touched: np.ndarray,
                   a_ned: np.ndarray) -> np.ndarray:
    """The states and accelerations a fleet's IMUs sample, with the ground's action in them.

    Parameters
    ----------
    x, x_prev : (N, 12) float
        True states now and at the previous IMU sample, ``[p_ned m, v_ned m/s, euler rad, omega_b rad/s]``.
    dt_s : float
        IMU sample period, s.
    touched : (N,) bool
        Vehicles in contact with the ground at some plant step since the previous sample.
    a_ned : (N, 3) float
        True accelerations from the dynamics, m/s^2, NED; the rows of ``touched`` vehicles are overwritten
        with the interval's mean acceleration.

    Returns
    -------
    (N, 12) ndarray
        ``x`` itself when no vehicle touched; else a copy whose ``touched`` rows carry the interval's mean
        body rate in ``omega_b`` (positions and attitudes are the true ones).
    """
    if not touched.any():
        return x
    sensed = x.copy()
    # held still since the last sample (most samples on the ground): both means are exactly zero
    still = touched & (x[:, 3:9] == x_prev[:, 3:9]).all(axis=1)
    a_ned[still] = 0.0
    sensed[still, 9:12] = 0.0
    for i in np.flatnonzero(touched & ~still):
        a_ned[i] = (x[i, 3:6] - x_prev[i, 3:6]) / dt_s
        mean_body_rate(x_prev[i, 6:9], x[i, 6:9], dt_s, sensed[i, 9:12])
    return sensed
