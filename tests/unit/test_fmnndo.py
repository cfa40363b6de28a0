"""Theory section 10 item 7: the FMNNDO on x'' = u + D with a state-dependent D."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.control.fmnndo import Fmnndo, ObserverGains
from fcs.control.rbf import RbfNetwork


def disturbance(t: float, x: np.ndarray, xd: np.ndarray) -> np.ndarray:
    return np.array([math.sin(2 * t) + 0.5 * x[0], 0.8 * math.cos(t) + math.tanh(xd[1]), 0.5 * math.sin(0.5 * t) + 1])


def estimation_errors(multivariable: bool, dt: float = 1e-3, duration: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Run the closed loop u = -4x - 4x' - D_hat; return times and |D - D_hat|_inf."""
    gains = ObserverGains(k1=3.0, k2=6.0, k3=3.0, Gamma=2.0, multivariable=multivariable)  # theory 5.5, outer
    obs = Fmnndo(gains, RbfNetwork(9, -2.0, 2.0, 2.0), dt)
    state = np.array([1.0, -0.5, 0.3, 0.0, 0.0, 0.0])
    steps = round(duration / dt)
    t_axis = np.arange(steps) * dt
    err = np.empty(steps)
    for k in range(steps):
        t = t_axis[k]
        x, xd = state[:3], state[3:]
        d_hat = obs.correct(xd, state).copy()
        u = -4 * x - 4 * xd - d_hat
        obs.predict(u)
        err[k] = np.abs(disturbance(t, x, xd) - d_hat).max()

        def f(tt: float, s: np.ndarray, u: np.ndarray = u) -> np.ndarray:
            return np.concatenate([s[3:], u + disturbance(tt, s[:3], s[3:])])

        k1 = f(t, state)
        k2 = f(t + dt / 2, state + dt / 2 * k1)
        k3 = f(t + dt / 2, state + dt / 2 * k2)
        k4 = f(t + dt, state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return t_axis, err


@pytest.mark.parametrize(("multivariable", "bound"), [(True, 1e-2), (False, 2e-2)])
def test_observer_estimate_error_stays_below_bound_after_three_seconds(multivariable: bool, bound: float) -> None:
    t, err = estimation_errors(multivariable)
    assert err[t > 3.0].max() < bound


def test_multivariable_observer_converges_in_finite_time_before_half_a_second() -> None:
    t, err = estimation_errors(True, duration=1.2)
    assert err[(t >= 0.5) & (t <= 1.0)].max() < 1e-2
    assert err[0] > 0.5  # it did start far off


def test_observer_without_network_still_converges_the_finite_time_terms_carry_it() -> None:
    gains = ObserverGains(k1=3.0, k2=6.0, k3=3.0, Gamma=0.0)
    obs = Fmnndo(gains, RbfNetwork(), 1e-3)
    # constant disturbance 2 on a free double integrator: x2' = D
    x2 = np.zeros(3)
    estimates = []
    for _ in range(3000):
        estimates.append(obs.correct(x2, np.zeros(6)).copy())
        obs.predict(np.zeros(3))
        x2 = x2 + 1e-3 * 2.0
    # the switching term chatters by about (k2 + rho) dt per sample: compare the mean of the last 0.5 s
    np.testing.assert_allclose(np.mean(estimates[-500:], axis=0), 2.0, atol=1e-3)
    assert np.all(obs.W == 0.0)
