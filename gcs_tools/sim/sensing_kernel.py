"""One compiled call per IMU sample for a whole fleet: the world's IMUs and the estimators' IMU rate.

:func:`sense_fleet` runs, for every follower, what :class:`gcs_tools.sim.sensing.FleetSensing` did per
vehicle in Python at every inner sample, with the same kernels: the true acceleration
(:func:`sitl.model.derivative`, as ``FleetPlant.derivative_now``), the IMU sample
(:func:`sitl.sensors.imu_sample`), whether the GNSS has anything to do (the suite's watch, see
``SensorSuite.gnss``), the baro and magnetometer samples when due (:func:`sitl.sensors.baro_sample`,
:func:`sitl.sensors.mag_sample`) and the estimator's whole sample: IMU rate, filter step, baro and
magnetometer updates, the estimate and the record of the innovations
(:func:`fcs.control.eskf_fusion.vehicle_sample`, what ``VehicleEstimate.feed`` runs in heli-fcs), and the
fix delivered at the sample from the ring of fixes in flight (:func:`fcs.control.eskf_fusion.vehicle_fix`).
What is left (the world's taking of a fix, a coast across a gap, the alignment) the caller runs in Python
for the vehicles it is told. Pure math on arrays.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.eskf_fusion import vehicle_fix, vehicle_sample
from fcs.control.imu_rate import IMU_TAKEN, VEHICLE_DONE
from heliform.jit import kernel
from sitl.model import derivative
from sitl.sensors import (
    N_IMU,
    S_ACCEL_BIAS,
    S_ACCEL_SCALE,
    S_GYRO_BIAS,
    S_GYRO_SCALE,
    S_PHASE,
    baro_sample,
    imu_sample,
    mag_sample,
)

__all__ = ["GNSS_DELIVERED", "GNSS_TAKEN", "sense_fleet"]

#: Flags of ``gnss_due``: the world takes a fix at this sample; a fix is delivered and left to the caller.
GNSS_TAKEN, GNSS_DELIVERED = 1, 2


@kernel
def _used_up(imu_left, baro_left, mag_left, baro, mag):
    """Whether a vehicle's IMU, or its baro or magnetometer when due, has fewer draws left than a sample takes."""
    return imu_left < 1 or (baro and baro_left < 2) or (mag and mag_left < 1)


@kernel
def sense_fleet(tau_us, held, x, u, prm, d_acc, d_tau, d_wind, imu_state, normals, imu_next, gnss_watch, aux,
                aux_normals, aux_next, baro, mag, gnss_delayed, pending, pending_at, rows, book, nominal, P, hist,
                hist_P, hist_ev, x_hat, record, imu_out, aux_out, gnss_due, codes):
    """Every follower's sensors at ``tau_us`` and its estimator's sample (module docstring).

    Parameters
    ----------
    tau_us : int
        Sample time on the sensors' clock, us.
    held : bool
        The vehicles are held at ``x`` (the pre-roll): zero acceleration, ``u`` to ``d_wind`` unused.
    x, u, prm, d_acc, d_tau, d_wind : ndarray
        True states, applied inputs, true airframes and the disturbance at the current time and state
        (``FleetPlant.x``, ``u_applied``, ``prm``, ``disturbance_now``).
    imu_state, normals, imu_next, gnss_watch, aux, aux_normals, aux_next : ndarray
        The sensors' rows (``sitl.sensors.FleetSensors``; ``aux_normals`` its ``(baro_normals, mag_normals)``).
    baro, mag : bool
        A baro and a magnetometer sample are due.
    gnss_delayed : bool
        Every fix arrives after the sample it is taken at (a latency > 0): at a sample that only takes one, the
        estimator's part is done here and the caller takes the fix.
    pending, pending_at : (N, M, 1 + EW) float and (N, 2) int
        Each vehicle's ring of fixes taken and not yet delivered, ``[t_arrival s, the update (EW,)]``
        (``fcs.control.eskf_book``), and its first slot and length: a fix delivered at an IMU sample taken whole
        is fused here (:func:`fcs.control.eskf_fusion.vehicle_fix`) and leaves the ring.
    rows, book, nominal, P, hist, hist_P, hist_ev : ndarray
        The estimators' IMU-rate rows (``fcs.control.imu_rate``), books, nominal states and covariances, and
        histories (``fcs.control.eskf_book``), a row each (``FleetSensing``'s); updated.
    x_hat : (N, 12) float
        The estimates; a vehicle's row is written when its sample is done.
    record : bool
        Fold the innovations into each estimator's record (``VehicleEstimate.ratio_max``, ``rejected``).
    imu_out, aux_out : (N, 6) and (N, 4) float
        Receive each IMU sample ``[accel m/s^2, gyro rad/s]``, FRD, and each baro (m) and magnetometer sample
        (3, gauss FRD; nan when not due).
    gnss_due : (N,) int
        Receives the vehicle's GNSS flags: :data:`GNSS_TAKEN` (the caller takes the world's fix,
        ``SensorSuite.take_fix``), :data:`GNSS_DELIVERED` (a fix is delivered and not fused here: the caller
        fuses it); a vehicle done with a flag set is left to the caller too.
    codes : (N,) int64
        Receives each vehicle's :func:`fcs.control.eskf_fusion.vehicle_sample` code.

    Returns
    -------
    int
        Vehicles left to the caller (code not ``VEHICLE_DONE``, or the GNSS due); -1 when some sensor's block of
        draws is used up (nothing done: draw the next blocks and call again).
    """
    n = x.shape[0]
    baro_normals, mag_normals = aux_normals
    for i in range(n):
        if _used_up(normals.shape[1] - imu_next[i], baro_normals.shape[1] - aux_next[i, 0],
                    mag_normals.shape[1] - aux_next[i, 1], baro, mag):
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
        first, count = pending_at[i, 0], pending_at[i, 1]
        taken, arrives = t_s >= gnss_watch[i, 0], count > 0 and pending[i, first, 0] <= t_s + 1e-9
        a = aux_out[i]
        a[:] = math.nan
        if baro:
            a[0] = baro_sample(t_s, x[i], aux[i], baro_normals[i], aux_next[i])
        if mag:
            mag_sample(x[i], aux[i], mag_normals[i], aux_next[i], a[1:4])
        # a fix fuses first, before the baro and magnetometer samples: here when delivered from the ring
        fix_due = arrives or (taken and not gnss_delayed)
        code = vehicle_sample(rows[i], book[i], nominal[i], P[i], hist[i], hist_P[i], hist_ev[i], imu_out[i, 0:3],
                              imu_out[i, 3:6], t_s, x_hat[i], a[0:1], a[1:4], fix_due, record)
        if arrives and code == IMU_TAKEN and not (taken and not gnss_delayed):
            vehicle_fix(rows[i], book[i], nominal[i], P[i], hist[i], hist_P[i], hist_ev[i], pending[i, first, 1:],
                        t_s, a[0:1], a[1:4], x_hat[i], record)
            pending_at[i, 0], pending_at[i, 1] = (first + 1) % pending.shape[1], count - 1
            arrives, code = False, VEHICLE_DONE
        codes[i] = code
        gnss_due[i] = (GNSS_TAKEN if taken else 0) + (GNSS_DELIVERED if arrives else 0)
        if code != VEHICLE_DONE or gnss_due[i] != 0:
            left += 1
    return left
