"""The estimator's compiled path: filter steps, measurement updates and rewinds on its book and history.

What :class:`fcs.control.estimator.Estimator` runs in Python on its numpy reference path, these kernels
run on the arrays of :mod:`fcs.control.eskf_book` (the same arithmetic, in the same order, so the
two paths agree to round-off: ``tests/unit/test_estimator.py``):

* :func:`filter_step_now`: the filter predicted over the span accumulated (``Estimator._filter_step``),
  with the process noise of the span (cached in the IMU-rate row), raised when the span clipped, and the
  step kept in the history;
* :func:`fuse_gnss_now`, :func:`fuse_baro_now`, :func:`fuse_mag_now`: one update at the current state
  (gate, correct, the GNSS groups' reset after ``gnss_reset_s`` of rejections, the baro's offset learnt
  from the GNSS height), its innovation into the book unless replaying;
* :func:`fuse_gnss_fix` (``Estimator.fuse_gnss``): a fix at its time of validity, fused now or, when it
  is past, at the history's step nearest it and re-propagated to now (:func:`rewind_and_fuse`, the
  updates of those steps re-fused); :func:`fuse_sample` (``Estimator.fuse_baro``, ``fuse_mag``);
* :func:`vehicle_sample`: a whole ``VehicleEstimate.feed`` of one IMU sample (:func:`vehicle_imu_sample`)
  with the baro and magnetometer samples taken with it, as the in-process runner calls it for every
  vehicle of a fleet from one kernel and heli-fcs for its own; with a fix, :func:`vehicle_fix` the rest:
  the fix, the baro and magnetometer samples, then :func:`vehicle_finish` (the estimate and
  :func:`note_innovations`, ``VehicleEstimate``'s record).

The small helpers are inlined into their callers (``heliform.jit.inlined_kernel``); the estimator's kernels
still take about 45 s to compile on a cold cache (``heli-fleet warmup``). Pure math: no clocks, no I/O.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control import eskf_book as eb
from fcs.control import imu_rate as ir
from fcs.control.eskf_imu import eskf_output, notch_step
from fcs.control.eskf_math import eskf_fuse_mag, eskf_propagate, eskf_update
from heliform.jit import inlined_kernel, kernel

__all__ = ["filter_step_now", "fuse_baro_now", "fuse_event", "fuse_gnss_fix", "fuse_gnss_now", "fuse_mag_now",
           "fuse_sample", "note_innovations", "process_noise_cached", "vehicle_finish", "vehicle_fix",
           "vehicle_imu_sample", "vehicle_output", "vehicle_sample"]


@inlined_kernel
def process_noise_cached(row, book, dt):
    """The process noise over ``dt`` (``fcs.control.eskf_math.process_noise``) in the row's cache, recomputed
    only when ``dt`` differs from the cached span by more than 1e-9 s (``Estimator._noise``); the cache (18,)."""
    q = row[ir.R_Q_DIAG:ir.R_Q_DIAG + 18]
    if not abs(dt - row[ir.R_Q_DT]) <= 1e-9:
        row[ir.R_Q_DT] = dt
        a, w = book[eb.B_ACC_NOISE], book[eb.B_GYRO_NOISE]
        bg, ba, bm = book[eb.B_GB_WALK], book[eb.B_AB_WALK], book[eb.B_MB_WALK]
        for i in range(3):
            q[i] = 0.0
            q[3 + i] = a * a * dt
            q[6 + i] = w * w * dt
            q[9 + i] = bg * bg * dt
            q[12 + i] = ba * ba * dt
            q[15 + i] = bm * bm * dt
    return q


@kernel
def filter_step_now(row, book, x, P, hist, hist_P):
    """The filter predicted over the span accumulated since its last step, kept in the history (none: nothing)."""
    span = row[ir.R_ACC]
    if span <= 0.0:
        return
    q = process_noise_cached(row, book, span)
    clipped = row[ir.R_CLIPPED] != 0.0
    if clipped:  # the clip lost an unknown part of the span's velocity change
        row[ir.R_CLIPPED] = 0.0
        q = q.copy()
        extra = (book[eb.B_CLIP_SIGMA] * span) ** 2
        for i in range(3, 6):
            q[i] += extra
    accel, gyro = np.empty(3), np.empty(3)
    ir.eskf_filter_step(row[ir.R_ACC:ir.R_ACC + 8], x, P, q, row[ir.R_GRAVITY], accel, gyro, row[ir.R_X:ir.R_X + 19])
    eb.history_push(book, hist, hist_P, row[ir.R_T], span, accel, gyro, x, P, q, clipped)


@inlined_kernel
def _innovation(book, group, t_s, m, residual, variance, ratio, accepted):
    """The last innovation of ``group`` into the book (not while replaying)."""
    if book[eb.B_REPLAYING] != 0.0:
        return
    base = eb.B_INN + group * eb.IW
    book[base], book[base + 1], book[base + 2] = t_s, 1.0 if accepted else 0.0, float(m)
    for r in range(3):
        book[base + 3 + r] = residual[r] if r < m else 0.0
        book[base + 6 + r] = variance[r] if r < m else 0.0
        book[base + 9 + r] = ratio[r] if r < m else 0.0
    book[eb.B_UPDATES] += 1.0


@inlined_kernel
def _reset_if_timed_out(book, group, accepted, t_s, start, rows, value, variance, x, P):
    """``Estimator._reset_if_timed_out`` of GNSS group ``group`` (states ``start:start + rows``)."""
    last = book[eb.B_ACCEPTED_S + group]
    if accepted or math.isnan(last):
        book[eb.B_ACCEPTED_S + group] = t_s if math.isnan(last) else max(last, t_s)
        return False
    if t_s - last < book[eb.B_RESET]:
        return False
    n = P.shape[0]
    for i in range(rows):
        x[start + i] = value[i]
        for j in range(n):
            P[start + i, j] = 0.0
            P[j, start + i] = 0.0
    for i in range(rows):
        P[start + i, start + i] = variance[i]
    book[eb.B_ACCEPTED_S + group] = t_s
    if book[eb.B_REPLAYING] == 0.0:
        book[eb.B_RESETS + group] += 1.0
    return True


@kernel
def fuse_gnss_now(book, x, P, t_s, p, v, eph, epv, sacc):
    """A fix's position and velocity groups at the current state (``Estimator._fuse_gnss_now``)."""
    n = P.shape[0]
    ph, pv, sv = max(eph, book[eb.B_GPOS_MIN]), max(epv, book[eb.B_GPOS_MIN]), max(sacc, book[eb.B_GVEL_MIN])
    rows = 3 if book[eb.B_HGT_GNSS] != 0.0 else 2
    H = np.zeros((rows, n))
    noise, residual = np.empty(rows), np.empty(rows)
    for i in range(rows):
        H[i, i] = 1.0
        noise[i] = ph * ph if i < 2 else pv * pv
        residual[i] = p[i] - x[i]
    variance, ratio = np.empty(rows), np.empty(rows)
    fused = eskf_update(x, P, H, residual, noise, book[eb.B_GPOS_GATE], variance, ratio)
    _innovation(book, 0, t_s, rows, residual, variance, ratio, fused)
    fused = _reset_if_timed_out(book, 0, fused, t_s, 0, rows, p, noise, x, P) or fused
    H = np.zeros((3, n))
    noise, residual = np.empty(3), np.empty(3)
    for i in range(3):
        H[i, 3 + i] = 1.0
        noise[i] = sv * sv
        residual[i] = v[i] - x[3 + i]
    variance, ratio = np.empty(3), np.empty(3)
    fused_v = eskf_update(x, P, H, residual, noise, book[eb.B_GVEL_GATE], variance, ratio)
    _innovation(book, 1, t_s, 3, residual, variance, ratio, fused_v)
    fused_v = _reset_if_timed_out(book, 1, fused_v, t_s, 3, 3, v, noise, x, P) or fused_v
    if fused or fused_v:
        book[eb.B_LAST_GNSS] = max(book[eb.B_LAST_GNSS], t_s)


@kernel
def fuse_baro_now(book, x, P, t_s, altitude_m):
    """A baro altitude at the current state (``Estimator._fuse_baro_now``): with the GNSS as height reference
    and a fix fused within ``baro_fallback_s``, only its offset learnt (a first-order filter)."""
    if book[eb.B_HGT_GNSS] != 0.0:
        if t_s - book[eb.B_LAST_GNSS] < book[eb.B_BARO_FALLBACK]:
            offset = altitude_m + x[2]
            if math.isnan(book[eb.B_BARO_OFF_S]):
                book[eb.B_BARO_OFF] = offset
            else:
                gain = min(1.0, (t_s - book[eb.B_BARO_OFF_S]) / book[eb.B_BARO_TAU])
                book[eb.B_BARO_OFF] += gain * (offset - book[eb.B_BARO_OFF])
            book[eb.B_BARO_OFF_S] = t_s
            return
        altitude_m -= book[eb.B_BARO_OFF]
    H = np.zeros((1, P.shape[0]))
    H[0, 2] = -1.0
    residual, noise = np.empty(1), np.empty(1)
    residual[0], noise[0] = altitude_m + x[2], book[eb.B_BARO_VAR]
    variance, ratio = np.empty(1), np.empty(1)
    accepted = eskf_update(x, P, H, residual, noise, book[eb.B_BARO_GATE], variance, ratio)
    _innovation(book, 2, t_s, 1, residual, variance, ratio, accepted)


@kernel
def fuse_mag_now(book, x, P, t_s, mag):
    """A magnetometer sample at the current state (``Estimator._fuse_mag_now``): field vector and hard iron."""
    residual, variance, ratio = np.empty(3), np.empty(3), np.empty(3)
    accepted = eskf_fuse_mag(x, P, book[eb.B_EARTH:eb.B_EARTH + 3], mag, book[eb.B_MAG_VAR:eb.B_MAG_VAR + 3],
                             book[eb.B_MAG_GATE], residual, variance, ratio)
    _innovation(book, 3, t_s, 3, residual, variance, ratio, accepted)


@kernel
def _fuse_event(book, x, P, e):
    """The update of a history event ``e (EW,)`` at the current state."""
    kind, t_s = e[0], e[1]
    if kind == eb.EV_GNSS:
        fuse_gnss_now(book, x, P, t_s, e[2:5], e[5:8], e[8], e[9], e[10])
    elif kind == eb.EV_BARO:
        fuse_baro_now(book, x, P, t_s, e[2])
    else:
        fuse_mag_now(book, x, P, t_s, e[2:5])


@kernel
def rewind_and_fuse(row, book, x, P, hist, hist_P, hist_ev, slot, event):
    """``Estimator._rewind_and_fuse``: the state after the history's step in ring slot ``slot`` restored, its
    updates re-fused, ``event`` fused and kept there, and every later step re-propagated and re-fused."""
    capacity = hist.shape[0]
    h = hist[slot]
    for i in range(19):
        x[i] = h[eb.H_X + i]
    P[:, :] = hist_P[slot]
    book[eb.B_REPLAYING] = 1.0
    for k in range(int(h[eb.H_EVENTS])):
        _fuse_event(book, x, P, hist_ev[slot, k])
    book[eb.B_REPLAYING] = 0.0
    _fuse_event(book, x, P, event)
    book[eb.B_REPLAYING] = 1.0
    eb.history_record(book, hist, hist_ev, slot, event[0], event[1], event[2:], eb.EW - 2)
    head, count = int(book[eb.B_HEAD]), int(book[eb.B_COUNT])
    last = (head + count - 1) % capacity
    s = slot
    while s != last:
        s = (s + 1) % capacity
        later = hist[s]
        dt = later[eb.H_DT]
        q = later[eb.H_Q:eb.H_Q + 18] if later[eb.H_OWN_Q] != 0.0 else process_noise_cached(row, book, dt)
        eskf_propagate(x, P, dt, later[eb.H_ACCEL:eb.H_ACCEL + 3], later[eb.H_GYRO:eb.H_GYRO + 3], row[ir.R_GRAVITY],
                       q)
        for i in range(19):
            later[eb.H_X + i] = x[i]
        hist_P[s] = P
        for k in range(int(later[eb.H_EVENTS])):
            _fuse_event(book, x, P, hist_ev[s, k])
    book[eb.B_REPLAYING] = 0.0


@kernel
def fuse_gnss_fix(row, book, x, P, hist, hist_P, hist_ev, event):
    """``Estimator.fuse_gnss`` of the fix ``event`` (EW,) ``[EV_GNSS, t_valid s, p (3), v (3), eph, epv, sacc]``:
    the filter to now, then the fix fused now, or at the step nearest its time of validity when it is past."""
    if row[ir.R_ALIGNED] == 0.0:
        return
    filter_step_now(row, book, x, P, hist, hist_P)
    capacity, count, head = hist.shape[0], int(book[eb.B_COUNT]), int(book[eb.B_HEAD])
    t_valid = event[1]
    half = 0.5 * hist[(head + count - 1) % capacity, eb.H_DT] if count else 0.0
    if count == 0 or t_valid >= row[ir.R_T] - half:
        fuse_gnss_now(book, x, P, t_valid, event[2:5], event[5:8], event[8], event[9], event[10])
        eb.history_record(book, hist, hist_ev, -1, event[0], t_valid, event[2:], eb.EW - 2)
    else:
        # the step nearest the time of validity (the oldest kept when the fix is older still)
        slot = head
        for j in range(count - 1, -1, -1):
            s = (head + j) % capacity
            if hist[s, eb.H_T] <= t_valid + half:
                slot = s
                break
        rewind_and_fuse(row, book, x, P, hist, hist_P, hist_ev, slot, event)
    for i in range(19):
        row[ir.R_X + i] = x[i]


@kernel
def fuse_sample(row, book, x, P, hist, hist_P, hist_ev, kind, t_s, values):
    """``Estimator.fuse_baro`` (``kind`` EV_BARO, ``values[0]`` m) or ``fuse_mag`` (EV_MAG, ``values`` (3,) gauss)
    at ``t_s``: the filter to now, the update, kept in the history; the output predictor restarted from it."""
    if row[ir.R_ALIGNED] == 0.0:
        return
    filter_step_now(row, book, x, P, hist, hist_P)
    if kind == eb.EV_BARO:
        fuse_baro_now(book, x, P, t_s, values[0])
        eb.history_record(book, hist, hist_ev, -1, kind, t_s, values, 1)
    else:
        fuse_mag_now(book, x, P, t_s, values)
        eb.history_record(book, hist, hist_ev, -1, kind, t_s, values, 3)
    for i in range(19):
        row[ir.R_X + i] = x[i]


@inlined_kernel
def note_innovations(book):
    """``VehicleEstimate._note_innovations``: the innovations fused since the last call into the largest test
    ratio per key and the rejections per group (nothing when no update was gated since)."""
    if book[eb.B_UPDATES] == book[eb.B_UPDATES_SEEN]:
        return
    book[eb.B_UPDATES_SEEN] = book[eb.B_UPDATES]
    fresh = np.zeros(4, dtype=np.bool_)
    for g in range(4):
        t = book[eb.B_INN + g * eb.IW]
        fresh[g] = t != book[eb.B_SEEN + g] and not math.isnan(t)
    # RATIO_KEYS: pos_horiz, pos_vert, vel, hgt, mag as (group, first row, rows)
    for key in range(5):
        g = (0, 0, 1, 2, 3)[key]
        if not fresh[g]:
            continue
        first, n = (0, 2, 0, 0, 0)[key], (2, 1, 3, 1, 3)[key]
        base = eb.B_INN + g * eb.IW
        m = int(book[base + 2])
        ratio = 0.0
        for r in range(first, min(first + n, m)):
            value = book[base + 9 + r]
            if r == first or value > ratio:
                ratio = value
        if ratio > book[eb.B_RATIO_MAX + key]:
            book[eb.B_RATIO_MAX + key] = ratio
    for g in range(4):
        if fresh[g]:
            base = eb.B_INN + g * eb.IW
            book[eb.B_SEEN + g] = book[base]
            if book[base + 1] == 0.0:
                book[eb.B_REJECTED + g] += 1.0


@inlined_kernel
def vehicle_output(row, x_hat):
    """The estimate ``x_hat (12,) = [p, v, euler, omega_b]`` of the row's output predictor (``Estimator.state``),
    velocity and rates through the row's notches when on (``VehicleEstimate``'s ``RateNotch`` pair)."""
    eskf_output(row[ir.R_X:ir.R_X + 19], row[ir.R_GYRO:ir.R_GYRO + 3], x_hat)
    if row[ir.R_NOTCH_ON] != 0.0:
        notch_step(row[ir.R_NOTCH:ir.R_NOTCH + 5], row[ir.R_NOTCH + 5:ir.R_NOTCH + 12], x_hat, 3)
        notch_step(row[ir.R_NOTCH + 12:ir.R_NOTCH + 17], row[ir.R_NOTCH + 17:ir.R_NOTCH + 24], x_hat, 9)


@kernel
def vehicle_imu_sample(row, book, x, P, hist, hist_P, accel, gyro, t_s):
    """The IMU part of a :meth:`fcs.control.sensing.VehicleEstimate.feed`: the sample taken, a filter step due.

    Parameters
    ----------
    row, book : (R_SIZE,) and (B_SIZE,) float
        The vehicle's IMU-rate row (``fcs.control.imu_rate``) and book (``fcs.control.eskf_book``), updated.
    x, P : (19,) and (18, 18) float
        The filter's nominal state and covariance (``Estimator.nominal``, ``Estimator.P``); a filter step due is
        taken here and kept in the history ``hist``, ``hist_P``.
    accel, gyro : (3,) float
        Specific force m/s^2 and rate rad/s, FRD.
    t_s : float
        Sample time, s.

    Returns
    -------
    int
        :data:`~fcs.control.imu_rate.VEHICLE_UNALIGNED` (nothing done: the caller feeds the sample);
        :data:`~fcs.control.imu_rate.IMU_TAKEN` (the sample taken: the updates and the estimate follow) or
        :data:`~fcs.control.imu_rate.IMU_GAP` (the caller coasts first: ``Estimator.imu_taken``).
    """
    if row[ir.R_ALIGNED] == 0.0:
        return ir.VEHICLE_UNALIGNED
    row[ir.R_SAMPLES] += 1.0
    code = ir.imu_rate_step(row, accel, gyro, t_s)
    if code == ir.IMU_FILTER:
        filter_step_now(row, book, x, P, hist, hist_P)
        code = ir.IMU_TAKEN
    return code


@kernel
def vehicle_sample(row, book, x, P, hist, hist_P, hist_ev, accel, gyro, t_s, x_hat, baro, mag, fix_due, record):
    """:func:`vehicle_imu_sample` with the baro and magnetometer samples taken with it (``baro (1,)`` m and ``mag
    (3,)`` gauss; nan: none) fused, the estimate written and (``record``) the innovations noted: the same codes.
    ``fix_due``: a fix came too, which fuses first: only the IMU sample is taken (``IMU_TAKEN``), the rest is the
    caller's (:func:`vehicle_fix`)."""
    code = vehicle_imu_sample(row, book, x, P, hist, hist_P, accel, gyro, t_s)
    if code != ir.IMU_TAKEN or fix_due:
        return code
    if not math.isnan(baro[0]):
        fuse_sample(row, book, x, P, hist, hist_P, hist_ev, eb.EV_BARO, t_s, baro)
    if not math.isnan(mag[0]):
        fuse_sample(row, book, x, P, hist, hist_P, hist_ev, eb.EV_MAG, t_s, mag)
    vehicle_finish(row, book, x_hat, record)
    return ir.VEHICLE_DONE


@kernel
def vehicle_finish(row, book, x_hat, record):
    """The estimate written (:func:`vehicle_output`) and, when ``record``, the innovations noted."""
    vehicle_output(row, x_hat)
    if record:
        note_innovations(book)


@kernel
def fuse_event(row, book, x, P, hist, hist_P, hist_ev, event):
    """One update (EW,) ``[kind, t_s, values]``: a GNSS fix at its time of validity (:func:`fuse_gnss_fix`), a baro
    or magnetometer sample now (:func:`fuse_sample`): ``Estimator.fuse_gnss``, ``fuse_baro``, ``fuse_mag``."""
    if event[0] == eb.EV_GNSS:
        fuse_gnss_fix(row, book, x, P, hist, hist_P, hist_ev, event)
    else:
        fuse_sample(row, book, x, P, hist, hist_P, hist_ev, event[0], event[1], event[2:5])


@kernel
def vehicle_fix(row, book, x, P, hist, hist_P, hist_ev, fix, t_s, baro, mag, x_hat, record):
    """The rest of a sample at ``t_s`` (s) after its IMU part (``VehicleEstimate.fuse_and_output``): the fix (EW,)
    (:func:`fuse_gnss_fix`; ``fix[0]`` not ``EV_GNSS``: none), the baro ``(1,)`` m and magnetometer ``(3,)``
    gauss samples taken with it (nan: none; :func:`fuse_sample`), then :func:`vehicle_finish`."""
    if fix[0] == eb.EV_GNSS:
        fuse_gnss_fix(row, book, x, P, hist, hist_P, hist_ev, fix)
    if not math.isnan(baro[0]):
        fuse_sample(row, book, x, P, hist, hist_P, hist_ev, eb.EV_BARO, t_s, baro)
    if not math.isnan(mag[0]):
        fuse_sample(row, book, x, P, hist, hist_P, hist_ev, eb.EV_MAG, t_s, mag)
    vehicle_finish(row, book, x_hat, record)
