"""Hover trim (theory 2.6, 10.1) and the affine torque map at trim (theory 3.3, 10.2)."""

from __future__ import annotations

import numpy as np
import pytest

from heliform.airframe import load_airframe
from sitl.fleet import FleetPlant
from sitl.trim import hover_trim, trim_residual

AIRFRAME = load_airframe()
TRIM = hover_trim(AIRFRAME)


@pytest.mark.parametrize(
    ("field", "expected", "tolerance"),
    [
        ("T_M_N", 48.027, 5e-4),
        ("T_T_N", 2.430, 5e-4),
        ("a_rad", 0.01716, 5e-6),
        ("b_rad", 0.00804, 5e-6),
        ("phi_rad", 0.04253, 5e-6),
        ("theta_rad", -0.01715, 5e-6),
    ],
)
def test_hover_trim_matches_the_theory_table(field, expected, tolerance):
    assert abs(getattr(TRIM, field) - expected) < tolerance


def test_hover_trim_residual_is_below_1e_9():
    assert TRIM.residual < 1e-9
    assert (
        np.linalg.norm(trim_residual(np.r_[TRIM.inputs(), TRIM.phi_rad, TRIM.theta_rad], AIRFRAME.vector()))
        < 1e-9
    )


def test_hover_trim_has_the_thrust_vector_vertical_and_the_tail_balancing_the_rotor():
    assert abs(TRIM.theta_rad + TRIM.a_rad) < 5e-5  # theta ~ -a
    Q_M = AIRFRAME.CQ_M * TRIM.T_M_N**1.5 + AIRFRAME.DQ_M
    assert abs(Q_M - 2.112) < 1e-3
    assert abs(TRIM.T_T_N / (Q_M / AIRFRAME.l_T_m) - 1.0) < 0.01
    assert TRIM.T_M_N / (AIRFRAME.mass_kg * AIRFRAME.g_mps2) == pytest.approx(0.999, abs=1e-3)


@pytest.mark.parametrize("psi", [0.7, -2.0, np.pi])
def test_hover_trim_does_not_depend_on_heading(psi):
    turned = hover_trim(AIRFRAME, psi)
    assert turned.residual < 1e-9
    assert turned.psi_rad == psi
    np.testing.assert_allclose(turned.inputs(), TRIM.inputs(), rtol=0, atol=1e-10)
    assert abs(turned.phi_rad - TRIM.phi_rad) < 1e-10
    assert abs(turned.theta_rad - TRIM.theta_rad) < 1e-10


def test_perturbed_airframe_trims_to_its_own_weight():
    heavy = AIRFRAME.perturbed(mass=0.1, inertia=0.15, h_M=0.05, k_beta=-0.1, CQ_M=0.1)
    trim = hover_trim(heavy)
    assert trim.residual < 1e-9
    assert abs(trim.T_M_N / (1.1 * TRIM.T_M_N) - 1.0) < 2e-3


def test_trim_state_and_inputs_have_the_documented_layout():
    x = TRIM.state(p_ned=(1.0, 2.0, -10.0))
    np.testing.assert_array_equal(x[0:3], [1.0, 2.0, -10.0])
    np.testing.assert_array_equal(x[3:6], 0.0)
    np.testing.assert_array_equal(x[6:9], [TRIM.phi_rad, TRIM.theta_rad, 0.0])
    np.testing.assert_array_equal(x[9:12], 0.0)
    np.testing.assert_array_equal(TRIM.inputs(), [TRIM.T_M_N, TRIM.T_T_N, TRIM.a_rad, TRIM.b_rad])


def test_open_loop_hover_from_trim_stays_put():
    plant = FleetPlant([AIRFRAME], TRIM.state(p_ned=(0.0, 0.0, -10.0))[None, :], dt=1e-3)
    u = TRIM.inputs()[None, :]
    max_v = max_w = 0.0
    for _ in range(1000):
        plant.step(u)
        max_v = max(max_v, float(np.linalg.norm(plant.x[0, 3:6])))
        max_w = max(max_w, float(np.linalg.norm(plant.x[0, 9:12])))
    assert plant.t == pytest.approx(1.0, abs=1e-12)
    # theory 10.1: measured 4e-12 and 2e-12 by the independent implementation
    assert max_v < 1e-9
    assert max_w < 1e-9
    assert np.abs(plant.x[0, 0:3] - [0.0, 0.0, -10.0]).max() < 1e-9


# Affine torque map of theory 3.3, written out here (the controller keeps its own copy in fcs).
def torque_map(T_M: float, T_T_prev: float) -> tuple[np.ndarray, np.ndarray]:
    a = AIRFRAME
    Q_M = a.CQ_M * T_M**1.5 + a.DQ_M
    Q_T = a.CQ_T * abs(T_T_prev) ** 1.5 * np.sign(T_T_prev) + a.DQ_T
    K = a.h_M_m * T_M + a.k_beta_Nm_per_rad
    A = np.array(
        [
            [-Q_M, K, -a.h_T_m],
            [K, Q_M, 0.0],
            [a.y_M_m * T_M, a.l_M_m * T_M, a.l_T_m],
        ]
    )
    B = np.array([-a.y_M_m * T_M, a.l_M_m * T_M + Q_T, -Q_M])
    return A, B


def test_affine_torque_map_reproduces_zero_torque_at_trim():
    A, B = torque_map(TRIM.T_M_N, TRIM.T_T_N)
    u_a = np.array([TRIM.a_rad, TRIM.b_rad, TRIM.T_T_N])
    residual = np.linalg.norm(A @ u_a + B)
    assert residual < 1e-3  # theory 3.3 quotes 3.8e-4 N m
    assert residual > 1e-5  # it is an approximation: the exact map would give round-off


@pytest.mark.parametrize(
    ("T_M", "det_expected", "cond_expected"),
    [
        (20.0, -844.0, 36.0),
        (48.0, -1351.0, 45.0),
        (100.0, -2617.0, 63.0),
    ],
)
def test_affine_torque_map_is_well_conditioned_over_the_thrust_range(T_M, det_expected, cond_expected):
    A, _ = torque_map(T_M, TRIM.T_T_N)
    assert np.linalg.det(A) == pytest.approx(det_expected, rel=0.01)
    assert np.linalg.cond(A) == pytest.approx(cond_expected, rel=0.03)
    assert np.linalg.cond(A) < 70.0
