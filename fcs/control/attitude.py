"""NFTSM attitude tracking with its own FMNNDO: the inner loop (theory 3.3, 8).

.. code-block:: text

    Theta'' = f_Theta(Theta, omega) + G(Theta) tau + D_Theta
    f_Theta = W_dot omega - W J_hat^-1 (omega x J_hat omega),   G = W J_hat^-1
    e = Theta - Theta_d_hat,   e_dot = W omega - Theta_d_hat'
    tau_c = G^-1 [Theta_d_hat'' - f_Theta - D_hat_Theta + nu_Theta]
    [a, b, T_T] = A(T_M)^-1 (tau_c - B(T_M)), saturated

The observer runs on ``x2 = Theta' = W omega`` with ``xi = [e; e_dot]``; it is told the
torque the *saturated* allocation realises in the nominal model, so saturation does not
wind its estimate up. Angle errors are wrapped to [-pi, pi).
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.allocation import allocate
from fcs.control.buffers import buffer
from fcs.control.fmnndo import Fmnndo, fmnndo_correct, fmnndo_predict
from fcs.control.levant import wrap_pi
from fcs.control.nftsm import nftsm_reaching
from heliform.airframe import P_JX, P_JY, P_JZ, Airframe
from heliform.controller import ControllerConfig
from heliform.jit import kernel
from heliform.kinematics import euler_rate_matrix, euler_rate_matrix_dot

__all__ = ["AttitudeController", "attitude_dynamics", "attitude_step"]

# Work layout: e | e_dot (contiguous: NN input) | s | nu | D_hat | f_Theta | tau_c | tau_realised | f+Gu | [a, b, T_T]
A_E, A_EDOT, A_S, A_NU, A_DHAT, A_F, A_TAU, A_TAUR, A_FGU, A_UA, N_WORK = 0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30


@kernel
def attitude_dynamics(euler, omega, prm, theta_dot, f_theta, W, W_dot) -> None:
    """Euler-angle kinematics and the drift term of the attitude equation.

    Parameters
    ----------
    euler : (3,) float
        [phi, theta, psi], rad.
    omega : (3,) float
        Body rates [p, q, r], rad/s, FRD.
    prm : (N_PARAMS,) float
        Nominal airframe vector (inertias).
    theta_dot : (3,) float
        Receives ``W omega``, rad/s.
    f_theta : (3,) float
        Receives ``W_dot omega - W J^-1 (omega x J omega)``, rad/s^2.
    W, W_dot : (3, 3) float
        Receive W(Theta) and its time derivative.
    """
    euler_rate_matrix(euler[0], euler[1], W)
    for r in range(3):
        theta_dot[r] = W[r, 0] * omega[0] + W[r, 1] * omega[1] + W[r, 2] * omega[2]
    euler_rate_matrix_dot(euler[0], euler[1], theta_dot[0], theta_dot[1], W_dot)
    Jx, Jy, Jz = prm[P_JX], prm[P_JY], prm[P_JZ]
    p, q, r_ = omega[0], omega[1], omega[2]
    # J^-1 (omega x J omega)
    g0 = (q * Jz * r_ - r_ * Jy * q) / Jx
    g1 = (r_ * Jx * p - p * Jz * r_) / Jy
    g2 = (p * Jy * q - q * Jx * p) / Jz
    for k in range(3):
        f_theta[k] = (
            W_dot[k, 0] * p + W_dot[k, 1] * q + W_dot[k, 2] * r_
            - (W[k, 0] * g0 + W[k, 1] * g1 + W[k, 2] * g2)
        )


@kernel
def attitude_step(
    euler, omega, ref, T_M, T_T_prev, prm,
    obs_state, obs_W, obs_h, centres, inv_two_b2, obs_gains, use_observer,
    nftsm_gains, dt, W, W_dot, A, B, work,
) -> None:
    """One sample of the inner loop.

    Parameters
    ----------
    euler, omega : (3,) float
        Attitude (rad) and body rates (rad/s).
    ref : (3, 3) float
        Filter output per axis: [Theta_d_hat, Theta_d_hat', Theta_d_hat''].
    T_M : float
        Main-rotor thrust commanded by the outer loop, N.
    T_T_prev : float
        Tail thrust of the previous sample, N.
    prm : (N_PARAMS,) float
        Nominal airframe vector.
    obs_state, obs_W, obs_h, centres, inv_two_b2, obs_gains
        The inner FMNNDO.
    use_observer : float
        1.0 to use the estimate, 0.0 for the no-observer baseline.
    nftsm_gains : (7,) float
        Packed inner NFTSM gains.
    dt : float
        Inner sample period, s.
    W, W_dot, A, B : (3, 3), (3, 3), (3, 3), (3,) float
        Work arrays.
    work : (N_WORK,) float
        Receives every intermediate; ``work[A_UA:A_UA+3]`` = [a (rad), b (rad), T_T (N)].
    """
    theta_dot = work[A_FGU:A_FGU + 3]  # borrowed until f+Gu is formed
    f_theta = work[A_F:A_F + 3]
    attitude_dynamics(euler, omega, prm, theta_dot, f_theta, W, W_dot)
    for k in range(3):
        work[A_E + k] = wrap_pi(euler[k] - ref[k, 0])
        work[A_EDOT + k] = theta_dot[k] - ref[k, 1]
    d_hat = work[A_DHAT:A_DHAT + 3]
    if use_observer != 0.0:
        xi = work[A_E:A_EDOT + 3]
        fmnndo_correct(obs_state, obs_W, obs_h, theta_dot, xi, centres, inv_two_b2, obs_gains, dt, d_hat)
    else:
        for k in range(3):
            d_hat[k] = 0.0
    nu = work[A_NU:A_NU + 3]
    nftsm_reaching(work[A_E:A_E + 3], work[A_EDOT:A_EDOT + 3], nftsm_gains, work[A_S:A_S + 3], nu)
    # tau_c = J W^-1 y,  y = Theta_d'' - f_Theta - D_hat + nu ;  W^-1 = [[1,0,-st],[0,cp,sp ct],[0,-sp,cp ct]]
    sp, cp = math.sin(euler[0]), math.cos(euler[0])
    st, ct = math.sin(euler[1]), math.cos(euler[1])
    y0 = ref[0, 2] - f_theta[0] - d_hat[0] + nu[0]
    y1 = ref[1, 2] - f_theta[1] - d_hat[1] + nu[1]
    y2 = ref[2, 2] - f_theta[2] - d_hat[2] + nu[2]
    tau = work[A_TAU:A_TAU + 3]
    tau[0] = prm[P_JX] * (y0 - st * y2)
    tau[1] = prm[P_JY] * (cp * y1 + sp * ct * y2)
    tau[2] = prm[P_JZ] * (-sp * y1 + cp * ct * y2)
    tau_r = work[A_TAUR:A_TAUR + 3]
    allocate(tau, T_M, T_T_prev, prm, A, B, work[A_UA:A_UA + 3], tau_r)
    # f + G tau_realised, G = W J^-1
    j0, j1, j2 = tau_r[0] / prm[P_JX], tau_r[1] / prm[P_JY], tau_r[2] / prm[P_JZ]
    fgu = work[A_FGU:A_FGU + 3]
    for k in range(3):
        fgu[k] = f_theta[k] + W[k, 0] * j0 + W[k, 1] * j1 + W[k, 2] * j2
    if use_observer != 0.0:
        fmnndo_predict(obs_state, fgu, d_hat, obs_gains, dt)


class AttitudeController:
    """Inner loop of one helicopter: NFTSM attitude tracking, FMNNDO, torque allocation.

    Parameters
    ----------
    config : ControllerConfig
        Gains and the inner rate.
    nominal : Airframe
        The controller's model of the helicopter.
    work, obs_state, obs_W : ndarray, optional
        Caller-owned buffers (:mod:`fcs.control.buffers`).
    """

    def __init__(
        self, config: ControllerConfig, nominal: Airframe,
        work: np.ndarray | None = None, obs_state: np.ndarray | None = None, obs_W: np.ndarray | None = None,
    ) -> None:
        self.dt = 1.0 / config.rates.inner_hz
        self.prm = nominal.vector()
        self.observer = Fmnndo(config.inner_observer, config.inner_rbf, self.dt, obs_state, obs_W)
        self.use_observer = 1.0 if config.use_observer else 0.0
        self.nftsm = config.inner_nftsm.vector()
        self.W = np.zeros((3, 3))
        self.W_dot = np.zeros((3, 3))
        self.A = np.zeros((3, 3))
        self.B = np.zeros(3)
        self.work = buffer(work, (N_WORK,))

    def step(self, euler, omega, ref, T_M: float, T_T_prev: float) -> np.ndarray:
        """Run one inner sample; return [a (rad), b (rad), T_T (N)] (internal buffer).

        Parameters
        ----------
        euler : (3,) float
            [phi, theta, psi], rad.
        omega : (3,) float
            Body rates, rad/s.
        ref : (3, 3) float
            Filtered command per axis: value, rate, acceleration.
        T_M : float
            Main-rotor thrust, N.
        T_T_prev : float
            Previous tail thrust, N.
        """
        o = self.observer
        attitude_step(
            euler, omega, ref, T_M, T_T_prev, self.prm,
            o.state, o.W, o.h, o.centres, o.inv_two_b2, o.gains_vec, self.use_observer,
            self.nftsm, self.dt, self.W, self.W_dot, self.A, self.B, self.work,
        )
        return self.work[A_UA:A_UA + 3]

    @property
    def d_hat(self) -> np.ndarray:
        """Estimate of D_Theta, (3,) rad/s^2."""
        return self.work[A_DHAT:A_DHAT + 3]

    @property
    def f_plus_Gu(self) -> np.ndarray:
        """``f_Theta + G tau_realised`` of the last sample, (3,) rad/s^2."""
        return self.work[A_FGU:A_FGU + 3]

    @property
    def error(self) -> np.ndarray:
        """Attitude error against the filtered command, (3,) rad."""
        return self.work[A_E:A_E + 3]
