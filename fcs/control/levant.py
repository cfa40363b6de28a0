"""Finite-time sliding-mode filter for the attitude command and its derivatives (theory 7).

Levant's second-order robust exact differentiator, recursive form, per axis, with a
Lipschitz bound ``|f'''| <= L``:

.. code-block:: text

    sigma0 = z0 - f
    v0     = -lambda2 L^(1/3) sig^(2/3)(sigma0) + z1          z0' = v0
    v1     = -lambda1 L^(1/2) sig^(1/2)(z1 - v0) + z2          z1' = v1
                                                               z2' = -lambda0 L sign(z2 - v1)

with (lambda0, lambda1, lambda2) = (1.1, 1.5, 2). Outputs ``f_hat = z0``, ``f_dot = v0`` and
``f_ddot = z2`` (the integrated state: ~3x less chattering downstream than v1, theory 7.2).
Explicit Euler per sample. Axes flagged as angles are fed ``z0 + wrap(f - z0)`` so a yaw
command crossing +-pi does not look like a 2 pi jump.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.buffers import buffer
from fcs.control.sig import sig
from heliform.jit import kernel

__all__ = ["LevantFilter", "follow_bound", "levant_step"]

LAMBDA0, LAMBDA1, LAMBDA2 = 1.1, 1.5, 2.0


@kernel
def wrap_pi(x: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def levant_step(z, f, L, angle_axes, dt: float, out) -> None:
    """One Euler step of the differentiator on every axis.

    Parameters
    ----------
    z : (m, 3) float
        States [z0, z1, z2] per axis, updated in place. A NaN z0 means "not initialised":
        the first call sets z0 = f, z1 = z2 = 0.
    f : (m,) float
        Signal sample.
    L : (m,) float
        Bounds on |f'''| per axis.
    angle_axes : (m,) float
        1.0 where the axis is an angle to be wrapped, else 0.0.
    dt : float
        Step, s.
    out : (m, 3) float
        Receives [f_hat, f_dot, f_ddot] per axis, at this sample (before the update).
    """
    for k in range(f.shape[0]):
        z0, z1, z2 = z[k, 0], z[k, 1], z[k, 2]
        target = f[k]
        if math.isnan(z0):
            z0, z1, z2 = target, 0.0, 0.0
        if angle_axes[k] != 0.0:
            target = z0 + wrap_pi(target - z0)
        Lk = L[k]
        v0 = -LAMBDA2 * Lk ** (1.0 / 3.0) * sig(z0 - target, 2.0 / 3.0) + z1
        v1 = -LAMBDA1 * math.sqrt(Lk) * sig(z1 - v0, 0.5) + z2
        out[k, 0] = z0
        out[k, 1] = v0
        out[k, 2] = z2
        z[k, 0] = z0 + dt * v0
        z[k, 1] = z1 + dt * v1
        z[k, 2] = z2 - dt * LAMBDA0 * Lk * sig(z2 - v1, 0.0)


@kernel
def follow_bound(L, L_low, L_high, fraction: float) -> None:
    """Bounds that follow an adaptive gain: ``L = L_low + fraction (L_high - L_low)`` (theory 5.7).

    Parameters
    ----------
    L : (m,) float
        Receives the bounds, rad/s^3.
    L_low, L_high : (m,) float
        Bounds at fraction 0 (calm) and 1 (full gain), rad/s^3.
    fraction : float
        Where the gain scale is in its range, clamped to [0, 1].
    """
    if fraction < 0.0:
        fraction = 0.0
    if fraction > 1.0:
        fraction = 1.0
    for k in range(L.shape[0]):
        L[k] = L_low[k] + fraction * (L_high[k] - L_low[k])


class LevantFilter:
    """A bank of m Levant differentiators.

    Parameters
    ----------
    L : (m,) array_like of float
        Lipschitz bounds of the third derivative per axis (> 0).
    dt : float
        Step, s.
    angle_axes : (m,) array_like of bool, optional
        Axes to treat as angles (wrapped).
    out : (m, 3) ndarray, optional
        Caller-owned buffer for the outputs (:mod:`fcs.control.buffers`).
    """

    def __init__(self, L, dt: float, angle_axes=None, out: np.ndarray | None = None) -> None:
        self.L = np.asarray(L, dtype=float).reshape(-1)
        if not np.all(self.L > 0):
            raise ValueError(f"filter L = {self.L}: must be > 0")
        if not dt > 0:
            raise ValueError(f"filter dt = {dt}: must be > 0")
        m = self.L.shape[0]
        self.dt = float(dt)
        flags = np.zeros(m) if angle_axes is None else np.asarray(angle_axes, dtype=float).reshape(-1)
        self.angle_axes = flags
        self.z = np.full((m, 3), np.nan)
        self.out = buffer(out, (m, 3))

    def reset(self) -> None:
        """Forget the state; the next sample initialises it."""
        self.z[:] = np.nan

    def step(self, f: np.ndarray) -> np.ndarray:
        """Feed one sample ``f (m,)`` (float64); return :attr:`out`, ``(m, 3)`` [f_hat, f_dot, f_ddot].

        :attr:`out` is the same array on every call, so a caller may keep a reference to it.
        """
        levant_step(self.z, f, self.L, self.angle_axes, self.dt, self.out)
        return self.out
