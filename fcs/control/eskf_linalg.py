"""The small products of the error-state Kalman filter's covariance (``fcs.control.eskf_math``): a sandwich
``F P F^T`` with ``F`` the identity but for a diagonal block (the error reset's) or for the transition's rows
(written out), a product with a sparse matrix's transpose, the symmetrisation, and the gain's linear solve.
Each sum runs over its terms in a fixed order, so the compiled and the plain-Python paths agree term by term.
Plain float/ndarray code.
"""

from __future__ import annotations

import numpy as np

from heliform.jit import kernel

__all__ = ["gain_transposed", "sandwich_block", "sandwich_transition", "symmetrise", "times_transpose"]


@kernel
def sandwich_block(first, G, P):
    """``P <- F P F^T`` in place, ``F`` (n x n) the identity but for its diagonal block ``G`` (3 x 3) at rows and
    columns ``first:first + 3``: only those rows of ``F P``, then those columns of the product with ``F^T``, differ
    from ``P``; each of their sums runs over the block's row in order from 0.0."""
    n = P.shape[0]
    T = np.empty((3, n))
    for c in range(n):
        p0, p1, p2 = P[first, c], P[first + 1, c], P[first + 2, c]
        for a in range(3):
            T[a, c] = ((0.0 + G[a, 0] * p0) + G[a, 1] * p1) + G[a, 2] * p2
    for a in range(3):
        for c in range(n):
            P[first + a, c] = T[a, c]
    for r in range(n):
        q0, q1, q2 = P[r, first], P[r, first + 1], P[r, first + 2]
        for a in range(3):
            P[r, first + a] = ((0.0 + q0 * G[a, 0]) + q1 * G[a, 1]) + q2 * G[a, 2]


@kernel
def times_transpose(X, Y, out):
    """``out <- X Y^T`` ((r, n) by (c, n) into (r, c)), skipping the zeros of ``Y``.

    Each ``out[i, j]`` sums ``X[i, k] Y[j, k]`` over the non-zero ``Y[j, k]`` in increasing ``k`` from 0.0: the
    columns of those are listed once per row of ``Y`` (a measurement's ``H``, sparse) rather than tested again
    for every ``i``; the sums are the same, term by term.
    """
    c, n = Y.shape[0], Y.shape[1]
    cols = np.empty((c, n), dtype=np.int64)
    count = np.zeros(c, dtype=np.int64)
    for j in range(c):
        for k in range(n):
            if Y[j, k] != 0.0:
                cols[j, count[j]] = k
                count[j] += 1
    for i in range(X.shape[0]):
        for j in range(c):
            acc = 0.0
            for q in range(count[j]):
                k = cols[j, q]
                acc += X[i, k] * Y[j, k]
            out[i, j] = acc


@kernel
def symmetrise(P):
    """``P <- (P + P^T) / 2`` in place."""
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@kernel
def gain_transposed(PHt, S):
    """``K^T = S^-1 (P H^T)^T``, ``(m, 18)``: Gaussian elimination with partial pivoting."""
    n, m = PHt.shape[0], PHt.shape[1]
    A = S.copy()
    B = np.empty((m, n))
    for r in range(m):
        for i in range(n):
            B[r, i] = PHt[i, r]
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(A[r, col]) > abs(A[piv, col]):
                piv = r
        if piv != col:
            for c in range(m):
                A[col, c], A[piv, c] = A[piv, c], A[col, c]
            for i in range(n):
                B[col, i], B[piv, i] = B[piv, i], B[col, i]
        for r in range(col + 1, m):
            f = A[r, col] / A[col, col]
            for c in range(col, m):
                A[r, c] -= f * A[col, c]
            for i in range(n):
                B[r, i] -= f * B[col, i]
    for col in range(m - 1, -1, -1):
        for i in range(n):
            acc = B[col, i]
            for c in range(col + 1, m):
                acc -= A[col, c] * B[c, i]
            B[col, i] = acc / A[col, col]
    return B


@kernel
def sandwich_transition(P, dt, A, B, E):
    """``P <- F P F^T`` in place for the transition ``F`` of ``fcs.control.eskf_math.eskf_propagate`` (18 x 18):
    the identity but for its rows 0-8, ``F[i, 3 + i] = dt``; ``F[3 + i, 6:9] = A[i]``, ``F[3 + i, 12:15] = B[i]``;
    ``F[6 + j, 6:9] = E[j]``, ``F[6 + j, 9 + j] = -dt`` (``A``, ``B``, ``E`` (3, 3)).

    Each sum runs over the row's entries in increasing column from 0.0, as a dense product would, written out
    without index arrays (the loops over the columns then vectorise).
    """
    n = P.shape[0]
    T = np.empty((9, n))
    for c in range(n):
        for i in range(3):
            T[i, c] = (0.0 + 1.0 * P[i, c]) + dt * P[3 + i, c]
            T[3 + i, c] = ((((((0.0 + 1.0 * P[3 + i, c]) + A[i, 0] * P[6, c]) + A[i, 1] * P[7, c]) + A[i, 2] * P[8, c])
                            + B[i, 0] * P[12, c]) + B[i, 1] * P[13, c]) + B[i, 2] * P[14, c]
            T[6 + i, c] = (((0.0 + E[i, 0] * P[6, c]) + E[i, 1] * P[7, c]) + E[i, 2] * P[8, c]) + (-dt) * P[9 + i, c]
    for r in range(9):
        for c in range(n):
            P[r, c] = T[r, c]
    o = np.empty(9)
    for r in range(n):
        q6, q7, q8 = P[r, 6], P[r, 7], P[r, 8]
        q12, q13, q14 = P[r, 12], P[r, 13], P[r, 14]
        for j in range(3):
            o[j] = (0.0 + P[r, j] * 1.0) + P[r, 3 + j] * dt
            o[3 + j] = ((((((0.0 + P[r, 3 + j] * 1.0) + q6 * A[j, 0]) + q7 * A[j, 1]) + q8 * A[j, 2]) + q12 * B[j, 0])
                        + q13 * B[j, 1]) + q14 * B[j, 2]
            o[6 + j] = (((0.0 + q6 * E[j, 0]) + q7 * E[j, 1]) + q8 * E[j, 2]) + P[r, 9 + j] * (-dt)
        for j in range(9):
            P[r, j] = o[j]
