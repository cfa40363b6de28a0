"""The 6-DOF small-scale helicopter: equations of motion of theory.md section 2.

Everything here is a :func:`heliform.jit.kernel`: scalar float arithmetic, ``math`` functions
and indexing of float64 arrays, so numba compiles it and plain Python runs the very same source
(``HELIFORM_JIT=0``). :func:`derivative_reference` is a second, independent and readable NumPy
version of the same equations, used by the tests to check the kernels.

Frames and conventions (theory section 1, the project's contract):

- inertial frame NED, gravity ``+g e3``; body frame FRD with its origin at the CG;
- Euler angles ``(phi, theta, psi)``, Z-Y-X, ``R = Rz(psi) Ry(theta) Rx(phi)`` maps body to NED.

State of one vehicle, ``x : (12,) float``::

    x[0:3]   p_ned    m      position, NED
    x[3:6]   v_ned    m/s    velocity, NED
    x[6:9]   euler    rad    (phi, theta, psi), Z-Y-X
    x[9:12]  omega_b  rad/s  body rates (p, q, r), FRD

Inputs, ``u : (4,) float``: ``[T_M N, T_T N, a rad, b rad]`` (main-rotor thrust, tail-rotor
thrust, longitudinal and lateral flapping). Parameters, ``prm : (N_PARAMS,) float``: the true
plant's :meth:`heliform.airframe.Airframe.vector`, indexed by the ``P_*`` constants.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.airframe import (
    N_PARAMS,
    P_CQM,
    P_CQT,
    P_DQM,
    P_DQT,
    P_DRAG,
    P_G,
    P_HM,
    P_HT,
    P_JX,
    P_JY,
    P_JZ,
    P_KBETA,
    P_LM,
    P_LT,
    P_MASS,
    P_YM,
)
from heliform.jit import kernel
from heliform.kinematics import euler_rate_matrix, euler_rate_matrix_dot, rotation

__all__ = [
    "IX_EULER",
    "IX_OMEGA",
    "IX_POS",
    "IX_VEL",
    "N_INPUTS",
    "N_PARAMS",
    "N_STATES",
    "U_A",
    "U_B",
    "U_TM",
    "U_TT",
    "body_force",
    "body_torque",
    "derivative",
    "derivative_reference",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "rk4_step_fleet",
    "rk4_work",
    "rotation",
]

N_STATES = 12
N_INPUTS = 4
#: Slices of the state vector.
IX_POS = slice(0, 3)
IX_VEL = slice(3, 6)
IX_EULER = slice(6, 9)
IX_OMEGA = slice(9, 12)
#: Indices of the input vector.
U_TM, U_TT, U_A, U_B = 0, 1, 2, 3


# -- scalar building blocks (tuples, no arrays: numba keeps them in registers) ---------------------
@kernel
def _sig15(v: float) -> float:
    """``|v|^1.5 sign(v)`` = ``v sqrt(|v|)``."""
    return v * math.sqrt(abs(v))


@kernel
def _force(T_M: float, T_T: float, a: float, b: float) -> tuple[float, float, float]:
    """Body force (theory 2.2) as a tuple ``(X, Y, Z)``, N, FRD."""
    X_M = -T_M * math.sin(a)
    Y_M = T_M * math.sin(b)
    Z_M = -T_M * math.cos(a) * math.cos(b)
    return X_M, Y_M - T_T, Z_M


@kernel
def _torque(T_M: float, T_T: float, a: float, b: float, prm: np.ndarray) -> tuple[float, float, float]:
    """Body torque (theory 2.3) as a tuple ``(L, M, N)``, N m, FRD."""
    h_M = prm[P_HM]
    l_M = prm[P_LM]
    y_M = prm[P_YM]
    h_T = prm[P_HT]
    l_T = prm[P_LT]
    k_beta = prm[P_KBETA]
    sa = math.sin(a)
    ca = math.cos(a)
    sb = math.sin(b)
    cb = math.cos(b)
    X_M = -T_M * sa
    Y_M = T_M * sb
    Z_M = -T_M * ca * cb
    Q_M = prm[P_CQM] * _sig15(T_M) + prm[P_DQM]
    Q_T = prm[P_CQT] * _sig15(T_T) + prm[P_DQT]
    L = h_M * Y_M + y_M * Z_M + k_beta * b - Q_M * sa - h_T * T_T
    M = -h_M * X_M - l_M * Z_M + k_beta * a + Q_M * sb + Q_T
    N = l_M * Y_M - y_M * X_M - Q_M * ca * cb + l_T * T_T
    return L, M, N


# -- public array kernels ------------------------------------------------------------------------
@kernel
def body_force(u: np.ndarray, prm: np.ndarray, out3: np.ndarray) -> None:
    """Rotor force in the body frame, ``f^b = [X_M, Y_M + Y_T, Z_M]`` (theory 2.2).

    Parameters
    ----------
    u : (4,) float
        ``[T_M N, T_T N, a rad, b rad]``.
    prm : (N_PARAMS,) float
        Airframe vector (unused by the force; kept for a uniform signature).
    out3 : (3,) float
        Written with f^b, N, FRD.
    """
    fx, fy, fz = _force(u[0], u[1], u[2], u[3])
    out3[0] = fx
    out3[1] = fy
    out3[2] = fz


@kernel
def body_torque(u: np.ndarray, prm: np.ndarray, out3: np.ndarray) -> None:
    """Rotor torque in the body frame, ``tau^b = [L, M, N]`` (theory 2.3).

    ``Q_M = CQ_M |T_M|^1.5 sign(T_M) + DQ_M`` and ``Q_T = CQ_T |T_T|^1.5 sign(T_T) + DQ_T``.

    Parameters
    ----------
    u : (4,) float
        ``[T_M N, T_T N, a rad, b rad]``.
    prm : (N_PARAMS,) float
        Airframe vector.
    out3 : (3,) float
        Written with tau^b, N m, FRD.
    """
    L, M, N = _torque(u[0], u[1], u[2], u[3], prm)
    out3[0] = L
    out3[1] = M
    out3[2] = N


@kernel
def derivative(
    x: np.ndarray,
    u: np.ndarray,
    prm: np.ndarray,
    d_acc_ned: np.ndarray,
    d_tau_b: np.ndarray,
    wind_ned: np.ndarray,
    out12: np.ndarray,
) -> None:
    """State derivative of one vehicle (theory 2.1, plus drag on the air-relative velocity).

    ::

        p_dot   = v
        m v_dot = R f^b + m g e3 - k (v - w)|v - w| + m d_acc
        Th_dot  = W omega
        J w_dot = -omega x J omega + tau^b + d_tau

    Parameters
    ----------
    x : (12,) float
        State ``[p_ned m, v_ned m/s, euler rad, omega_b rad/s]``.
    u : (4,) float
        Applied inputs ``[T_M N, T_T N, a rad, b rad]``.
    prm : (N_PARAMS,) float
        True airframe vector.
    d_acc_ned : (3,) float
        Disturbance acceleration d_p, m/s^2, NED.
    d_tau_b : (3,) float
        Disturbance torque d_tau, N m, body FRD.
    wind_ned : (3,) float
        Wind velocity w, m/s, NED (acts through the drag coefficient only).
    out12 : (12,) float
        Written with dx/dt; must not alias ``x``.
    """
    m = prm[P_MASS]
    g = prm[P_G]
    k_drag = prm[P_DRAG]
    T_M = u[0]
    T_T = u[1]
    a = u[2]
    b = u[3]
    phi = x[6]
    theta = x[7]
    psi = x[8]

    fx, fy, fz = _force(T_M, T_T, a, b)
    L, M, N = _torque(T_M, T_T, a, b, prm)

    cf = math.cos(phi)
    sf = math.sin(phi)
    ct = math.cos(theta)
    st = math.sin(theta)
    cp = math.cos(psi)
    sp = math.sin(psi)
    # R f^b, R of theory 1.3
    fn = ct * cp * fx + (sf * st * cp - cf * sp) * fy + (cf * st * cp + sf * sp) * fz
    fe = ct * sp * fx + (sf * st * sp + cf * cp) * fy + (cf * st * sp - sf * cp) * fz
    fd = -st * fx + sf * ct * fy + cf * ct * fz

    vr0 = x[3] - wind_ned[0]
    vr1 = x[4] - wind_ned[1]
    vr2 = x[5] - wind_ned[2]
    drag = k_drag * math.sqrt(vr0 * vr0 + vr1 * vr1 + vr2 * vr2)

    out12[0] = x[3]
    out12[1] = x[4]
    out12[2] = x[5]
    out12[3] = (fn - drag * vr0) / m + d_acc_ned[0]
    out12[4] = (fe - drag * vr1) / m + d_acc_ned[1]
    out12[5] = (fd - drag * vr2) / m + g + d_acc_ned[2]
    _rotational_rates(x, prm, sf, cf, st, ct, L, M, N, d_tau_b, out12)


@kernel
def _rotational_rates(
    x: np.ndarray,
    prm: np.ndarray,
    sf: float,
    cf: float,
    st: float,
    ct: float,
    L: float,
    M: float,
    N: float,
    d_tau_b: np.ndarray,
    out12: np.ndarray,
) -> None:
    """The rotational half of :func:`derivative`: ``out12[6:12]`` = Th_dot and omega_dot.

    ``sf, cf, st, ct`` are sin and cos of roll and pitch, ``L, M, N`` the rotor torque
    tau^b (N m, FRD); the arithmetic is that of :func:`derivative`, in the same order.
    """
    Jx = prm[P_JX]
    Jy = prm[P_JY]
    Jz = prm[P_JZ]
    wp = x[9]
    wq = x[10]
    wr = x[11]
    # W omega, W of theory 1.4
    tt = st / ct
    out12[6] = wp + sf * tt * wq + cf * tt * wr
    out12[7] = cf * wq - sf * wr
    out12[8] = (sf * wq + cf * wr) / ct
    # J omega_dot = -omega x (J omega) + tau + d_tau, J diagonal
    hx = Jx * wp
    hy = Jy * wq
    hz = Jz * wr
    out12[9] = (-(wq * hz - wr * hy) + L + d_tau_b[0]) / Jx
    out12[10] = (-(wr * hx - wp * hz) + M + d_tau_b[1]) / Jy
    out12[11] = (-(wp * hy - wq * hx) + N + d_tau_b[2]) / Jz


@kernel
def rk4_step_fleet(
    x: np.ndarray,
    u: np.ndarray,
    prm: np.ndarray,
    d_acc_ned: np.ndarray,
    d_tau_b: np.ndarray,
    wind_ned: np.ndarray,
    dt: float,
    work: np.ndarray,
) -> None:
    """One classical RK4 step of ``dt`` for N independent vehicles, in place.

    Inputs and disturbances are held constant over the step (zero-order hold). Vehicles are
    stepped one after the other with the same per-vehicle arithmetic, so vehicle i of a fleet
    follows bit for bit the trajectory it would follow alone.

    Parameters
    ----------
    x : (N, 12) float
        States, overwritten with the states at ``t + dt``.
    u : (N, 4) float
        Applied inputs ``[T_M N, T_T N, a rad, b rad]``.
    prm : (N, N_PARAMS) float
        True airframe vectors.
    d_acc_ned : (N, 3) float
        Disturbance accelerations, m/s^2, NED.
    d_tau_b : (N, 3) float
        Disturbance torques, N m, body.
    wind_ned : (N, 3) float
        Wind velocities, m/s, NED.
    dt : float
        Step, s.
    work : (5, 12) float
        Scratch space (see :func:`rk4_work`); no allocation happens in the step.
    """
    half = 0.5 * dt
    sixth = dt / 6.0
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xs = work[4]
    for i in range(x.shape[0]):
        xi = x[i]
        ui = u[i]
        pr = prm[i]
        da = d_acc_ned[i]
        dtau = d_tau_b[i]
        wi = wind_ned[i]
        derivative(xi, ui, pr, da, dtau, wi, k1)
        for j in range(12):
            xs[j] = xi[j] + half * k1[j]
        derivative(xs, ui, pr, da, dtau, wi, k2)
        for j in range(12):
            xs[j] = xi[j] + half * k2[j]
        derivative(xs, ui, pr, da, dtau, wi, k3)
        for j in range(12):
            xs[j] = xi[j] + dt * k3[j]
        derivative(xs, ui, pr, da, dtau, wi, k4)
        for j in range(12):
            xi[j] = xi[j] + sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


def rk4_work() -> np.ndarray:
    """Scratch array for :func:`rk4_step_fleet`, ``(5, 12)`` float64 (independent of N)."""
    return np.zeros((5, N_STATES))


# -- independent reference ------------------------------------------------------------------------
def derivative_reference(
    x: np.ndarray,
    u: np.ndarray,
    prm: np.ndarray,
    d_acc_ned: np.ndarray | None = None,
    d_tau_b: np.ndarray | None = None,
    wind_ned: np.ndarray | None = None,
) -> np.ndarray:
    """Readable NumPy version of :func:`derivative`, written separately from the kernels.

    It builds the matrices of theory 1.3 / 1.4 with ``np.array`` and uses ``np.cross``; slow,
    used by the tests only.

    Parameters
    ----------
    x : (12,) float
        State ``[p_ned m, v_ned m/s, euler rad, omega_b rad/s]``.
    u : (4,) float
        Inputs ``[T_M N, T_T N, a rad, b rad]``.
    prm : (N_PARAMS,) float
        Airframe vector.
    d_acc_ned, d_tau_b, wind_ned : (3,) float, optional
        Disturbance acceleration (m/s^2, NED), torque (N m, body), wind (m/s, NED); zero if None.

    Returns
    -------
    (12,) float
        dx/dt.
    """
    x = np.asarray(x, dtype=float)
    zero = np.zeros(3)
    d_acc = zero if d_acc_ned is None else np.asarray(d_acc_ned, dtype=float)
    d_tau = zero if d_tau_b is None else np.asarray(d_tau_b, dtype=float)
    wind = zero if wind_ned is None else np.asarray(wind_ned, dtype=float)
    T_M, T_T, a, b = (float(v) for v in u)
    v = x[3:6]
    phi, theta, psi = x[6:9]
    omega = x[9:12]
    m, g, k = prm[P_MASS], prm[P_G], prm[P_DRAG]
    J = np.diag([prm[P_JX], prm[P_JY], prm[P_JZ]])
    R, W = _rotations_reference(phi, theta, psi)
    f_b, tau_b = _force_torque_reference(T_M, T_T, a, b, prm)
    v_rel = v - wind
    e3 = np.array([0.0, 0.0, 1.0])
    v_dot = (R @ f_b + m * g * e3 - k * v_rel * np.linalg.norm(v_rel) + m * d_acc) / m
    theta_dot = W @ omega
    omega_dot = np.linalg.solve(J, -np.cross(omega, J @ omega) + tau_b + d_tau)
    return np.concatenate([v, v_dot, theta_dot, omega_dot])


def _rotations_reference(phi: float, theta: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
    """``R`` (body FRD -> NED, theory 1.3) and ``W`` (body rates -> Euler rates, theory 1.4), both (3, 3)."""

    def Rx(t: float) -> np.ndarray:
        return np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])

    def Ry(t: float) -> np.ndarray:
        return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])

    def Rz(t: float) -> np.ndarray:
        return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])

    R = Rz(psi) @ Ry(theta) @ Rx(phi)
    W = np.array(
        [
            [1.0, np.sin(phi) * np.tan(theta), np.cos(phi) * np.tan(theta)],
            [0.0, np.cos(phi), -np.sin(phi)],
            [0.0, np.sin(phi) / np.cos(theta), np.cos(phi) / np.cos(theta)],
        ]
    )
    return R, W


def _force_torque_reference(T_M: float, T_T: float, a: float, b: float,
                            prm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotor force f^b (N) and torque tau^b (N m), body FRD, theory 2.2 / 2.3, each (3,)."""
    # force, theory 2.2
    X_M = -T_M * np.sin(a)
    Y_M = T_M * np.sin(b)
    Z_M = -T_M * np.cos(a) * np.cos(b)
    Y_T = -T_T
    f_b = np.array([X_M, Y_M + Y_T, Z_M])
    # torque, theory 2.3
    Q_M = prm[P_CQM] * np.abs(T_M) ** 1.5 * np.sign(T_M) + prm[P_DQM]
    Q_T = prm[P_CQT] * np.abs(T_T) ** 1.5 * np.sign(T_T) + prm[P_DQT]
    h_M, l_M, y_M, h_T, l_T, k_b = prm[P_HM], prm[P_LM], prm[P_YM], prm[P_HT], prm[P_LT], prm[P_KBETA]
    tau_b = np.array(
        [
            h_M * Y_M + y_M * Z_M + k_b * b - Q_M * np.sin(a) - h_T * T_T,
            -h_M * X_M - l_M * Z_M + k_b * a + Q_M * np.sin(b) + Q_T,
            l_M * Y_M - y_M * X_M - Q_M * np.cos(a) * np.cos(b) + l_T * T_T,
        ]
    )
    return f_b, tau_b
