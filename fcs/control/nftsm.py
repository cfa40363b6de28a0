"""Nonsingular fast terminal sliding mode (theory 6.1, 6.2, 8).

Per axis, for an error e and its rate e_dot:

.. code-block:: text

    s  = e + c1 sig^g1(e) + c2 sig^g2(e_dot)
    nu = -(1/(c2 g2)) sig^(2-g2)(e_dot) (1 + c1 g1 |e|^(g1-1)) - k1 s - k2 sig^rho(s)

With ``e_ddot = nu + (disturbance - estimate)`` the surface obeys
``s' = c2 g2 |e_dot|^(g2-1) (-k1 s - k2 sig^rho(s) + residual)``; on s = 0 each axis settles
in the finite time :func:`settling_time`. Only non-negative powers appear (1 < g2 < 2,
g1 > g2), so the law is nonsingular at e = 0.
"""

from __future__ import annotations

from fcs.control.sig import sig
from heliform.controller import N_C1, N_C2, N_G1, N_G2, N_K1, N_K2, N_RHO, NftsmGains
from heliform.jit import kernel

__all__ = ["NftsmGains", "nftsm_reaching", "settling_time"]

@kernel
def nftsm_reaching(e, e_dot, gains, s_out, nu_out) -> None:
    """Sliding variable and reaching term for three axes.

    Parameters
    ----------
    e, e_dot : (3,) float
        Error and its rate.
    gains : (N_GAINS,) float
        Packed :class:`NftsmGains`.
    s_out, nu_out : (3,) float
        Receive s and nu.
    """
    c1, c2, g1, g2 = gains[N_C1], gains[N_C2], gains[N_G1], gains[N_G2]
    k1, k2, rho = gains[N_K1], gains[N_K2], gains[N_RHO]
    for k in range(3):
        s = e[k] + c1 * sig(e[k], g1) + c2 * sig(e_dot[k], g2)
        s_out[k] = s
        nu_out[k] = (
            -(1.0 / (c2 * g2)) * sig(e_dot[k], 2.0 - g2) * (1.0 + c1 * g1 * abs(e[k]) ** (g1 - 1.0))
            - k1 * s
            - k2 * sig(s, rho)
        )


def settling_time(e0: float, gains: NftsmGains) -> float:
    """Exact time to reach e = 0 from ``|e0|`` on the surface s = 0 (theory 6.2).

    ``t_s = integral_0^|e0| c2^(1/g2) (x + c1 x^g1)^(-1/g2) dx``.
    """
    from scipy.integrate import quad  # here, not at the top: it costs a flight controller 0.4 s to start

    g2 = gains.gamma2

    def integrand(x: float) -> float:
        return gains.c2 ** (1.0 / g2) * (x + gains.c1 * x**gains.gamma1) ** (-1.0 / g2)

    value, _ = quad(integrand, 0.0, abs(e0), limit=200)
    return float(value)
