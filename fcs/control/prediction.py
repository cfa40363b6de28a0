"""Prediction of shared states over one outer period (the ``previous`` neighbour rule).

With ``[neighbours] tick = "previous"`` the formation law of tick k uses the states its
neighbours and the leader shared at tick k-1, carried forward over the outer period ``T``
with a constant acceleration ``a``:

    p(t_k) ~ p + T v + T^2 / 2 a,    v(t_k) ~ v + T a;   the other fields unchanged.

For the leader, ``a`` is its shared reference acceleration. For a follower it is the
backward difference of its last two shared velocities, ``(v_{k-1} - v_{k-2}) / T``
(:func:`velocity_difference`), computed by the receiver: the acceleration a follower shares
is its *commanded* one (the PID baseline's feed-forward), which leaves out the disturbance
its observer cancels (about 1 m/s^2 in the paper scenario). Predicting with the commanded
acceleration made the paper formation 14 times worse (3.7e-3 m instead of 2.6e-4 m after
15 s); with the backward difference it is 2.9 times worse (7.6e-4 m).
"""

from __future__ import annotations

import numpy as np

__all__ = ["predict_previous_tick", "predict_shared", "velocity_difference"]


def predict_shared(states: np.ndarray, dt_s: float, a_ned: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Carry shared states forward by ``dt_s`` with the constant acceleration ``a_ned``.

    Parameters
    ----------
    states : (..., >= 6) float
        Rows starting ``[p_ned (3) m, v_ned (3) m/s, ...]``: neighbour rows (9 fields) or the
        leader (10).
    dt_s : float
        Prediction horizon, s (one outer period).
    a_ned : (..., 3) float
        Acceleration to predict with, m/s^2, NED (may be a view into ``states``).
    out : ndarray, optional
        Result buffer of the same shape as ``states`` (may be ``states`` itself).

    Returns
    -------
    ndarray, same shape as ``states``
        The predicted rows; fields after the velocity are copied unchanged.
    """
    a = np.array(a_ned, dtype=float)  # a copy: a_ned may alias the fields being written
    if out is None:
        out = states.copy()
    elif out is not states:
        out[...] = states
    out[..., 0:3] += dt_s * out[..., 3:6] + (0.5 * dt_s * dt_s) * a
    out[..., 3:6] += dt_s * a
    return out


def velocity_difference(v_now: np.ndarray, v_before: np.ndarray | None, dt_s: float, out: np.ndarray) -> np.ndarray:
    """``(v_now - v_before) / dt_s``, m/s^2; zero when there is no ``v_before`` (a first tick).

    Parameters
    ----------
    v_now, v_before : (..., 3) float
        Velocities one outer period apart, m/s, NED.
    dt_s : float
        The outer period, s.
    out : (..., 3) float
        Result buffer.
    """
    if v_before is None:
        out[...] = 0.0
    else:
        np.subtract(v_now, v_before, out=out)
        out /= dt_s
    return out


def predict_previous_tick(neighbours: np.ndarray, neighbours_before: np.ndarray | None, leader: np.ndarray,
                          dt_s: float, neighbours_out: np.ndarray, leader_out: np.ndarray) -> None:
    """The ``previous`` rule in one call: carry the states of tick k-1 to tick k.

    Parameters
    ----------
    neighbours : (k, 9) float
        Follower rows shared at tick k-1.
    neighbours_before : (k, 9) float or None
        The same followers' rows of tick k-2 (None at the first tick: no acceleration).
    leader : (10,) float
        The leader's state of tick k-1.
    dt_s : float
        The outer period, s.
    neighbours_out, leader_out : ndarray
        Results (may be the inputs themselves).
    """
    before = None if neighbours_before is None else neighbours_before[:, 3:6]
    accel = velocity_difference(neighbours[:, 3:6], before, dt_s, np.empty((neighbours.shape[0], 3)))
    predict_shared(neighbours, dt_s, accel, neighbours_out)
    predict_shared(leader, dt_s, leader[6:9], leader_out)
