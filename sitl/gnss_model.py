"""The world's GNSS receiver, compiled: the fix it takes every ``1 / rate_hz`` of the true state.

A fix valid at ``t`` (the k-th is valid at ``k / rate_hz``; missed periods are skipped, so there is
no drift) is the true position plus a first-order Gauss-Markov error ``e <- a e + sigma_m sqrt(1 -
a^2) n`` (``a = exp(-dt / tau)``; the first in its steady state, ``sigma_m n``) and white noise
``sigma_w n``, the true velocity plus white noise; it is delivered ``latency_s`` later (the caller
queues it: ``SensorSuite.gnss``, or the ring of ``gcs_tools.sim.sensing``). None is taken inside a
scheduled outage ``[start, end)`` or a random one: at each fix an outage starts with probability
``1 - exp(-dropout_rate_hz / rate_hz)`` and lasts an exponential time of mean ``dropout_mean_s``.

The receiver is a row of figures and state (``G_*``, :func:`gnss_row`) and draws from two blocks:
standard normals of the vehicle's GNSS stream (9 a fix with the Markov error, 6 without) and uniforms
of its dropout stream (one a fix while random outages are on, a second when one starts; the outage's
length by inversion, ``-mean log(1 - u)``). A block is refilled by its owner, the unused draws first,
so the numbers come in the order of one draw at a time (``SensorSuite.draw_gnss_draws``). Pure math.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.jit import kernel
from heliform.sensor_profiles import GnssProfile

__all__ = ["DROP_BLOCK", "GNSS_BLOCK", "GNSS_DRAWS", "G_K", "G_RATE", "N_GNSS", "fill_block", "fix_due",
           "gnss_draws_short", "gnss_row", "gnss_take", "gnss_width", "in_scheduled_outage"]

#: Normals a fix draws at most, and the normals and uniforms a block holds.
GNSS_DRAWS = 9
GNSS_BLOCK = 64 * GNSS_DRAWS
DROP_BLOCK = 128
# The row: rate (Hz), latency (s), Markov time constant (s), Markov and white sigmas (3 each: horizontal
# twice, vertical; m), velocity sigma (m/s), the reported eph and epv (m), the probability that an outage
# starts at a fix (0: none) and its mean length (s); the index of the next fix, the time of the last (nan:
# none), the Markov error (3, m), the end of the random outage (s); the scheduled outages' count, then their
# [start, end) pairs (s).
(G_RATE, G_LATENCY, G_TAU, G_SM, G_SW, G_VS, G_EPH, G_EPV, G_DROP_P, G_DROP_MEAN, G_K, G_LAST, G_E, G_UNTIL,
 G_N_OUT, N_GNSS) = 0, 1, 2, 3, 6, 9, 10, 11, 12, 13, 14, 15, 16, 19, 20, 21


def gnss_width(outages: int) -> int:
    """Floats of a row with ``outages`` scheduled outages."""
    return N_GNSS + 2 * outages


def gnss_row(gnss: GnssProfile, outages: tuple[tuple[float, float], ...], row: np.ndarray) -> None:
    """The figures of ``gnss`` and the scheduled ``outages`` (s, on the sensors' clock) into ``row``
    (:func:`gnss_width` floats), the receiver's state at its start (no fix yet)."""
    row[:] = 0.0
    row[G_RATE], row[G_LATENCY], row[G_TAU], row[G_VS] = gnss.rate_hz, gnss.latency_s, gnss.markov_tau_s, \
        gnss.velocity_sigma
    row[G_SM:G_SM + 3] = gnss.horizontal_markov_sigma, gnss.horizontal_markov_sigma, gnss.vertical_markov_sigma
    row[G_SW:G_SW + 3] = gnss.horizontal_sigma, gnss.horizontal_sigma, gnss.vertical_sigma
    row[G_EPH] = math.hypot(gnss.horizontal_sigma, gnss.horizontal_markov_sigma)
    row[G_EPV] = math.hypot(gnss.vertical_sigma, gnss.vertical_markov_sigma)
    if gnss.dropout_rate_hz > 0.0:
        row[G_DROP_P] = 1.0 - math.exp(-gnss.dropout_rate_hz / gnss.rate_hz)
    row[G_DROP_MEAN] = gnss.dropout_mean_s
    row[G_LAST], row[G_UNTIL], row[G_N_OUT] = math.nan, -1.0, len(outages)
    for j, (start, end) in enumerate(outages):
        row[N_GNSS + 2 * j], row[N_GNSS + 2 * j + 1] = start, end


@kernel
def gnss_draws_short(g, normals, uniforms, nxt):
    """Whether the blocks hold fewer draws than a fix may take (``nxt (4,)``: the normals' next at 2, the
    uniforms' at 3)."""
    return normals.shape[0] - nxt[2] < GNSS_DRAWS or (g[G_DROP_P] > 0.0 and uniforms.shape[0] - nxt[3] < 2)


@kernel
def fix_due(t_s, g):
    """Whether a fix is due at ``t_s`` (s), the receiver's next fix then advanced past it: the k-th is valid at
    ``k / rate_hz``, and the fixes of missed periods are skipped (no drift)."""
    rate = g[G_RATE]
    if not t_s >= g[G_K] / rate - 1e-9:
        return False
    g[G_K] = max(g[G_K] + 1.0, math.floor(t_s * rate + 1e-9) + 1.0)
    return True


@kernel
def in_scheduled_outage(t_s, g):
    """Whether ``t_s`` (s) is inside one of the receiver's scheduled outages ``[start, end)``."""
    for j in range(int(g[G_N_OUT])):  # noqa: SIM110 - a loop: numba compiles no generator inside any()
        if g[N_GNSS + 2 * j] <= t_s < g[N_GNSS + 2 * j + 1]:
            return True
    return False


@kernel
def _in_outage(t_s, g, uniforms, nxt):
    """Inside a scheduled outage, inside a random one, or one starts now (its draws taken)."""
    if in_scheduled_outage(t_s, g):
        return True
    if t_s < g[G_UNTIL]:
        return True
    p = g[G_DROP_P]
    if p > 0.0:
        u = uniforms[nxt[3]]
        nxt[3] += 1
        if u < p:
            g[G_UNTIL] = t_s - g[G_DROP_MEAN] * math.log1p(-uniforms[nxt[3]])
            nxt[3] += 1
            return True
    return False


@kernel
def gnss_take(t_s, x, g, normals, uniforms, nxt, out):
    """The fix valid at ``t_s`` (s) of the true state ``x (12,)`` when one is due (module docstring).

    Parameters
    ----------
    t_s : float
        Sample time, s.
    x : (12,) float
        True state.
    g : (gnss_width,) float
        The receiver's row (``G_*``), updated: ``g[G_K] / g[G_RATE]`` is when the next fix is due.
    normals, uniforms : (GNSS_BLOCK,) and (DROP_BLOCK,) float
        The blocks of draws, from ``nxt[2]`` and ``nxt[3]`` on (``nxt (4,)`` int, advanced); enough for a fix
        (:func:`gnss_draws_short`).
    out : (11,) float
        Receives the fix ``[t_valid s, t_arrival s, p_ned (3) m, v_ned (3) m/s, eph m, epv m, sacc m/s]``.

    Returns
    -------
    bool
        A fix was taken.
    """
    if not fix_due(t_s, g) or _in_outage(t_s, g, uniforms, nxt):
        return False
    k, tau = nxt[2], g[G_TAU]
    first = math.isnan(g[G_LAST])
    markov = first or tau > 0.0
    if first:
        for i in range(3):
            g[G_E + i] = g[G_SM + i] * normals[k + i]  # in its steady state
    elif markov:
        a = math.exp(-(t_s - g[G_LAST]) / tau)
        s = math.sqrt(max(0.0, 1.0 - a * a))
        for i in range(3):
            g[G_E + i] *= a
            g[G_E + i] += g[G_SM + i] * s * normals[k + i]
    g[G_LAST] = t_s
    w = k + 3 if markov else k
    out[0], out[1] = t_s, t_s + g[G_LATENCY]
    for i in range(3):
        out[2 + i] = x[i] + g[G_E + i] + g[G_SW + i] * normals[w + i]
        out[5 + i] = x[3 + i] + g[G_VS] * normals[w + 3 + i]
    out[8], out[9], out[10] = g[G_EPH], g[G_EPV], g[G_VS]
    nxt[2] = w + 6
    return True


def fill_block(block: np.ndarray, used: int, draw) -> None:
    """Move ``block[used:]`` (the unused draws) to the front and fill the rest with ``draw(size, out=...)``."""
    left = block.shape[0] - used
    block[0:left] = block[used:]
    draw(block.shape[0] - left, out=block[left:])
