"""Theory section 10 item 8: the NFTSM sliding phase settles in the predicted finite time."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.nftsm import NftsmGains, nftsm_reaching, settling_time
from fcs.control.sig import sig

OUTER = NftsmGains(c1=0.5, c2=1.0, gamma1=2.0, gamma2=1.5, k1=1.5, k2=0.8, rho=0.5)  # theory 6.2


def slide(e0: float, gains: NftsmGains, dt: float = 1e-4, duration: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Integrate e'' = nu from a point on s = 0 (e' chosen so that s(0) = 0)."""
    e = np.array([e0, 0.0, 0.0])
    ed = np.zeros(3)
    ed[0] = -sig((e0 + gains.c1 * sig(e0, gains.gamma1)) / gains.c2, 1.0 / gains.gamma2)
    s = np.zeros(3)
    nu = np.zeros(3)
    vec = gains.vector()
    steps = round(duration / dt)
    out = np.empty(steps)
    for k in range(steps):
        out[k] = e[0]
        nftsm_reaching(e, ed, vec, s, nu)
        ed = ed + dt * nu
        e = e + dt * ed
    return np.arange(steps) * dt, out


def test_settling_time_formula_gives_the_theory_value() -> None:
    assert settling_time(1.0, OUTER) == pytest.approx(2.796, abs=2e-3)


def test_simulated_sliding_phase_settles_within_two_percent_of_the_formula() -> None:
    t, e = slide(1.0, OUTER)
    settled = t[np.flatnonzero(np.abs(e) >= 1e-6)[-1] + 1]
    assert settled == pytest.approx(settling_time(1.0, OUTER), rel=0.02)


def test_error_reaches_numerical_zero_in_finite_time_not_exponentially() -> None:
    t, e = slide(1.0, OUTER)
    ts = settling_time(1.0, OUTER)
    # An exponential decay with the same initial rate would still be at ~1e-1..1e-2 at t_s.
    assert np.abs(e[(t > 1.05 * ts) & (t < 1.5 * ts)]).max() < 1e-8
    # ... and before t_s the decay accelerates: log|e| drops faster in the last quarter.
    i1, i2, i3 = (np.searchsorted(t, f * ts) for f in (0.25, 0.5, 0.9))
    early = np.log(abs(e[i1])) - np.log(abs(e[i2]))
    late = np.log(abs(e[i2])) - np.log(abs(e[i3]))
    assert late > 1.5 * early
