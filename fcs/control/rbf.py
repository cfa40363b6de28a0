"""Gaussian radial-basis-function network (theory 5.2).

``h_j(xi) = exp(-|xi - c_j|^2 / (2 b^2))``, j = 1..N, with centres on the diagonal of the
input space: ``c_j = cbar_j * 1`` for ``cbar_j`` equally spaced in ``[lo, hi]``.
The output weights ``W_hat (N, 3)`` belong to the observer that adapts them.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.controller import RbfNetwork
from heliform.jit import kernel

__all__ = ["RbfNetwork", "features", "rbf_features"]


@kernel
def rbf_features(xi, centres, inv_two_b2: float, out) -> None:
    """Evaluate the basis functions.

    Parameters
    ----------
    xi : (d,) float
        Network input.
    centres : (N, d) float
        Centres c_j.
    inv_two_b2 : float
        ``1 / (2 b^2)``, b the common width.
    out : (N,) float
        Receives h(xi).
    """
    for j in range(centres.shape[0]):
        acc = 0.0
        for k in range(xi.shape[0]):
            d = xi[k] - centres[j, k]
            acc += d * d
        out[j] = math.exp(-acc * inv_two_b2)


def features(network: RbfNetwork, xi: np.ndarray) -> np.ndarray:
    """``(N,)`` basis values of ``network`` at ``xi (d,)`` (convenience; allocates)."""
    out = np.empty(network.nodes)
    rbf_features(np.asarray(xi, dtype=float), network.centres(), network.inv_two_b2(), out)
    return out
