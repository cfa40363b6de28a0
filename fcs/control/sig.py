"""Power functions ``sig^gamma(x) = |x|^gamma sign(x)`` (theory 1.5)."""

from __future__ import annotations

import math

from heliform.jit import kernel

__all__ = ["sig", "sig_vec"]


@kernel
def sig(x: float, gamma: float) -> float:
    """``|x|^gamma sign(x)``; ``sig(x, 0) = sign(x)`` and ``sig(0, gamma) = 0``.

    Parameters
    ----------
    x : float
        Argument.
    gamma : float
        Exponent, >= 0.
    """
    if x == 0.0:
        return 0.0
    return math.copysign(abs(x) ** gamma, x)


@kernel
def sig_vec(x, gamma: float, out) -> None:
    """Componentwise :func:`sig` of a float64 array ``x`` into ``out`` (same shape, 1-D)."""
    for k in range(x.shape[0]):
        out[k] = sig(x[k], gamma)
