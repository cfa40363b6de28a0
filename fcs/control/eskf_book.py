"""The estimator's book on arrays: the figures of its updates, their state, the last innovations, and the
history of filter steps a late GNSS fix is fused back into.

The compiled path of :class:`fcs.control.estimator.Estimator` keeps everything its measurement updates
touch in float64 arrays, so that the kernels of :mod:`fcs.control.eskf_fusion` run a whole sample (a
filter step, a baro, magnetometer or GNSS update, a rewind) in one call, and a fleet's kernel runs them
for every vehicle at once:

* the **book** ``(B_SIZE,)``: the config's gates, noises and spans (``B_*`` figures, written once), the
  updates' state (the baro offset learnt from the GNSS height, when each GNSS group last fused, the
  update and reset counts), the last innovation of each group (``B_INN``, ``IW`` floats each:
  ``[t_s, accepted, rows, value (3), variance (3), test ratio (3)]``, rows unused zero) and the history's
  ring (first slot, length); :class:`fcs.control.sensing.VehicleEstimate` adds its record of the
  innovations (the largest test ratio per key, the rejections per group);
* the **history**: a ring of ``K`` filter steps, ``hist (K, HW)`` ``[t_s, span s, mean accel (3), mean gyro
  (3), own noise (1.0: yes), its process noise (18), nominal state after the step (19), events]``, the
  covariance after each ``hist_P (K, 18, 18)`` and the updates fused after each ``hist_ev (K, E, EW)``
  ``[kind, t_s, values (9)]`` (``EV_GNSS``: p (3), v (3), eph, epv, sacc; ``EV_BARO``: altitude;
  ``EV_MAG``: field (3)). Steps older than ``buffer_s`` leave it as in a deque; ``K`` is twice the
  filter steps of ``buffer_s`` plus 8 (:func:`history_capacity`), so only a filter stepping at every IMU
  sample (an update at each) keeps fewer than ``buffer_s`` of them: a fix older than the oldest kept is
  fused there, as one older than ``buffer_s`` is. A step keeps at most ``E`` = 8 updates (2 to 3 at
  the profiles' rates); more are fused but not replayed.

Pure math: numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.estimator_config import EstimatorConfig
from heliform.jit import inlined_kernel, kernel

__all__ = ["B_SIZE", "EVENTS", "EV_BARO", "EV_GNSS", "EV_MAG", "EW", "GROUPS", "HW", "IW", "RATIO_KEYS",
           "gnss_event", "history_capacity", "history_clear", "history_push", "history_record", "history_steps",
           "innovations", "new_history", "reset_state", "write_figures"]

#: Innovation groups in book order.
GROUPS = ("gnss_pos", "gnss_vel", "baro", "mag")
#: Test-ratio keys (``Estimator.test_ratios``) in book order: (group index, first row, rows).
RATIO_KEYS = {"pos_horiz": (0, 0, 2), "pos_vert": (0, 2, 1), "vel": (1, 0, 3), "hgt": (2, 0, 1), "mag": (3, 0, 3)}

# Figures: GNSS position and velocity sigma floors (m, m/s) and gates; baro variance (m^2) and gate; the
# GNSS is the height reference (1.0); baro fall-back span and offset time constant (s); magnetometer
# variance per axis (3, gauss^2) and gate; earth field (3, gauss); history span and GNSS reset span (s); the
# process noises (accel, gyro, gyro and accel bias walks, hard-iron walk) and the clip's acceleration sigma.
(B_GPOS_MIN, B_GVEL_MIN, B_GPOS_GATE, B_GVEL_GATE, B_BARO_VAR, B_BARO_GATE, B_HGT_GNSS, B_BARO_FALLBACK,
 B_BARO_TAU) = range(9)
B_MAG_VAR, B_MAG_GATE, B_EARTH, B_BUFFER, B_RESET = 9, 12, 13, 16, 17
B_ACC_NOISE, B_GYRO_NOISE, B_GB_WALK, B_AB_WALK, B_MB_WALK, B_CLIP_SIGMA = 18, 19, 20, 21, 22, 23
# State: the baro offset (m) and when it was last learnt (nan: never), the last GNSS fused (s, -inf: none),
# when each GNSS group last fused (2, nan: never), updates gated (not replays), resets per GNSS group (2),
# replaying (1.0: a rewind re-fuses, nothing is recorded).
B_BARO_OFF, B_BARO_OFF_S, B_LAST_GNSS, B_ACCEPTED_S, B_UPDATES, B_RESETS, B_REPLAYING = 24, 25, 26, 27, 29, 30, 32
#: Floats per innovation record.
IW = 12
B_INN = 33
# The history ring's first slot and length; then VehicleEstimate's record: the largest ratio per key (5),
# rejections per group (4), the time of the innovation last folded in per group (4), updates folded in.
B_HEAD, B_COUNT = B_INN + 4 * IW, B_INN + 4 * IW + 1
B_RATIO_MAX, B_REJECTED, B_SEEN, B_UPDATES_SEEN = B_COUNT + 1, B_COUNT + 6, B_COUNT + 10, B_COUNT + 14
B_SIZE = B_UPDATES_SEEN + 1

# History row: time, span, mean samples, own noise flag and noise, nominal after, number of events.
H_T, H_DT, H_ACCEL, H_GYRO, H_OWN_Q, H_Q, H_X, H_EVENTS, HW = 0, 1, 2, 5, 8, 9, 27, 46, 47
#: Updates kept per step, floats per update, and their kinds.
EVENTS, EW = 8, 11
EV_GNSS, EV_BARO, EV_MAG = 1.0, 2.0, 3.0


def history_capacity(buffer_s: float, filter_period_s: float) -> int:
    """Slots of the history ring: twice the filter steps of ``buffer_s`` plus 8 (module docstring)."""
    period = filter_period_s if filter_period_s > 0.0 else 0.002
    return 2 * math.ceil(buffer_s / period) + 8


def new_history(capacity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An empty history ``(hist, hist_P, hist_ev)`` of ``capacity`` steps."""
    return np.zeros((capacity, HW)), np.zeros((capacity, 18, 18)), np.zeros((capacity, EVENTS, EW))


@kernel
def history_clear(book):
    """Empty the history (no fix is rewound across it)."""
    book[B_HEAD] = 0.0
    book[B_COUNT] = 0.0


@kernel
def history_push(book, hist, hist_P, t_s, span, accel, gyro, x, P, q_diag, own_q):
    """Keep the filter step just taken at ``t_s`` (span ``span`` s, mean ``accel``, ``gyro`` (3,)), the nominal
    state ``x`` (19,) and covariance ``P`` after it, its process noise ``q_diag`` (18,) when ``own_q`` (not the
    span's own: a clipped span); then drop the steps older than the book's history span."""
    capacity = hist.shape[0]
    head, count = int(book[B_HEAD]), int(book[B_COUNT])
    if count == capacity:  # full: the oldest goes
        head = (head + 1) % capacity
        count -= 1
    s = (head + count) % capacity
    h = hist[s]
    h[H_T], h[H_DT], h[H_OWN_Q], h[H_EVENTS] = t_s, span, 1.0 if own_q else 0.0, 0.0
    for i in range(3):
        h[H_ACCEL + i] = accel[i]
        h[H_GYRO + i] = gyro[i]
    if own_q:
        for i in range(18):
            h[H_Q + i] = q_diag[i]
    for i in range(19):
        h[H_X + i] = x[i]
    for i in range(18):
        for j in range(18):
            hist_P[s, i, j] = P[i, j]
    count += 1
    oldest = t_s - book[B_BUFFER]
    while count > 0 and hist[head, H_T] < oldest:
        head = (head + 1) % capacity
        count -= 1
    book[B_HEAD], book[B_COUNT] = float(head), float(count)


@inlined_kernel
def history_record(book, hist, hist_ev, slot, kind, t_s, values, n):
    """Keep the update ``kind`` at ``t_s`` with its ``values[0:n]`` after the step in ring slot ``slot`` (-1: the
    newest; nothing when the history is empty or the step holds ``EVENTS`` already)."""
    count = int(book[B_COUNT])
    if count == 0:
        return
    if slot < 0:
        slot = (int(book[B_HEAD]) + count - 1) % hist.shape[0]
    k = int(hist[slot, H_EVENTS])
    if k >= hist_ev.shape[1]:
        return
    e = hist_ev[slot, k]
    e[0], e[1] = kind, t_s
    for i in range(EW - 2):
        e[2 + i] = values[i] if i < n else 0.0
    hist[slot, H_EVENTS] = k + 1.0


def gnss_event(out: np.ndarray, t_valid_s: float, p_ned, v_ned, eph_m: float, epv_m: float,
               sacc_mps: float) -> np.ndarray:
    """A fix as an update of the history, ``out (EW,) = [EV_GNSS, t_valid s, p (3) m, v (3) m/s, eph, epv, sacc]``
    (written and returned)."""
    out[0:2] = EV_GNSS, t_valid_s
    out[2:5], out[5:8], out[8:11] = p_ned, v_ned, (eph_m, epv_m, sacc_mps)
    return out


def write_figures(book: np.ndarray, c: EstimatorConfig) -> None:
    """The config's figures and the initial state into ``book`` (module docstring)."""
    book[:] = 0.0
    book[[B_GPOS_MIN, B_GVEL_MIN, B_GPOS_GATE, B_GVEL_GATE, B_BARO_VAR, B_BARO_GATE, B_HGT_GNSS, B_BARO_FALLBACK,
          B_BARO_TAU, B_MAG_GATE, B_BUFFER, B_RESET, B_ACC_NOISE, B_GYRO_NOISE, B_GB_WALK, B_AB_WALK, B_MB_WALK,
          B_CLIP_SIGMA]] = (
        c.gnss_pos_sigma_min, c.gnss_vel_sigma_min, c.gnss_pos_gate, c.gnss_vel_gate, c.baro_sigma ** 2, c.baro_gate,
        1.0 if c.height_source == "gnss" else 0.0, c.baro_fallback_s, c.baro_offset_tau_s, c.mag_gate, c.buffer_s,
        c.gnss_reset_s, c.accel_noise_density, c.gyro_noise_density, c.gyro_bias_walk, c.accel_bias_walk,
        c.mag_bias_walk, c.clip_accel_sigma)
    book[B_MAG_VAR:B_MAG_VAR + 3] = c.mag_sigma ** 2
    book[B_EARTH:B_EARTH + 3] = c.earth_field
    for g in range(len(GROUPS)):
        book[B_INN + g * IW] = math.nan
    book[B_SEEN:B_SEEN + 4] = math.nan
    reset_state(book)


def reset_state(book: np.ndarray) -> None:
    """The updates' state as an estimator's reset leaves it: no baro offset, no fix fused, the history empty."""
    book[B_BARO_OFF], book[B_BARO_OFF_S], book[B_LAST_GNSS] = 0.0, math.nan, -math.inf
    book[B_ACCEPTED_S:B_ACCEPTED_S + 2] = math.nan
    history_clear(book)


def innovations(book: np.ndarray) -> dict[str, tuple]:
    """The last innovation of each group: ``(t_s, value, variance, test_ratio, accepted)``, arrays of its rows."""
    out = {}
    for g, key in enumerate(GROUPS):
        r = book[B_INN + g * IW:B_INN + (g + 1) * IW]
        m = int(r[2])
        out[key] = (float(r[0]), r[3:3 + m].copy(), r[6:6 + m].copy(), r[9:9 + m].copy(), bool(r[1] != 0.0))
    return out


def history_steps(book: np.ndarray, hist: np.ndarray, hist_P: np.ndarray, hist_ev: np.ndarray) -> list[tuple]:
    """The steps kept, oldest first: ``(t_s, span, accel, gyro, nominal, P, events, own noise or None)`` (copies;
    events as ``(kind, t_s)``, kind ``"gnss"``, ``"baro"`` or ``"mag"``)."""
    head, count, capacity = int(book[B_HEAD]), int(book[B_COUNT]), hist.shape[0]
    kinds = {EV_GNSS: "gnss", EV_BARO: "baro", EV_MAG: "mag"}
    steps = []
    for j in range(count):
        s = (head + j) % capacity
        h = hist[s]
        events = [(kinds[float(e[0])], float(e[1])) for e in hist_ev[s, :int(h[H_EVENTS])]]
        q = h[H_Q:H_Q + 18].copy() if h[H_OWN_Q] else None
        steps.append((float(h[H_T]), float(h[H_DT]), h[H_ACCEL:H_ACCEL + 3].copy(), h[H_GYRO:H_GYRO + 3].copy(),
                      h[H_X:H_X + 19].copy(), hist_P[s].copy(), events, q))
    return steps
