"""Gaussian radial-basis-function network (theory 5.2).

``h_j(xi) = exp(-|xi - c_j|^2 / (2 b^2))``, j = 1..N, with centres on the diagonal of the
input space: ``c_j = cbar_j * 1`` for ``cbar_j`` equally spaced in ``[lo, hi]``.
The output weights ``W_hat (N, 3)`` belong to the observer that adapts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from heliform.jit import kernel

__all__ = ["RbfNetwork", "rbf_features"]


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


@dataclass(frozen=True)
class RbfNetwork:
    """Layout of an RBF network (centres and width); the weights live in the observer.

    Parameters
    ----------
    nodes : int
        Number of basis functions N (>= 1).
    low, high : float
        Range of the equally spaced diagonal centres.
    width : float
        Common width b (> 0).
    input_dim : int
        Dimension d of the input (6: an error and its rate, 3 axes each).
    """

    nodes: int = 9
    low: float = -2.0
    high: float = 2.0
    width: float = 2.0
    input_dim: int = 6

    def __post_init__(self) -> None:
        if self.nodes < 1:
            raise ValueError(f"rbf nodes = {self.nodes}: must be >= 1")
        if not self.width > 0:
            raise ValueError(f"rbf width = {self.width}: must be > 0")
        if not self.high >= self.low:
            raise ValueError(f"rbf range [{self.low}, {self.high}] is empty")

    def centres(self) -> np.ndarray:
        """``(N, d)`` centres."""
        if self.nodes == 1:
            cbar = np.array([0.5 * (self.low + self.high)])
        else:
            cbar = np.linspace(self.low, self.high, self.nodes)
        return np.repeat(cbar[:, None], self.input_dim, axis=1).astype(float)

    def inv_two_b2(self) -> float:
        """``1 / (2 b^2)``."""
        return 1.0 / (2.0 * self.width * self.width)

    def features(self, xi: np.ndarray) -> np.ndarray:
        """``(N,)`` basis values at ``xi (d,)`` (convenience; allocates)."""
        out = np.empty(self.nodes)
        rbf_features(np.asarray(xi, dtype=float), self.centres(), self.inv_two_b2(), out)
        return out
