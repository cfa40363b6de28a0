"""One compiled call per IMU sample for a whole fleet: the world's IMUs and the estimators' IMU rate.

:func:`sense_fleet` runs, for every follower, what :class:`gcs_tools.sim.sensing.FleetSensing` did per
vehicle in Python at every inner sample, with the same kernels: the true acceleration
(:func:`sitl.model.derivative`, as ``FleetPlant.derivative_now``), the IMU sample
(:func:`sitl.sensors.imu_sample`), whether the GNSS has anything to do (the suite's watch, see
``SensorSuite.gnss``) and the estimator's IMU rate (:func:`fcs.control.imu_rate.vehicle_imu_sample`,
what ``VehicleEstimate.feed`` runs in heli-fcs). What is left (a filter step, a fix, baro or mag
sample, the alignment) the caller runs in Python for the vehicles it is told. Pure math on arrays.
"""

from __future__ import annotations

import numpy as np

from fcs.control.imu_rate import VEHICLE_DONE, vehicle_imu_sample
from heliform.jit import kernel
from sitl.model import derivative
from sitl.sensors import (
    N_IMU,
    S_ACCEL_BIAS,
    S_ACCEL_SCALE,
    S_GYRO_BIAS,
    S_GYRO_SCALE,
    S_PHASE,
    imu_sample,
)

__all__ = ["sense_fleet"]


@kernel
def sense_fleet(tau_us, held, x, u, prm, d_acc, d_tau, d_wind, imu_state, normals, imu_next, gnss_watch, rows,
                nominal, P, x_hat, busy, imu_out, gnss_due, codes):
    """Every follower's IMU sample at ``tau_us`` and its estimator's IMU rate.

    Parameters
    ----------
    tau_us : int
        Sample time on the sensors' clock, us.
    held : bool
        The vehicles are held at ``x`` (the pre-roll): zero acceleration, ``u`` to ``d_wind`` unused.
    x, u, prm : (N, 12), (N, 4), (N, P) float
        True states, applied inputs and true airframes (``FleetPlant.x``, ``u_applied``, ``prm``).
    d_acc, d_tau, d_wind : (N, 3) float
        The disturbance at the current time and state (``FleetPlant.disturbance_now``).
    imu_state, normals, imu_next, gnss_watch : ndarray
        The sensors' rows (``sitl.sensors.FleetSensors``); updated.
    rows : (N, R_SIZE) float
        The estimators' rows (``fcs.control.imu_rate``); updated.
    nominal, P : (N, 19) and (N, 18, 18) float
        The estimators' nominal states and covariances (``Estimator.nominal``, ``Estimator.P``); updated.
    x_hat : (N, 12) float
        The estimates; a vehicle's row is written when its sample is done.
    busy : bool
        Every vehicle has more to do at this sample (a baro or mag sample, innovations to fold in).
    imu_out : (N, 6) float
        Receives each IMU sample ``[accel m/s^2, gyro rad/s]``, FRD.
    gnss_due : (N,) bool
        Receives whether the vehicle's GNSS has something to do at this sample (call its ``gnss``).
    codes : (N,) int64
        Receives each vehicle's :func:`fcs.control.imu_rate.vehicle_imu_sample` code.

    Returns
    -------
    int
        Vehicles left to the caller (code not ``VEHICLE_DONE``); -1 when some IMU's block of draws is used
        up (nothing done: draw the next blocks and call again).
    """
    n = x.shape[0]
    block = normals.shape[1]
    for i in range(n):
        if imu_next[i] >= block:
            return -1
    t_s = tau_us * 1e-6
    xdot = np.zeros(12)
    R = np.empty((3, 3))
    left = 0
    for i in range(n):
        if not held:
            derivative(x[i], u[i], prm[i], d_acc[i], d_tau[i], d_wind[i], xdot)
        k = imu_next[i]
        s = imu_state[i]
        imu_sample(t_s, x[i], xdot[3:6], s[0:N_IMU], normals[i, k], s[S_GYRO_BIAS:S_GYRO_BIAS + 3],
                   s[S_ACCEL_BIAS:S_ACCEL_BIAS + 3], s[S_GYRO_SCALE:S_GYRO_SCALE + 3],
                   s[S_ACCEL_SCALE:S_ACCEL_SCALE + 3], s[S_PHASE:S_PHASE + 6], R, imu_out[i])
        imu_next[i] = k + 1
        due = t_s >= gnss_watch[i, 0] or gnss_watch[i, 1] <= t_s + 1e-9
        gnss_due[i] = due
        codes[i] = vehicle_imu_sample(rows[i], imu_out[i, 0:3], imu_out[i, 3:6], t_s, x_hat[i], busy or due,
                                      nominal[i], P[i])
        if codes[i] != VEHICLE_DONE:
            left += 1
    return left
