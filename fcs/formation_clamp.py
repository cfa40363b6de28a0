"""The formation reference clamped to the envelope (pure, no I/O).

In FORMATION a follower ``i`` has no reference point of its own: the law drives it to where its leader sample and
its in-neighbours' samples put it, ``p_0 + delta_i`` and ``p_j - delta_j + delta_i`` (slots ``delta``, NED, relative
to the leader; theory 4). :func:`clamp_formation_inputs` moves each of those implied points to the nearest point of
the envelope (:meth:`fcs.envelope.Envelope.clamp`, floor included) before the law sees them, so no leader path,
slot or neighbour can pull the follower below ``GF_ALT_MIN``, above ``GF_ALT_MAX`` or past the fence. A row
that is clamped loses its velocity (and, for the leader, its acceleration) along the clamped axes: the point
stops at the limit. Inside the envelope every input is returned as it came, bit for bit.
"""

from __future__ import annotations

import numpy as np

from fcs.envelope import Envelope

__all__ = ["clamp_formation_inputs"]


def _clamped_row(envelope: Envelope, p_ned: np.ndarray, offset: np.ndarray) -> np.ndarray | None:
    """The position (m, NED) a sample at ``p_ned`` must have so that ``p_ned + offset`` is inside, or None."""
    implied = p_ned + offset
    inside = envelope.clamp(implied, floor=True)
    if np.array_equal(inside, implied):
        return None
    return inside - offset


def _stop(row: np.ndarray, moved: np.ndarray, fields: int) -> None:
    """Zero the rates of ``row`` (p, v[, a]) along the axes where its position ``moved``."""
    for k in range(3):
        if moved[k]:
            for f in range(1, fields):
                row[3 * f + k] = 0.0


def clamp_formation_inputs(envelope: Envelope, delta: np.ndarray, i: int, nb_idx, neighbours: np.ndarray | None,
                           leader: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None, int]:
    """The law's inputs with every implied reference of follower ``i`` inside ``envelope``.

    Parameters
    ----------
    envelope : Envelope
        The follower's limits.
    delta : (n, 3) float
        Every follower's slot now, m, NED, relative to the leader.
    i : int
        This follower's index into ``delta``.
    nb_idx : sequence of int
        The in-neighbours' indices into ``delta``, in the order of ``neighbours``' rows.
    neighbours : (k, 9) float or None
        In-neighbour samples ``[p, v, a_cmd]`` (m, m/s, m/s^2; NED); ``a_cmd`` is left as it is.
    leader : (>= 9,) float or None
        Leader sample ``[p, v, a, ...]`` (m, m/s, m/s^2; NED).

    Returns
    -------
    neighbours, leader : ndarray or None
        The inputs themselves when nothing is clamped, else clamped copies.
    clamped : int
        How many rows were clamped.
    """
    clamped = 0
    if leader is not None:
        p = _clamped_row(envelope, leader[0:3], delta[i])
        if p is not None:
            moved = p != leader[0:3]
            leader = np.array(leader, dtype=float)
            leader[0:3] = p
            _stop(leader, moved, 3)
            clamped += 1
    if neighbours is not None:
        copied = False
        for row, j in enumerate(nb_idx):
            offset = delta[i] - delta[j]
            p = _clamped_row(envelope, neighbours[row, 0:3], offset)
            if p is None:
                continue
            if not copied:
                neighbours, copied = np.array(neighbours, dtype=float), True
            moved = p != neighbours[row, 0:3]
            neighbours[row, 0:3] = p
            _stop(neighbours[row], moved, 2)
            clamped += 1
    return neighbours, leader, clamped
