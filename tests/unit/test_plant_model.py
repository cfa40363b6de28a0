"""The plant's equations of motion (sitl.model): kinematics, forces, integrator (theory 1, 2, 10.3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from heliform.airframe import P_DQM, P_DQT, P_G, load_airframe
from sitl import model

AIRFRAME = load_airframe()
PRM = AIRFRAME.vector()
ZERO3 = np.zeros(3)

ANGLES = [
    (0.0, 0.0, 0.0),
    (0.04253, -0.01715, 0.0),
    (0.3, -0.4, 2.5),
    (-1.2, 1.3, -3.0),
    (2.9, 0.7, 1.0),
]


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    out = np.empty((3, 3))
    model.rotation(phi, theta, psi, out)
    return out


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    out = np.empty((3, 3))
    model.euler_rate_matrix(phi, theta, out)
    return out


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def random_state(rng: np.random.Generator) -> np.ndarray:
    x = np.empty(12)
    x[0:3] = rng.normal(0.0, 10.0, 3)
    x[3:6] = rng.normal(0.0, 3.0, 3)
    x[6:9] = rng.uniform(-1.0, 1.0, 3) * [1.2, 1.2, 3.0]
    x[9:12] = rng.normal(0.0, 1.0, 3)
    return x


def random_inputs(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(0.0, 100.0), rng.uniform(-10.0, 10.0), *rng.uniform(-0.3, 0.3, 2)])


@pytest.mark.parametrize("angles", ANGLES)
def test_rotation_is_orthonormal_with_determinant_one(angles):
    R = rotation(*angles)
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12
    assert abs(np.linalg.det(R) - 1.0) < 1e-12


@pytest.mark.parametrize("angles", ANGLES)
def test_rotation_is_the_product_rz_ry_rx(angles):
    phi, theta, psi = angles
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation(*angles), Rz @ Ry @ Rx, rtol=0, atol=1e-15)


def test_rotation_signs_follow_the_contract():
    # theta < 0 is nose down: the body x axis points below the horizon (positive NED z).
    assert (rotation(0.0, -0.2, 0.0) @ [1, 0, 0])[2] > 0.19
    # phi > 0 is right wing down: the body y axis points down.
    assert (rotation(0.2, 0.0, 0.0) @ [0, 1, 0])[2] > 0.19
    # psi > 0 turns the nose from north towards east.
    assert (rotation(0.0, 0.0, 0.2) @ [1, 0, 0])[1] > 0.19


@pytest.mark.parametrize("angles", ANGLES[:-1])
def test_rotation_rate_equals_r_times_skew_omega_by_central_differences(angles):
    theta0 = np.array(angles)
    omega = np.array([0.7, -0.4, 1.1])
    theta_dot = euler_rate_matrix(theta0[0], theta0[1]) @ omega
    h = 1e-5
    R_dot = (rotation(*(theta0 + h * theta_dot)) - rotation(*(theta0 - h * theta_dot))) / (2.0 * h)
    expected = rotation(*theta0) @ skew(omega)
    assert np.abs(R_dot - expected).max() < 1e-9


@pytest.mark.parametrize("angles", ANGLES)
def test_analytic_w_dot_matches_central_differences(angles):
    phi, theta, _ = angles
    phidot, thetadot = 0.8, -0.6
    h = 1e-6
    numeric = (
        euler_rate_matrix(phi + h * phidot, theta + h * thetadot)
        - euler_rate_matrix(phi - h * phidot, theta - h * thetadot)
    ) / (2.0 * h)
    analytic = np.empty((3, 3))
    model.euler_rate_matrix_dot(phi, theta, phidot, thetadot, analytic)
    assert np.abs(analytic - numeric).max() < 1e-6


def test_euler_rate_matrix_has_determinant_one_over_cos_theta():
    for phi, theta, _ in ANGLES:
        assert abs(np.linalg.det(euler_rate_matrix(phi, theta)) - 1.0 / np.cos(theta)) < 1e-12


# Sign contract of theory 2.2 / 2.3: (inputs, component, sign of the result).
FORCE_TORQUE_SIGNS = [
    ("a > 0 tilts the thrust aft", [50.0, 0.0, 0.1, 0.0], "force", 0, -1),
    ("b > 0 tilts the thrust right", [50.0, 0.0, 0.0, 0.1], "force", 1, +1),
    ("thrust points up the shaft", [50.0, 0.0, 0.0, 0.0], "force", 2, -1),
    ("tail thrust pushes the tail left", [0.0, 2.0, 0.0, 0.0], "force", 1, -1),
    ("tail thrust yaws the nose right", [0.0, 2.0, 0.0, 0.0], "torque", 2, +1),
    ("main-rotor reaction yaws the nose left", [50.0, 0.0, 0.0, 0.0], "torque", 2, -1),
    ("b > 0 rolls right", [50.0, 0.0, 0.0, 0.1], "torque", 0, +1),
    ("a > 0 pitches nose up", [50.0, 0.0, 0.1, 0.0], "torque", 1, +1),
]


@pytest.mark.parametrize(("what", "u", "which", "axis", "sign"), FORCE_TORQUE_SIGNS)
def test_force_and_torque_signs_follow_theory_section_2(what, u, which, axis, sign):
    out = np.empty(3)
    (model.body_force if which == "force" else model.body_torque)(np.array(u), PRM, out)
    assert np.sign(out[axis]) == sign, what


def test_tail_rotor_torque_uses_signed_power_for_negative_thrust():
    tau_pos, tau_neg = np.empty(3), np.empty(3)
    model.body_torque(np.array([0.0, 4.0, 0.0, 0.0]), PRM, tau_pos)
    model.body_torque(np.array([0.0, -4.0, 0.0, 0.0]), PRM, tau_neg)
    # M = Q_T = CQ_T sig^1.5(T_T) + DQ_T: symmetric about DQ_T, finite for T_T < 0.
    q = AIRFRAME.CQ_T * 4.0**1.5
    assert tau_pos[1] == pytest.approx(q + AIRFRAME.DQ_T, rel=1e-14)
    assert tau_neg[1] == pytest.approx(-q + AIRFRAME.DQ_T, rel=1e-14)


@pytest.mark.parametrize("seed", range(6))
def test_kernel_derivative_matches_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    prm = dataclasses.replace(AIRFRAME, drag_kg_per_m=rng.uniform(0.0, 3.0), l_M_m=0.02, y_M_m=-0.01).vector()
    x, u = random_state(rng), random_inputs(rng)
    d_acc, d_tau, wind = rng.normal(0, 1, 3), rng.normal(0, 0.1, 3), rng.normal(0, 4, 3)
    out = np.empty(12)
    model.derivative(x, u, prm, d_acc, d_tau, wind, out)
    ref = model.derivative_reference(x, u, prm, d_acc, d_tau, wind)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)


def _rk4_run(x0, u, prm, dt, t_end, d_acc=ZERO3, d_tau=ZERO3, wind=ZERO3):
    x = np.array(x0, dtype=float)[None, :].copy()
    args = [np.asarray(a, dtype=float)[None, :] for a in (u, prm, d_acc, d_tau, wind)]
    work = model.rk4_work()
    for _ in range(round(t_end / dt)):
        model.rk4_step_fleet(x, *args[:2], *args[2:], dt, work)
    return x[0]


# A manoeuvring, non-trim flight: off-trim inputs, rates, a drag and steady disturbances.
MANOEUVRE_X0 = np.array([1.0, -2.0, -10.0, 2.0, -1.0, 0.5, 0.1, -0.2, 0.3, 0.4, -0.3, 0.6])
MANOEUVRE_U = np.array([52.0, 3.1, 0.04, -0.03])
MANOEUVRE_PRM = dataclasses.replace(AIRFRAME, drag_kg_per_m=0.4).vector()
MANOEUVRE_D = (np.array([0.3, -0.2, 0.1]), np.array([0.02, -0.01, 0.03]), np.array([-6.0, 4.0, 0.5]))


def test_rk4_matches_solve_ivp_at_tight_tolerance():
    t_end = 1.0
    rk4 = _rk4_run(MANOEUVRE_X0, MANOEUVRE_U, MANOEUVRE_PRM, 1e-3, t_end, *MANOEUVRE_D)
    sol = solve_ivp(
        lambda t, x: model.derivative_reference(x, MANOEUVRE_U, MANOEUVRE_PRM, *MANOEUVRE_D),
        (0.0, t_end),
        MANOEUVRE_X0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    assert sol.success
    assert np.abs(rk4 - sol.y[:, -1]).max() < 1e-9


def test_rk4_converges_at_fourth_order():
    t_end = 1.0
    reference = _rk4_run(MANOEUVRE_X0, MANOEUVRE_U, MANOEUVRE_PRM, 2.5e-4, t_end, *MANOEUVRE_D)
    errors = [
        np.abs(_rk4_run(MANOEUVRE_X0, MANOEUVRE_U, MANOEUVRE_PRM, dt, t_end, *MANOEUVRE_D) - reference).max()
        for dt in (0.04, 0.02, 0.01)
    ]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(13.0 < r < 19.0 for r in ratios), (errors, ratios)


def test_torque_free_force_free_spin_conserves_energy_and_inertial_angular_momentum():
    prm = PRM.copy()
    prm[P_DQM] = prm[P_DQT] = prm[P_G] = 0.0  # u = 0 then gives f = 0 and tau = 0
    J = AIRFRAME.inertia()
    x = np.zeros((1, 12))
    x[0, 6:9] = [0.1, -0.2, 0.3]
    x[0, 9:12] = [0.3, 0.2, 3.0]
    u = np.zeros((1, 4))
    zero = np.zeros((1, 3))
    work = model.rk4_work()

    def invariants(xi):
        w = xi[9:12]
        return 0.5 * w @ (J * w), rotation(*xi[6:9]) @ (J * w)

    e0, h0 = invariants(x[0])
    max_theta = 0.0
    for _ in range(3000):
        model.rk4_step_fleet(x, u, prm[None, :], zero, zero, zero, 1e-3, work)
        max_theta = max(max_theta, abs(x[0, 7]))
    e1, h1 = invariants(x[0])
    assert max_theta < 0.5  # far from the Euler-angle singularity
    # measured: 1e-14 (energy) and 9e-13 (momentum) after 3 s at 1 ms
    assert abs(e1 - e0) / e0 < 1e-11
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-11
    assert np.linalg.norm(x[0, 3:6]) == 0.0


def test_fleet_step_gives_each_vehicle_the_trajectory_it_has_alone_bit_for_bit():
    rng = np.random.default_rng(7)
    n = 5
    airframes = [
        AIRFRAME.perturbed(mass=rng.uniform(-0.1, 0.1), drag_kg_per_m=rng.uniform(0, 1)) for _ in range(n)
    ]
    prm = np.stack([a.vector() for a in airframes])
    x = np.stack([random_state(rng) * 0.3 for _ in range(n)])
    u = np.stack([random_inputs(rng) for _ in range(n)])
    d_acc, d_tau, wind = rng.normal(0, 1, (n, 3)), rng.normal(0, 0.1, (n, 3)), rng.normal(0, 3, (n, 3))
    singles = [x[i : i + 1].copy() for i in range(n)]
    work = model.rk4_work()
    for _ in range(300):
        model.rk4_step_fleet(x, u, prm, d_acc, d_tau, wind, 1e-3, work)
        for i in range(n):
            sl = slice(i, i + 1)
            model.rk4_step_fleet(singles[i], u[sl], prm[sl], d_acc[sl], d_tau[sl], wind[sl], 1e-3, work)
    assert np.array_equal(x, np.concatenate(singles))
    assert np.abs(x).max() > 1.0  # the vehicles did move
