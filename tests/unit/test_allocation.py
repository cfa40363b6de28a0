"""Theory section 10 item 2: the affine torque map and its inverse (controller side)."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.allocation import allocate, torque_map
from heliform.airframe import load_airframe
from sitl.model import body_torque
from sitl.trim import hover_trim

PRM = load_airframe().vector()


@pytest.mark.parametrize(
    ("T_M", "det", "cond_max"),
    [
        (20.0, -844.0, 40.0),
        (48.0, -1351.0, 50.0),
        (100.0, -2617.0, 70.0),
    ],
)
def test_torque_map_is_invertible_over_the_thrust_range(T_M: float, det: float, cond_max: float) -> None:
    A, B = np.zeros((3, 3)), np.zeros(3)
    torque_map(T_M, 2.43, PRM, A, B)
    assert np.linalg.det(A) == pytest.approx(det, rel=2e-3)
    assert np.linalg.cond(A) < cond_max


def test_affine_map_at_trim_leaves_less_than_a_millinewton_metre() -> None:
    trim = hover_trim(load_airframe())
    A, B = np.zeros((3, 3)), np.zeros(3)
    torque_map(trim.T_M_N, trim.T_T_N, PRM, A, B)
    ua = np.array([trim.a_rad, trim.b_rad, trim.T_T_N])
    assert np.linalg.norm(A @ ua + B) < 1e-3


def test_allocation_realises_the_commanded_torque_on_the_full_model() -> None:
    trim = hover_trim(load_airframe())
    A, B = np.zeros((3, 3)), np.zeros(3)
    out, realised = np.zeros(3), np.zeros(3)
    tau_c = np.array([0.3, -0.2, 0.1])
    allocate(tau_c, trim.T_M_N, trim.T_T_N, PRM, A, B, out, realised)
    np.testing.assert_allclose(realised, tau_c, atol=1e-12)
    full = np.zeros(3)
    body_torque(np.array([trim.T_M_N, out[2], out[0], out[1]]), PRM, full)
    # small-angle model error only (theory 3.3): a few mN m
    assert np.linalg.norm(full - tau_c) < 0.02


def test_allocation_saturates_and_reports_the_torque_it_can_realise() -> None:
    A, B = np.zeros((3, 3)), np.zeros(3)
    out, realised = np.zeros(3), np.zeros(3)
    allocate(np.array([100.0, 0.0, 0.0]), 48.0, 2.43, PRM, A, B, out, realised)
    assert abs(out[0]) <= 0.35 and abs(out[1]) <= 0.35 and abs(out[2]) <= 15.0
    np.testing.assert_allclose(realised, A @ out + B, atol=1e-12)
    assert realised[0] < 100.0
