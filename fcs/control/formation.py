"""The distributed finite-time formation tracking law: the outer (position) loop (theory 4.3, 6).

Follower i sees only its in-neighbours j (weights a_ij) and, where a_i0 > 0, the leader:

.. code-block:: text

    e_p = sum_j a_ij [(p_i - d_i) - (p_j - d_j)] + a_i0 [(p_i - d_i) - p_0]
    e_v = sum_j a_ij [(v_i - dd_i) - (v_j - dd_j)] + a_i0 [(v_i - dd_i) - v_0]
    e_v' = c_i (u_i + g e3) + kappa_i + Delta_i,     c_i = sum_j a_ij + a_i0
    kappa_i = -c_i dd_i + sum_j a_ij dd_j            (moving slots: known, see slot_motion)
    u_i = -g e3 + (nu_i - Delta_hat_i - kappa_i) / c_i        (then saturated)

Delta_hat_i comes from an FMNNDO with ``x2 = e_v``, ``xi = [e_p; e_v]`` and
``f + G u = c_i (u_i + g e3) + kappa_i``. The specific force u_i becomes (T_M, phi_d, theta_d) by
:mod:`fcs.control.thrust`.
"""

from __future__ import annotations

import numpy as np

from fcs.control.buffers import buffer
from fcs.control.fmnndo import Fmnndo, fmnndo_correct, fmnndo_predict
from fcs.control.nftsm import nftsm_reaching
from fcs.control.thrust import saturate_specific_force, thrust_attitude
from heliform.controller import ControllerConfig
from heliform.jit import kernel

__all__ = ["FormationLaw", "formation_errors", "formation_step"]

# Work vector layout: e_p | e_v (contiguous: the NN input) | s | nu | u | D_hat | f+Gu | [T_M, phi_d, theta_d]
# | slot-motion term of e_v'
W_EP, W_EV, W_S, W_NU, W_U, W_DHAT, W_FGU, W_CMD, W_SLOT, N_WORK = 0, 3, 6, 9, 12, 15, 18, 21, 24, 27
# Outer parameter vector: g, m_hat, saturation (4), use_observer.
O_G, O_MHAT, O_XY, O_ZMIN, O_ZMAX, O_TILT, O_USE_OBS, N_OUTER = range(8)


@kernel
def formation_errors(x_i, i, delta, delta_dot, nb, nb_idx, nb_w, a_i0: float, leader, work) -> None:
    """Distributed formation errors e_p, e_v into ``work[0:6]``.

    Parameters
    ----------
    x_i : (>= 6,) float
        Own [p_i (m, NED), v_i (m/s, NED), ...].
    i : int
        Own index into the slot arrays.
    delta, delta_dot : (n, 3) float
        Every follower's slot (m) and its rate (m/s), NED, relative to the leader.
    nb : (k, >= 6) float
        Each in-neighbour's [p_j, v_j, ...].
    nb_idx : (k,) int
        Each in-neighbour's index into the slot arrays.
    nb_w : (k,) float
        Edge weights a_ij.
    a_i0 : float
        Leader weight.
    leader : (>= 6,) float
        [p_0, v_0, ...] of the leader.
    work : (N_WORK,) float
        Receives e_p in [0:3] and e_v in [3:6].
    """
    for k in range(3):
        ep = 0.0
        ev = 0.0
        pi = x_i[k] - delta[i, k]
        vi = x_i[3 + k] - delta_dot[i, k]
        for j in range(nb.shape[0]):
            w = nb_w[j]
            ep += w * (pi - (nb[j, k] - delta[nb_idx[j], k]))
            ev += w * (vi - (nb[j, 3 + k] - delta_dot[nb_idx[j], k]))
        ep += a_i0 * (pi - leader[k])
        ev += a_i0 * (vi - leader[3 + k])
        work[W_EP + k] = ep
        work[W_EV + k] = ev


@kernel
def slot_motion(i, delta_ddot, nb_idx, nb_w, c_i: float, out) -> None:
    """The part of e_v' that moving slots contribute: ``-c_i dd_i + sum_j a_ij dd_j`` (theory 4.4).

    It is known exactly, so the law cancels it instead of leaving it to the observer.

    Parameters
    ----------
    i : int
        Own index.
    delta_ddot : (n, 3) float
        Slot accelerations, m/s^2, NED.
    nb_idx, nb_w : (k,) int, (k,) float
        In-neighbours' indices and edge weights.
    c_i : float
        ``sum_j a_ij + a_i0``.
    out : (3,) float
        Receives the term, m/s^2.
    """
    for k in range(3):
        acc = -c_i * delta_ddot[i, k]
        for j in range(nb_idx.shape[0]):
            acc += nb_w[j] * delta_ddot[nb_idx[j], k]
        out[k] = acc


@kernel
def formation_step(
    x_i, i, delta, delta_dot, delta_ddot, nb, nb_idx, nb_w, a_i0, c_i, leader, psi_d,
    obs_state, obs_W, obs_h, centres, inv_two_b2, obs_gains,
    nftsm_gains, prm, dt, work,
) -> None:
    """One sample of the outer loop: errors, observer correct, NFTSM, force, observer predict.

    Parameters
    ----------
    x_i, i, delta, delta_dot, nb, nb_idx, nb_w, a_i0, leader
        As in :func:`formation_errors`.
    delta_ddot : (n, 3) float
        Slot accelerations, m/s^2 (:func:`slot_motion`).
    c_i : float
        ``sum_j a_ij + a_i0`` (> 0 on a valid graph).
    psi_d : float
        Commanded yaw, rad.
    obs_state, obs_W, obs_h, centres, inv_two_b2, obs_gains
        The outer FMNNDO (see :class:`fcs.control.fmnndo.Fmnndo`).
    nftsm_gains : (7,) float
        Packed outer NFTSM gains.
    prm : (N_OUTER,) float
        g, nominal mass, saturation limits, observer switch.
    dt : float
        Outer sample period, s.
    work : (N_WORK,) float
        Receives every intermediate; ``work[W_CMD:W_CMD+3]`` = [T_M (N), phi_d, theta_d (rad)].
    """
    formation_errors(x_i, i, delta, delta_dot, nb, nb_idx, nb_w, a_i0, leader, work)
    ep = work[W_EP:W_EP + 3]
    ev = work[W_EV:W_EV + 3]
    d_hat = work[W_DHAT:W_DHAT + 3]
    use_observer = prm[O_USE_OBS] != 0.0
    if use_observer:
        fmnndo_correct(obs_state, obs_W, obs_h, ev, work[W_EP:W_EV + 3], centres, inv_two_b2, obs_gains, dt, d_hat)
    else:
        for k in range(3):
            d_hat[k] = 0.0
    s = work[W_S:W_S + 3]
    nu = work[W_NU:W_NU + 3]
    nftsm_reaching(ep, ev, nftsm_gains, s, nu)
    g = prm[O_G]
    known = work[W_SLOT:W_SLOT + 3]
    slot_motion(i, delta_ddot, nb_idx, nb_w, c_i, known)
    u = work[W_U:W_U + 3]
    for k in range(3):
        u[k] = (nu[k] - d_hat[k] - known[k]) / c_i
    u[2] -= g
    saturate_specific_force(u, g, prm[O_XY], prm[O_ZMIN], prm[O_ZMAX])
    fgu = work[W_FGU:W_FGU + 3]
    for k in range(3):
        fgu[k] = c_i * u[k] + known[k]
    fgu[2] += c_i * g
    if use_observer:
        fmnndo_predict(obs_state, fgu, d_hat, obs_gains, dt)
    thrust_attitude(u, psi_d, prm[O_MHAT], prm[O_TILT], work[W_CMD:W_CMD + 3])


class FormationLaw:
    """Outer loop of one follower: distributed NFTSM with its FMNNDO.

    Parameters
    ----------
    config : ControllerConfig
        Gains, saturations and rates (the outer period is the observer's dt).
    m_hat : float
        Nominal mass, kg.
    g : float
        Gravity, m/s^2.
    work, obs_state, obs_W : ndarray, optional
        Caller-owned buffers (:mod:`fcs.control.buffers`).
    """

    def __init__(
        self, config: ControllerConfig, m_hat: float, g: float,
        work: np.ndarray | None = None, obs_state: np.ndarray | None = None, obs_W: np.ndarray | None = None,
    ) -> None:
        self.dt = 1.0 / config.rates.outer_hz
        self.observer = Fmnndo(config.outer_observer, config.outer_rbf, self.dt, obs_state, obs_W)
        self.nftsm = config.outer_nftsm.vector()
        sat = config.saturation
        self.prm = np.zeros(N_OUTER)
        self.prm[O_G], self.prm[O_MHAT] = g, m_hat
        self.prm[O_XY], self.prm[O_ZMIN], self.prm[O_ZMAX] = sat.xy_max_g, sat.z_min_g, sat.z_max_g
        self.prm[O_TILT] = sat.tilt_max_rad
        self.prm[O_USE_OBS] = 1.0 if config.use_observer else 0.0
        self.work = buffer(work, (N_WORK,))

    def step(
        self, x_i, i: int, delta, delta_dot, delta_ddot, nb, nb_idx, nb_w, a_i0: float, leader, psi_d: float = 0.0,
        c_i: float | None = None,
    ):
        """Run one outer sample; return [T_M (N), phi_d (rad), theta_d (rad)] (internal buffer).

        Parameters
        ----------
        x_i : (>= 6,) float
            Own state; [0:3] p_i (m), [3:6] v_i (m/s), NED.
        i : int
            Own index into the slots.
        delta, delta_dot, delta_ddot : (n, 3) float
            All slots and their first and second derivatives, NED.
        nb : (k, >= 6) float
            In-neighbours' [p_j, v_j, ...].
        nb_idx : (k,) int
            In-neighbours' indices into the slots.
        nb_w : (k,) float
            Edge weights a_ij.
        a_i0 : float
            Leader weight.
        leader : (>= 6,) float
            [p_0, v_0, ...], NED.
        psi_d : float
            Commanded yaw, rad.
        c_i : float, optional
            ``sum_j a_ij + a_i0`` (theory 4.4). Computed from ``nb_w`` and ``a_i0`` when not
            given; a caller whose graph is fixed between samples passes it (a numpy sum of a
            small array costs more than the rest of this method's Python).
        """
        if c_i is None:
            c_i = float(nb_w.sum()) + a_i0
        if c_i <= 0.0:
            raise ValueError("follower has neither neighbours nor the leader: c_i = 0")
        o = self.observer
        formation_step(
            x_i, i, delta, delta_dot, delta_ddot, nb, nb_idx, nb_w, a_i0, c_i, leader, psi_d,
            o.state, o.W, o.h, o.centres, o.inv_two_b2, o.gains_vec,
            self.nftsm, self.prm, self.dt, self.work,
        )
        return self.work[W_CMD:W_CMD + 3]

    @property
    def u(self) -> np.ndarray:
        """Commanded specific force of the last sample, (3,) m/s^2 NED."""
        return self.work[W_U:W_U + 3]

    @property
    def d_hat(self) -> np.ndarray:
        """Estimate of the distributed lumped disturbance Delta_i, (3,) m/s^2."""
        return self.work[W_DHAT:W_DHAT + 3]

    @property
    def f_plus_Gu(self) -> np.ndarray:
        """``c_i (u_i + g e3)``: the known part of e_v' at the last sample."""
        return self.work[W_FGU:W_FGU + 3]

    @property
    def errors(self) -> np.ndarray:
        """[e_p, e_v] of the last sample, (6,)."""
        return self.work[W_EP:W_EV + 3]

    @property
    def s(self) -> np.ndarray:
        """Sliding variable of the last sample, (3,)."""
        return self.work[W_S:W_S + 3]
