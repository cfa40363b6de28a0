"""Theory section 10 item 6: the finite-time differentiator on f = sin t + 0.5 cos 2t."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.control.levant import LevantFilter


def run(dt: float, duration: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    filt = LevantFilter([6.0], dt)
    steps = round(duration / dt)
    t = np.arange(steps) * dt
    out = np.empty((steps, 3))
    f = np.zeros(1)
    for k in range(steps):
        f[0] = math.sin(t[k]) + 0.5 * math.cos(2 * t[k])
        out[k] = filt.step(f)[0]
    f0 = np.sin(t) + 0.5 * np.cos(2 * t)
    f1 = np.cos(t) - np.sin(2 * t)
    f2 = -np.sin(t) - 2 * np.cos(2 * t)
    exact = np.stack([f0, f1, f2], axis=1)
    return t, np.abs(out - exact)


@pytest.fixture(scope="module")
def fine() -> tuple[np.ndarray, np.ndarray]:
    return run(1e-4)


def test_differentiator_errors_after_five_seconds_meet_the_theory_bounds(fine) -> None:
    t, err = fine
    late = err[t > 5.0].max(axis=0)
    assert late[0] < 1e-9
    assert late[1] < 5e-4
    assert late[2] < 5e-3


def test_second_derivative_converges_in_finite_time_before_two_and_a_half_seconds(fine) -> None:
    t, err = fine
    above = np.flatnonzero(err[:, 2] >= 0.05)
    assert t[above[-1] + 1] < 2.5


def test_differentiator_error_grows_about_in_proportion_to_the_step() -> None:
    t, err = run(1e-3)
    late = err[t > 5.0].max(axis=0)
    # theory 7.5: 3.5e-8, 1.3e-3, 2.1e-2 at dt = 1e-3 (and 1e-4 gives 10-1000x less)
    assert 1e-9 < late[0] < 1e-7
    assert 5e-4 < late[1] < 3e-3
    assert 5e-3 < late[2] < 5e-2


def test_angle_axes_are_fed_through_the_wrap() -> None:
    filt = LevantFilter([50.0], 1e-3, angle_axes=[1.0])
    f = np.array([math.pi - 0.01])
    for _ in range(100):
        filt.step(f)
    f[0] = -math.pi + 0.01  # crossing +-pi is a 0.02 rad step, not -2 pi
    out = filt.step(f)
    assert abs(out[0, 1]) < 10.0
    for _ in range(2000):
        out = filt.step(f)
    assert out[0, 0] == pytest.approx(math.pi + 0.01, abs=1e-6)
