"""One vehicle's estimator at the IMU rate, on one float64 row: what runs at every sample between filter steps.

:class:`fcs.control.estimator.Estimator` keeps the state it touches at every IMU sample in a row of
``R_SIZE`` floats (views of it are its output predictor's state, accumulators, last sample and gyro),
and :class:`fcs.control.sensing.VehicleEstimate` adds its sample count and rate notches to the same
row. :func:`imu_rate_step` is the compiled part of :meth:`Estimator.predict` (the output predictor
and the down-sampler, :func:`fcs.control.eskf_imu.eskf_imu_sample`); it tells what is left (a filter
step, a coast across a gap); :func:`eskf_filter_step` is the filter step's arithmetic. A whole
sample, filter step and updates included, is :mod:`fcs.control.eskf_fusion`'s. Pure math: no clocks, no I/O.
"""

from __future__ import annotations

import numpy as np

from fcs.control.eskf_imu import eskf_imu_sample, eskf_span_means, imu_sample_reference
from fcs.control.eskf_math import eskf_propagate
from heliform.jit import kernel

__all__ = ["IMU_FILTER", "IMU_GAP", "IMU_TAKEN", "R_ACC", "R_ALIGNED", "R_CLIPPED", "R_CLIP_AT", "R_FILTER_S",
           "R_GAP_S", "R_GRAVITY", "R_GYRO", "R_NOTCH", "R_NOTCH_ON", "R_PREV", "R_Q_DIAG", "R_Q_DT", "R_SAMPLES",
           "R_SIZE", "R_T", "R_X", "VEHICLE_DONE", "VEHICLE_UNALIGNED", "eskf_filter_step", "imu_rate_reference",
           "imu_rate_step"]

# The row: time of the estimate (s), aligned (1.0), samples fed, the config's gravity (m/s^2), filter period
# and IMU gap (s), the output predictor's nominal state (19), the accumulators (8), the last sample
# [accel, gyro, 1.0] (7), the last gyro sample (3), two rate notches [coef (5), state (7)] and notch on (1.0),
# the span (s) whose process noise (18) is cached (Estimator._noise), the accelerometer's full scale (m/s^2,
# 0: none) and whether a sample of the span reached it (1.0: clipped).
R_T, R_ALIGNED, R_SAMPLES, R_GRAVITY, R_FILTER_S, R_GAP_S = range(6)
R_X, R_ACC, R_PREV, R_GYRO, R_NOTCH, R_NOTCH_ON = 6, 25, 33, 40, 43, 67
R_Q_DT, R_Q_DIAG, R_CLIP_AT, R_CLIPPED, R_SIZE = 68, 69, 87, 88, 89

#: :func:`imu_rate_step`: the sample is taken; a filter step is due; the samples are a gap apart (coast).
IMU_TAKEN, IMU_FILTER, IMU_GAP = 0, 1, 2
#: ``fcs.control.eskf_fusion.vehicle_imu_sample``: everything done (the estimate written); the estimator is not
#: aligned yet.
VEHICLE_DONE, VEHICLE_UNALIGNED = -1, 4


@kernel
def imu_rate_step(row, accel, gyro, t_s):
    """One IMU sample at ``t_s`` (s) into the row: the output predictor and the filter's accumulators.

    Parameters
    ----------
    row : (R_SIZE,) float
        The estimator's row (module docstring), updated.
    accel, gyro : (3,) float
        Specific force m/s^2 and rate rad/s, FRD.
    t_s : float
        Sample time, s.

    Returns
    -------
    int
        :data:`IMU_TAKEN`; :data:`IMU_FILTER` when the span accumulated reaches the filter period (less half a
        sample); :data:`IMU_GAP` when the sample is more than the IMU gap after the last (nothing taken but
        the gyro: the caller coasts).
    """
    for i in range(3):
        row[R_GYRO + i] = gyro[i]
        if 0.0 < row[R_CLIP_AT] <= abs(accel[i]):
            row[R_CLIPPED] = 1.0
    dt = t_s - row[R_T]
    if row[R_ALIGNED] == 0.0 or dt <= 0.0:
        row[R_T] = max(row[R_T], t_s)
        for i in range(3):
            row[R_PREV + i] = accel[i]
            row[R_PREV + 3 + i] = gyro[i]
        row[R_PREV + 6] = 1.0
        return IMU_TAKEN
    if dt > row[R_GAP_S]:
        return IMU_GAP
    span = eskf_imu_sample(row[R_X:R_X + 19], row[R_ACC:R_ACC + 8], row[R_PREV:R_PREV + 7], accel, gyro, dt,
                           row[R_GRAVITY])
    row[R_T] = t_s
    return IMU_FILTER if span > row[R_FILTER_S] - 0.5 * dt else IMU_TAKEN


def imu_rate_reference(row: np.ndarray, accel: np.ndarray, gyro: np.ndarray, t_s: float) -> int:
    """Numpy reference of :func:`imu_rate_step` (the same arguments and result)."""
    row[R_GYRO:R_GYRO + 3] = gyro
    if 0.0 < row[R_CLIP_AT] <= np.abs(accel).max():
        row[R_CLIPPED] = 1.0
    dt = t_s - row[R_T]
    if row[R_ALIGNED] == 0.0 or dt <= 0.0:
        row[R_T] = max(row[R_T], t_s)
        row[R_PREV:R_PREV + 3], row[R_PREV + 3:R_PREV + 6], row[R_PREV + 6] = accel, gyro, 1.0
        return IMU_TAKEN
    if dt > row[R_GAP_S]:
        return IMU_GAP
    span = imu_sample_reference(row[R_X:R_X + 19], row[R_ACC:R_ACC + 8], row[R_PREV:R_PREV + 7], accel, gyro, dt,
                                float(row[R_GRAVITY]))
    row[R_T] = t_s
    return IMU_FILTER if span > row[R_FILTER_S] - 0.5 * dt else IMU_TAKEN


@kernel
def eskf_filter_step(acc, x, P, q_diag, gravity, accel, gyro, x_out):
    """One filter step over the accumulated span (``Estimator._filter_step``): the span's mean samples into
    ``accel``, ``gyro`` (3,) (:func:`fcs.control.eskf_imu.eskf_span_means`, ``acc`` reset), the prediction of the
    nominal state ``x`` (19,) and covariance ``P`` (18, 18) over it with the process noise ``q_diag`` (18,)
    (:func:`fcs.control.eskf_math.eskf_propagate`), and the output predictor's state ``x_out`` (19,) restarted
    from ``x``. Returns the span, s."""
    span = eskf_span_means(acc, x, accel, gyro)
    eskf_propagate(x, P, span, accel, gyro, gravity, q_diag)
    for i in range(x.shape[0]):
        x_out[i] = x[i]
    return span

