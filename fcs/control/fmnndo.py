"""Finite-time multivariable RBF-neural-network disturbance observer, FMNNDO (theory 5).

For a second-order plant ``x1' = x2, x2' = f + G u + D`` with x2 measured and D in R^3 unknown:

.. code-block:: text

    e      = x2 - z
    z'     = f + G u + W_hat^T h(xi) + k1 e/|e|^(1/2) + k3 e + zeta
    zeta'  = (k2 + rho_hat) e/|e| + k4 e
    W_hat' = Gamma (h(xi) e^T - sigma_W W_hat)
    rho'   = gamma_rho (|e| - sigma_rho rho_hat)
    D_hat  = W_hat^T h(xi) + zeta

Optional adaptive switching gain (theory 5.7; Shtessel, Taleb and Plestan, Automatica 48 (2012)
759-769): k2 and k1 above are ``ell k2`` and ``sqrt(ell) k1``, with a scale ``ell`` in
``[1, adapt_max]`` that grows at ``adapt_rate`` while ``|e| > adapt_band`` (the observer is out
of its sliding band) and leaks back at ``adapt_leak`` inside it:

.. code-block:: text

    ell'   = adapt_rate   if |e| > adapt_band,   else -adapt_leak,   ell clamped to [1, adapt_max]

The componentwise variant replaces ``e/|e|^(1/2)`` with ``sig^(1/2)(e)`` and ``e/|e|`` with
``sign(e)``.

Discretisation (explicit Euler, one call pair per sample), split so that the control of
sample k uses the estimate of sample k (theory 13.1, "observer sample order"):

1. :meth:`Fmnndo.correct` with the new measurement x2_k: form e_k, advance the integral
   states (zeta, W_hat, rho_hat) with it, and return ``D_hat_k``;
2. the controller computes u_k with ``D_hat_k``;
3. :meth:`Fmnndo.predict` with ``f + G u_k``: advance z to sample k+1.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.buffers import buffer
from fcs.control.rbf import rbf_features
from fcs.control.sig import sig
from heliform.controller import (
    G_ADAPT_BAND,
    G_ADAPT_LEAK,
    G_ADAPT_MAX,
    G_ADAPT_RATE,
    G_GAMMA,
    G_GAMMA_RHO,
    G_K1,
    G_K2,
    G_K3,
    G_K4,
    G_MULTIVARIABLE,
    G_SIGMA_RHO,
    G_SIGMA_W,
    ObserverGains,
    RbfNetwork,
)
from heliform.jit import kernel

__all__ = ["Fmnndo", "ObserverGains", "adapt_scale", "fmnndo_correct", "fmnndo_predict"]

# Packed observer state: z (3), zeta (3), rho_hat, e (3), initialised flag, ell - 1 (the adaptive
# gain scale minus one, so that a zeroed state is the unadapted observer).
S_Z, S_ZETA, S_RHO, S_E, S_INIT, S_ADAPT, N_STATE = 0, 3, 6, 7, 10, 11, 12

_EPS = 1e-12


@kernel
def adapt_scale(excess, norm, gains, dt) -> float:
    """One Euler step of the adaptive gain scale (theory 5.7): the new ``ell - 1``.

    Parameters
    ----------
    excess : float
        ``ell - 1`` before the step, >= 0 (dimensionless).
    norm : float
        ``||e||`` of this sample, in the units of x2 (m/s outer, rad/s inner).
    gains : (G_GAINS,) float
        Packed gains (``G_ADAPT_*``).
    dt : float
        Sample period, s.

    Returns
    -------
    float
        ``ell - 1`` after the step, in ``[0, adapt_max - 1]``: it grows at ``adapt_rate`` while
        ``norm > adapt_band`` and leaks back at ``adapt_leak`` otherwise (0 when the adaptation is off).
    """
    rate = gains[G_ADAPT_RATE]
    if rate == 0.0:
        return 0.0
    if norm > gains[G_ADAPT_BAND]:
        excess += dt * rate
    else:
        excess -= dt * gains[G_ADAPT_LEAK]
    top = gains[G_ADAPT_MAX] - 1.0
    if excess > top:
        excess = top
    if excess < 0.0:
        excess = 0.0
    return excess


@kernel
def fmnndo_correct(state, W, h, x2, xi, centres, inv_two_b2, gains, dt, d_hat) -> None:
    """Correct step: take measurement x2_k, advance the integral states, output D_hat_k.

    Parameters
    ----------
    state : (N_STATE,) float
        Packed observer state, updated in place.
    W : (N, 3) float
        NN output weights W_hat, updated in place.
    h : (N,) float
        Receives h(xi_k).
    x2 : (3,) float
        Measured rate state.
    xi : (6,) float
        NN input.
    centres : (N, 6) float
        RBF centres.
    inv_two_b2 : float
        RBF ``1/(2 b^2)``.
    gains : (G_GAINS,) float
        Packed gains.
    dt : float
        Sample period, s.
    d_hat : (3,) float
        Receives D_hat_k.
    """
    if state[S_INIT] == 0.0:
        for k in range(3):
            state[S_Z + k] = x2[k]
        state[S_INIT] = 1.0
    norm = 0.0
    for k in range(3):
        e = x2[k] - state[S_Z + k]
        state[S_E + k] = e
        norm += e * e
    norm = math.sqrt(norm)
    ne = norm + _EPS
    rbf_features(xi, centres, inv_two_b2, h)
    # The switching gain of this sample uses the scale reached at the previous one (explicit Euler).
    k2 = gains[G_K2] * (1.0 + state[S_ADAPT]) + state[S_RHO]
    k4 = gains[G_K4]
    multivariable = gains[G_MULTIVARIABLE] != 0.0
    for k in range(3):
        e = state[S_E + k]
        unit = e / ne if multivariable else sig(e, 0.0)
        state[S_ZETA + k] += dt * (k2 * unit + k4 * e)
    rate = gains[G_GAMMA]
    if rate != 0.0:
        leak = gains[G_SIGMA_W]
        for j in range(W.shape[0]):
            for k in range(3):
                W[j, k] += dt * rate * (h[j] * state[S_E + k] - leak * W[j, k])
    state[S_RHO] += dt * gains[G_GAMMA_RHO] * (norm - gains[G_SIGMA_RHO] * state[S_RHO])
    state[S_ADAPT] = adapt_scale(state[S_ADAPT], norm, gains, dt)
    for k in range(3):
        acc = state[S_ZETA + k]
        for j in range(W.shape[0]):
            acc += W[j, k] * h[j]
        d_hat[k] = acc


@kernel
def fmnndo_predict(state, f_plus_Gu, d_hat, gains, dt) -> None:
    """Predict step: advance z to the next sample with the model term ``f + G u_k``.

    Parameters
    ----------
    state : (N_STATE,) float
        Packed observer state (after :func:`fmnndo_correct` of this sample), updated in place.
    f_plus_Gu : (3,) float
        Known part of x2' with the input actually applied at sample k.
    d_hat : (3,) float
        D_hat_k from the correct step.
    gains : (G_GAINS,) float
        Packed gains.
    dt : float
        Sample period, s.
    """
    norm = 0.0
    for k in range(3):
        norm += state[S_E + k] * state[S_E + k]
    root = math.sqrt(math.sqrt(norm) + _EPS)
    multivariable = gains[G_MULTIVARIABLE] != 0.0
    # k1 follows sqrt(ell): the ratio k1 / sqrt(k2) of the super-twisting tuning is kept (theory 5.7).
    k1 = gains[G_K1] * math.sqrt(1.0 + state[S_ADAPT])
    for k in range(3):
        e = state[S_E + k]
        sqrt_term = e / root if multivariable else sig(e, 0.5)
        state[S_Z + k] += dt * (f_plus_Gu[k] + d_hat[k] + k1 * sqrt_term + gains[G_K3] * e)


class Fmnndo:
    """One FMNNDO with its RBF network: a plain object with a correct/predict contract.

    Parameters
    ----------
    gains : ObserverGains
        Observer gains.
    network : RbfNetwork
        Layout of the RBF network (the input dimension must match ``xi``).
    dt : float
        Sample period, s.
    state, W : ndarray, optional
        Caller-owned buffers for the packed state ``(N_STATE,)`` and ``W_hat (N, 3)``.

    Notes
    -----
    Per sample: ``d_hat = obs.correct(x2, xi)``, compute the control, then
    ``obs.predict(f_plus_Gu)``. The arrays ``state``, ``W``, ``h`` and ``gains_vec`` are the
    packed state that composite kernels (``formation``, ``attitude``) drive directly.
    """

    def __init__(
        self, gains: ObserverGains, network: RbfNetwork, dt: float,
        state: np.ndarray | None = None, W: np.ndarray | None = None,
    ) -> None:
        if not dt > 0:
            raise ValueError(f"observer dt = {dt}: must be > 0")
        self.gains = gains
        self.network = network
        self.dt = float(dt)
        self.gains_vec = gains.vector()
        self.centres = network.centres()
        self.inv_two_b2 = network.inv_two_b2()
        self.state = buffer(state, (N_STATE,))
        self.W = buffer(W, (network.nodes, 3))
        self.h = np.zeros(network.nodes)
        self.d_hat = np.zeros(3)

    def reset(self) -> None:
        """Back to the initial condition (z taken from the next measurement, W = zeta = rho = 0)."""
        self.state[:] = 0.0
        self.W[:] = 0.0
        self.h[:] = 0.0
        self.d_hat[:] = 0.0

    def correct(self, x2: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """Take the measurement of this sample; return D_hat (3,) (an internal buffer)."""
        fmnndo_correct(
            self.state, self.W, self.h, np.asarray(x2, float), np.asarray(xi, float),
            self.centres, self.inv_two_b2, self.gains_vec, self.dt, self.d_hat,
        )
        return self.d_hat

    def predict(self, f_plus_Gu: np.ndarray) -> None:
        """Advance z with ``f + G u`` of this sample."""
        fmnndo_predict(self.state, np.asarray(f_plus_Gu, float), self.d_hat, self.gains_vec, self.dt)

    @property
    def e(self) -> np.ndarray:
        """``(3,)`` last observation error x2 - z."""
        return self.state[S_E:S_E + 3]

    @property
    def zeta(self) -> np.ndarray:
        """``(3,)`` super-twisting integral state."""
        return self.state[S_ZETA:S_ZETA + 3]

    @property
    def rho_hat(self) -> float:
        """Adaptive bound estimate."""
        return float(self.state[S_RHO])

    @property
    def gain_scale(self) -> float:
        """Adaptive gain scale ``ell`` (1 without adaptation; theory 5.7)."""
        return 1.0 + float(self.state[S_ADAPT])
