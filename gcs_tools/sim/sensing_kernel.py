"""One compiled call per IMU sample for a whole fleet: the world's sensors and the estimators' samples.

:func:`sense_fleet` runs, for every follower, what :class:`gcs_tools.sim.sensing.FleetSensing` would do per
vehicle in Python at every inner sample, with the same kernels: the true acceleration
(:func:`sitl.model.derivative`, as ``FleetPlant.derivative_now``), the IMU sample
(:func:`sitl.sensors.imu_sample`), the world's GNSS fix when one is due (``sitl.gnss_model.gnss_take``, as
``SensorSuite.take_fix``) into the vehicle's ring of fixes in flight, the baro and magnetometer samples when
due (:func:`sitl.sensors.baro_sample`, :func:`sitl.sensors.mag_sample`) and the estimator's whole sample: IMU
rate, filter step, the fix delivered at the sample, baro and magnetometer updates, the estimate and the record
of the innovations (:func:`fcs.control.eskf_fusion.vehicle_sample` and ``vehicle_fix``, what
``VehicleEstimate.feed`` runs in heli-fcs). What is left (a coast across a gap, the alignment) the caller
runs in Python for the vehicles it is told. Pure math on arrays.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.eskf_book import B_SIZE, EV_GNSS
from fcs.control.eskf_fusion import vehicle_fix, vehicle_sample
from fcs.control.imu_rate import IMU_TAKEN, R_SIZE, VEHICLE_DONE
from heliform.jit import kernel
from sitl.gnss_model import DROP_BLOCK, G_K, G_RATE, GNSS_BLOCK, gnss_draws_short, gnss_take
from sitl.model import derivative
from sitl.sensors import (
    AUX_BLOCK,
    N_AUX,
    N_IMU,
    N_IMU_STATE,
    S_ACCEL_BIAS,
    S_ACCEL_SCALE,
    S_GYRO_BIAS,
    S_GYRO_SCALE,
    S_PHASE,
    W_AUX,
    W_BARO_DRAWS,
    W_DROP,
    W_GNSS,
    W_GNSS_DRAWS,
    W_IMU,
    W_WATCH,
    baro_sample,
    imu_sample,
    mag_sample,
)

__all__ = ["EST_WIDTH", "GNSS_DELIVERED", "O_AUX", "O_BOOK", "O_IMU", "O_NOMINAL", "O_ROW", "O_X_HAT", "sense_fleet"]

#: The flag of a vehicle's GNSS (``ints[:, 2]``): a fix is delivered and left to the caller.
GNSS_DELIVERED = 1
#: A vehicle's row of ``est``: its estimator's IMU-rate row (``fcs.control.imu_rate``), book
#: (``fcs.control.eskf_book``), nominal state (19), estimate (12), and the IMU (6: accel, gyro) and baro and
#: magnetometer samples (4) the call took; one row, so that the call reads a vehicle's from one place.
O_ROW = 0
O_BOOK = O_ROW + R_SIZE
O_NOMINAL = O_BOOK + B_SIZE
O_X_HAT = O_NOMINAL + 19
O_IMU = O_X_HAT + 12
O_AUX = O_IMU + 6
EST_WIDTH = O_AUX + 4


@kernel
def _short_of_draws(t_s, world, imu_normals, mag_normals, counts, baro, mag):
    """Whether a vehicle's IMU, its baro or magnetometer when due, or its GNSS when due has fewer draws left in its
    blocks than a sample takes (the arguments of :func:`sense_fleet`)."""
    for i in range(world.shape[0]):
        c = counts[i]
        if (imu_normals.shape[1] - c[0] < 1 or (baro and 2 * AUX_BLOCK - c[1] < 2)
                or (mag and mag_normals.shape[1] - c[2] < 1)):
            return True
        w = world[i]
        if t_s >= w[W_WATCH] and gnss_draws_short(w[W_GNSS:], w[W_GNSS_DRAWS:W_GNSS_DRAWS + GNSS_BLOCK],
                                                  w[W_DROP:W_DROP + DROP_BLOCK], c[1:5]):
            return True
    return False


@kernel
def _world_fix(t_s, x, gnss, gnss_normals, drop_uniforms, aux_next, gnss_watch, pending, pending_at, fix):
    """One vehicle's GNSS at ``t_s``: the world's fix when one is due (``sitl.gnss_model.gnss_take``, ``fix (11,)``
    scratch) into its ring of fixes in flight (as ``SensorSuite.gnss`` queues it), the watch advanced."""
    if t_s < gnss_watch[0]:
        return
    if gnss_take(t_s, x, gnss, gnss_normals, drop_uniforms, aux_next, fix):
        first, count = pending_at[0], pending_at[1]
        if count == pending.shape[0]:
            raise RuntimeError("more GNSS fixes in flight than the ring holds")
        r = pending[(first + count) % pending.shape[0]]
        r[0], r[1], r[2] = fix[1], EV_GNSS, fix[0]
        r[3:12] = fix[2:11]
        pending_at[1] = count + 1
    gnss_watch[0] = gnss[G_K] / gnss[G_RATE] - 1e-9


@kernel
def sense_fleet(tau_us, held, x, u, prm, d_acc, d_tau, d_wind, world, imu_normals, mag_normals, counts, baro, mag,
                pending, ints, est, P, hist, hist_P, hist_ev, record):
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
    world, imu_normals, mag_normals, counts : ndarray
        The sensors' rows, blocks of draws and the next draw of each (``sitl.sensors.FleetSensors``): the world's
        fix is taken here too (``sitl.gnss_model.gnss_take``).
    baro, mag : bool
        A baro and a magnetometer sample are due.
    pending, ints : (N, M, 1 + EW) float and (N, 4) int
        Each vehicle's ring of fixes in flight ``[t_arrival s, the update (EW,)]``; its first slot and length, and
        receives its GNSS flag (:data:`GNSS_DELIVERED`: a fix delivered and not fused here, for a coast across a
        gap or the alignment, the caller's) and its :func:`fcs.control.eskf_fusion.vehicle_sample` code. A fix
        delivered at a sample taken whole is fused here (:func:`fcs.control.eskf_fusion.vehicle_fix`).
    est, P, hist, hist_P, hist_ev : ndarray
        The estimators' rows (``O_*``: IMU-rate row, book, nominal, estimate, the samples taken), covariances and
        histories, a row each (``FleetSensing``'s); updated (the estimate when the vehicle's sample is done).
    record : bool
        Fold the innovations into each estimator's record (``VehicleEstimate.ratio_max``, ``rejected``).

    Returns
    -------
    int
        Vehicles left to the caller (code not ``VEHICLE_DONE``); -1 when some sensor's block of draws is used up
        (nothing done: draw the next blocks and call again).
    """
    t_s = tau_us * 1e-6
    if _short_of_draws(t_s, world, imu_normals, mag_normals, counts, baro, mag):
        return -1
    fix = np.empty(11)
    xdot = np.zeros(12)
    R = np.empty((3, 3))
    left = 0
    for i in range(x.shape[0]):
        if not held:
            derivative(x[i], u[i], prm[i], d_acc[i], d_tau[i], d_wind[i], xdot)
        w, c, e, n = world[i], counts[i], est[i], ints[i]
        s, aux, nxt = w[W_IMU:W_IMU + N_IMU_STATE], w[W_AUX:W_AUX + N_AUX], c[1:5]
        imu, a = e[O_IMU:O_IMU + 6], e[O_AUX:O_AUX + 4]
        imu_sample(t_s, x[i], xdot[3:6], s[0:N_IMU], imu_normals[i, c[0]], s[S_GYRO_BIAS:S_GYRO_BIAS + 3],
                   s[S_ACCEL_BIAS:S_ACCEL_BIAS + 3], s[S_GYRO_SCALE:S_GYRO_SCALE + 3],
                   s[S_ACCEL_SCALE:S_ACCEL_SCALE + 3], s[S_PHASE:S_PHASE + 6], R, imu)
        c[0] += 1
        _world_fix(t_s, x[i], w[W_GNSS:], w[W_GNSS_DRAWS:W_GNSS_DRAWS + GNSS_BLOCK], w[W_DROP:W_DROP + DROP_BLOCK],
                   nxt, w[W_WATCH:W_WATCH + 2], pending[i], n[0:2], fix)
        first, count = n[0], n[1]
        arrives = count > 0 and pending[i, first, 0] <= t_s + 1e-9
        a[:] = math.nan
        if baro:
            a[0] = baro_sample(t_s, x[i], aux, w[W_BARO_DRAWS:W_BARO_DRAWS + 2 * AUX_BLOCK], nxt)
        if mag:
            mag_sample(x[i], aux, mag_normals[i], nxt, a[1:4])
        # a fix fuses first, before the baro and magnetometer samples: here when delivered from the ring
        row, book, nominal = e[O_ROW:O_ROW + R_SIZE], e[O_BOOK:O_BOOK + B_SIZE], e[O_NOMINAL:O_NOMINAL + 19]
        x_hat = e[O_X_HAT:O_X_HAT + 12]
        code = vehicle_sample(row, book, nominal, P[i], hist[i], hist_P[i], hist_ev[i], imu[0:3], imu[3:6], t_s, x_hat,
                              a[0:1], a[1:4], arrives, record)
        if arrives and code == IMU_TAKEN:
            vehicle_fix(row, book, nominal, P[i], hist[i], hist_P[i], hist_ev[i], pending[i, first, 1:], t_s, a[0:1],
                        a[1:4], x_hat, record)
            n[0], n[1] = (first + 1) % pending.shape[1], count - 1
            arrives, code = False, VEHICLE_DONE
        n[2], n[3] = GNSS_DELIVERED if arrives else 0, code
        if code != VEHICLE_DONE or arrives:
            left += 1
    return left
