"""The cascaded PID baseline of the kind PX4 and ArduPilot fly (theory 13.2).

Outer (position -> acceleration), on the same distributed errors and the same neighbour
information as the NFTSM law, plus the neighbours' commanded accelerations and the
leader's acceleration as feed-forward:

.. code-block:: text

    u = -g e3 + [ -(Kp e_p + Ki int(e_p) + Kd e_v) + sum_j a_ij a_hat_j + a_i0 p0'' - kappa_i ] / c_i

(kappa_i: the known slot-motion term, as in the NFTSM law) with ``Kp, Ki, Kd = 27, 27, 9``
(triple pole at 3 rad/s), the integral term clamped to
3 m/s^2 and frozen on a saturated axis. Inner (attitude -> rate -> torque): Euler-angle P
(12, 12, 7.2 1/s) with the filtered command rate as feed-forward, body-rate PI (Kp 60, 60,
36; Ki = 2.5 Kp) frozen while the allocation saturates, ``tau = J_hat alpha + omega x J_hat
omega``, then the same allocation as the NFTSM loop.

Tuning (fair to the baseline): the outer poles are the fastest that keep the inputs off
their limits in the paper scenario (4 rad/s saturates, theory 13.2); the inner loop is
~4x faster than the outer, as the multiple-time-scale argument asks of the NFTSM loops.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.allocation import allocate
from fcs.control.attitude import attitude_dynamics
from fcs.control.buffers import buffer
from fcs.control.formation import formation_errors, slot_motion
from fcs.control.levant import wrap_pi
from fcs.control.thrust import saturate_specific_force, thrust_attitude
from heliform.airframe import P_A_MAX, P_B_MAX, P_JX, P_JY, P_JZ, P_TT_MAX, P_TT_MIN, Airframe
from heliform.controller import ControllerConfig
from heliform.jit import kernel

__all__ = ["PidAttitude", "PidFormation"]

# Outer work layout: e_p | e_v | integral | u | cmd | slot-motion term
Q_EP, Q_EV, Q_INT, Q_U, Q_CMD, Q_SLOT, N_QWORK = 0, 3, 6, 9, 12, 15, 18
# Outer parameters: kp, ki, kd, int_limit, g, m_hat, xy, zmin, zmax, tilt
Q_KP, Q_KI, Q_KD, Q_ILIM, Q_G, Q_MHAT, Q_XY, Q_ZMIN, Q_ZMAX, Q_TILT, N_QPRM = range(11)


@kernel
def pid_formation_step(
    x_i, i, delta, delta_dot, delta_ddot, nb, nb_idx, nb_w, a_i0, c_i, leader, psi_d, prm, dt, work
) -> None:
    """One outer PID sample. Arrays as in :func:`fcs.control.formation.formation_step`, with
    ``nb[:, 6:9]`` the neighbours' last commanded accelerations and ``leader[6:9]`` p0''."""
    formation_errors(x_i, i, delta, delta_dot, nb, nb_idx, nb_w, a_i0, leader, work)
    g = prm[Q_G]
    known = work[Q_SLOT:Q_SLOT + 3]
    slot_motion(i, delta_ddot, nb_idx, nb_w, c_i, known)
    u = work[Q_U:Q_U + 3]
    for k in range(3):
        ff = a_i0 * leader[6 + k] - known[k]
        for j in range(nb.shape[0]):
            ff += nb_w[j] * nb[j, 6 + k]
        integral = work[Q_INT + k]
        u[k] = (-(prm[Q_KP] * work[Q_EP + k] + prm[Q_KI] * integral + prm[Q_KD] * work[Q_EV + k]) + ff) / c_i
    u[2] -= g
    raw0, raw1, raw2 = u[0], u[1], u[2]
    saturate_specific_force(u, g, prm[Q_XY], prm[Q_ZMIN], prm[Q_ZMAX])
    raw = (raw0, raw1, raw2)
    limit = prm[Q_ILIM] / max(prm[Q_KI], 1e-12)
    for k in range(3):
        if raw[k] == u[k]:  # integrate only on an axis that is not saturated
            value = work[Q_INT + k] + dt * work[Q_EP + k]
            work[Q_INT + k] = min(limit, max(-limit, value))
    thrust_attitude(u, psi_d, prm[Q_MHAT], prm[Q_TILT], work[Q_CMD:Q_CMD + 3])


class PidFormation:
    """Outer PID loop of one follower (same contract as :class:`fcs.control.formation.FormationLaw`,
    plus the neighbours' and leader's accelerations)."""

    def __init__(self, config: ControllerConfig, m_hat: float, g: float, work: np.ndarray | None = None) -> None:
        self.dt = 1.0 / config.rates.outer_hz
        p, s = config.pid, config.saturation
        self.prm = np.array([
            p.kp, p.ki, p.kd, p.integrator_limit_mps2, g, m_hat, s.xy_max_g, s.z_min_g, s.z_max_g, s.tilt_max_rad,
        ])
        self.work = buffer(work, (N_QWORK,))

    def step(
        self, x_i, i: int, delta, delta_dot, delta_ddot, nb, nb_idx, nb_w, a_i0: float, leader, psi_d: float = 0.0,
        c_i: float | None = None,
    ):
        """One sample; returns [T_M, phi_d, theta_d] (internal buffer). ``nb`` (k, 9) and ``leader``
        (>= 9,) carry the accelerations in columns 6:9. ``c_i``: as for
        :meth:`fcs.control.formation.FormationLaw.step`."""
        if c_i is None:
            c_i = float(nb_w.sum()) + a_i0
        if c_i <= 0.0:
            raise ValueError("follower has neither neighbours nor the leader: c_i = 0")
        pid_formation_step(
            x_i, i, delta, delta_dot, delta_ddot, nb, nb_idx, nb_w, a_i0, c_i, leader, psi_d, self.prm, self.dt,
            self.work,
        )
        return self.work[Q_CMD:Q_CMD + 3]

    @property
    def u(self) -> np.ndarray:
        return self.work[Q_U:Q_U + 3]

    @property
    def errors(self) -> np.ndarray:
        return self.work[Q_EP:Q_EV + 3]


# Inner work: omega_d | rate integral | alpha | tau | tau_r | theta_dot | f_theta | [a, b, T_T]
R_WD, R_INT, R_ALPHA, R_TAU, R_TAUR, R_TD, R_F, R_UA, N_RWORK = 0, 3, 6, 9, 12, 15, 18, 21, 24


@kernel
def pid_attitude_step(euler, omega, ref, T_M, T_T_prev, prm, katt, krate, ki_ratio, dt, W, W_dot, A, B, work) -> None:
    """One inner PID sample; ``work[R_UA:R_UA+3]`` receives [a, b, T_T]."""
    attitude_dynamics(euler, omega, prm, work[R_TD:R_TD + 3], work[R_F:R_F + 3], W, W_dot)
    # Euler-angle P with rate feed-forward -> Euler-rate command -> body-rate command (W^-1).
    ed0 = ref[0, 1] + katt[0] * wrap_pi(ref[0, 0] - euler[0])
    ed1 = ref[1, 1] + katt[1] * wrap_pi(ref[1, 0] - euler[1])
    ed2 = ref[2, 1] + katt[2] * wrap_pi(ref[2, 0] - euler[2])
    sp, cp = math.sin(euler[0]), math.cos(euler[0])
    st, ct = math.sin(euler[1]), math.cos(euler[1])
    work[R_WD + 0] = ed0 - st * ed2
    work[R_WD + 1] = cp * ed1 + sp * ct * ed2
    work[R_WD + 2] = -sp * ed1 + cp * ct * ed2
    J0, J1, J2 = prm[P_JX], prm[P_JY], prm[P_JZ]
    for k in range(3):
        err = work[R_WD + k] - omega[k]
        work[R_ALPHA + k] = krate[k] * (err + ki_ratio * work[R_INT + k])
    p, q, r = omega[0], omega[1], omega[2]
    tau = work[R_TAU:R_TAU + 3]
    tau[0] = J0 * work[R_ALPHA + 0] + (q * J2 * r - r * J1 * q)
    tau[1] = J1 * work[R_ALPHA + 1] + (r * J0 * p - p * J2 * r)
    tau[2] = J2 * work[R_ALPHA + 2] + (p * J1 * q - q * J0 * p)
    ua = work[R_UA:R_UA + 3]
    allocate(tau, T_M, T_T_prev, prm, A, B, ua, work[R_TAUR:R_TAUR + 3])
    saturated = (
        abs(ua[0]) >= prm[P_A_MAX] or abs(ua[1]) >= prm[P_B_MAX] or ua[2] >= prm[P_TT_MAX] or ua[2] <= prm[P_TT_MIN]
    )
    if not saturated:
        for k in range(3):
            work[R_INT + k] += dt * (work[R_WD + k] - omega[k])


class PidAttitude:
    """Inner PID loop (same contract as :class:`fcs.control.attitude.AttitudeController`)."""

    def __init__(self, config: ControllerConfig, nominal: Airframe, work: np.ndarray | None = None) -> None:
        self.dt = 1.0 / config.rates.inner_hz
        self.prm = nominal.vector()
        self.katt = np.array(config.pid.attitude_p, dtype=float)
        self.krate = np.array(config.pid.rate_p, dtype=float)
        self.ki_ratio = float(config.pid.rate_i_over_p)
        self.W = np.zeros((3, 3))
        self.W_dot = np.zeros((3, 3))
        self.A = np.zeros((3, 3))
        self.B = np.zeros(3)
        self.work = buffer(work, (N_RWORK,))

    def step(self, euler, omega, ref, T_M: float, T_T_prev: float) -> np.ndarray:
        pid_attitude_step(
            euler, omega, ref, T_M, T_T_prev, self.prm, self.katt, self.krate, self.ki_ratio, self.dt,
            self.W, self.W_dot, self.A, self.B, self.work,
        )
        return self.work[R_UA:R_UA + 3]
