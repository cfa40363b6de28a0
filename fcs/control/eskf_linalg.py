"""The small products of the error-state Kalman filter's covariance (``fcs.control.eskf_math``): a sandwich
``F P F^T`` with ``F`` the identity but for a few sparse rows, a product with a sparse matrix's transpose, the
symmetrisation, and the gain's linear solve. Each sum runs over its terms in a fixed order, so the compiled and
the plain-Python paths agree term by term. Plain float/ndarray code.
"""

from __future__ import annotations

import numpy as np

from heliform.jit import kernel

__all__ = ["gain_transposed", "sandwich_rows", "symmetrise", "times_transpose"]


@kernel
def sandwich_rows(first, cols, vals, count, P):
    """``P <- F P F^T`` in place, ``F`` (n x n) the identity but for its rows ``first + i`` (``i < r``, ``r`` the
    rows of ``cols``), each holding ``vals[i, :count[i]]`` at columns ``cols[i, :count[i]]`` (increasing).

    Only those rows of ``F P``, and then those columns of its product with ``F^T``, differ from ``P``; each of
    their sums runs over the row's entries in order from 0.0, as a dense product skipping zeros would.
    """
    n, r = P.shape[0], cols.shape[0]
    FP = np.empty((r, n))
    for i in range(r):
        for j in range(n):
            acc = 0.0
            for q in range(count[i]):
                acc += vals[i, q] * P[cols[i, q], j]
            FP[i, j] = acc
    for i in range(r):
        for j in range(n):
            P[first + i, j] = FP[i, j]
    row = np.empty(r)
    for i in range(n):
        for j in range(r):
            acc = 0.0
            for q in range(count[j]):
                acc += P[i, cols[j, q]] * vals[j, q]
            row[j] = acc
        for j in range(r):
            P[i, first + j] = row[j]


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
