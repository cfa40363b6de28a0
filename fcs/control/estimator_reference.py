"""The estimator's numpy reference path: what :class:`fcs.control.estimator.Estimator` runs when its kernels are
not compiled (``Estimator.compiled`` False).

The compiled path runs the same updates on arrays (:mod:`fcs.control.eskf_fusion`, on the book and history
of :mod:`fcs.control.eskf_book`); this path keeps its history in a deque of :class:`_Step` and its
innovations in a dict of :class:`Innovation`, with numpy's matrix products for the arithmetic, and is the
reference the compiled path is tested against (``tests/unit/test_estimator.py``: the same estimates to
1e-9). :class:`ReferencePath` holds its methods; :class:`~fcs.control.estimator.Estimator` the state
they act on. Pure math: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fcs.control import eskf_imu
from fcs.control import imu_rate as ir
from fcs.control.eskf_math import (
    N_ERR,
    correct_reference,
    mag_measurement_reference,
    process_noise,
    quat_matrix,
    transition_matrix,
)

__all__ = ["Innovation", "ReferencePath"]

_V = slice(3, 6)
_I3 = np.eye(3)


@dataclass
class Innovation:
    """The last innovation of one measurement group (for ESTIMATOR_STATUS).

    Attributes
    ----------
    t_s : float
        Time of validity of the measurement, s (nan before the first).
    value, variance, test_ratio : (m,) ndarray
        Innovation (measurement minus prediction), its variance, and EKF2's test ratio.
    accepted : bool
        Whether the group passed the gate and was fused.
    """

    t_s: float = math.nan
    value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    variance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    test_ratio: np.ndarray = field(default_factory=lambda: np.zeros(0))
    accepted: bool = False


@dataclass(slots=True)
class _Step:
    """One IMU step of the history: its sample, the state after it, and the updates fused after it."""

    t_s: float
    dt_s: float
    accel: np.ndarray
    gyro: np.ndarray
    nominal: np.ndarray
    P: np.ndarray
    events: list = field(default_factory=list)
    q_diag: np.ndarray | None = None  # its process noise when not the span's own (a clipped span)


class ReferencePath:
    """The reference path's methods of :class:`fcs.control.estimator.Estimator` (module docstring)."""

    def _propagate(self, dt: float, accel: np.ndarray, gyro: np.ndarray, q_diag: np.ndarray | None = None) -> None:
        """Nominal kinematics and covariance over ``dt`` (Sola eqs. 260 and 269-270; ``q_diag`` the process
        noise, by default ``_noise(dt)``); the reference path's (the compiled one: ``eskf_propagate``)."""
        c, x = self.config, self.nominal
        q_diag = self._noise(dt) if q_diag is None else q_diag
        F = transition_matrix(dt, quat_matrix(x[6:10]), accel - x[13:16], gyro - x[10:13])
        eskf_imu.integrate_nominal(x, dt, accel, gyro, c.gravity)
        P = F @ self.P @ F.T
        P[np.diag_indices(N_ERR)] += q_diag
        self.P = 0.5 * (P + P.T)

    def _noise(self, dt: float) -> np.ndarray:
        """The process noise over ``dt`` (``process_noise``), recomputed only when ``dt`` changes."""
        # the span is the filter period but at a step an update forces early and a coast; differences of
        # sample times differ from it in their last bits, which must not cost a recomputation each (1e-9 s)
        if not abs(dt - self._row[ir.R_Q_DT]) <= 1e-9:
            c = self.config
            self._row[ir.R_Q_DT] = dt
            self._q_diag[:] = process_noise(dt, c.accel_noise_density, c.gyro_noise_density, c.gyro_bias_walk,
                                         c.accel_bias_walk, c.mag_bias_walk)
        return self._q_diag

    def _update(self, key: str, t_s: float, H: np.ndarray, residual: np.ndarray, noise_var: np.ndarray,
                gate: float) -> bool:
        """Gate, fuse, inject and reset (Sola 6.1-6.3); Joseph form for the covariance (the reference path's)."""
        P = self.P
        PHt = P @ H.T
        S = H @ PHt + np.diag(noise_var)
        variance = np.diag(S).copy()
        ratio = residual * residual / (gate * gate * variance)
        accepted = bool(np.all(ratio <= 1.0))
        self._innovation(key, t_s, residual, variance, ratio, accepted)
        if accepted:
            self.P = correct_reference(self.nominal, P, H, residual, noise_var, PHt, S)
        return accepted

    def _innovation(self, key: str, t_s: float, residual: np.ndarray, variance: np.ndarray, ratio: np.ndarray,
                    accepted: bool) -> None:
        if not self._replaying:  # the callers' residuals are their own arrays
            self._innovations[key] = Innovation(t_s, residual, variance, ratio, accepted)
            self._updates += 1

    def _fuse_gnss_now(self, t_s: float, p: np.ndarray, v: np.ndarray, eph: float, epv: float, sacc: float) -> None:
        c = self.config
        ph = max(eph, c.gnss_pos_sigma_min)
        pv = max(epv, c.gnss_pos_sigma_min)
        sv = max(sacc, c.gnss_vel_sigma_min)
        rows = 3 if c.height_source == "gnss" else 2
        H = np.zeros((rows, N_ERR))
        H[:, 0:rows] = np.eye(rows)
        noise = np.array([ph * ph, ph * ph, pv * pv][:rows])
        fused = self._update("gnss_pos", t_s, H, p[:rows] - self.nominal[0:rows], noise, c.gnss_pos_gate)
        fused = self._reset_if_timed_out("gnss_pos", fused, t_s, slice(0, rows), p[:rows], noise) or fused
        H = np.zeros((3, N_ERR))
        H[:, _V] = _I3
        noise = np.full(3, sv * sv)
        fused_v = self._update("gnss_vel", t_s, H, v - self.nominal[3:6], noise, c.gnss_vel_gate)
        fused_v = self._reset_if_timed_out("gnss_vel", fused_v, t_s, _V, v, noise) or fused_v
        if fused or fused_v:
            self._last_gnss_s = max(self._last_gnss_s, t_s)

    def _reset_if_timed_out(self, key: str, accepted: bool, t_s: float, rows: slice, value: np.ndarray,
                            variance: np.ndarray) -> bool:
        """When group ``key`` has fused nothing for ``gnss_reset_s``: its states and covariance to the
        measurement's, uncorrelated (EKF2's reset of a timed-out aiding source); True if it did."""
        last = self._accepted_s.get(key)
        if accepted or last is None:
            self._accepted_s[key] = t_s if last is None else max(last, t_s)
            return False
        if t_s - last < self.config.gnss_reset_s:
            return False
        self.nominal[rows] = value
        self.P[rows, :], self.P[:, rows] = 0.0, 0.0
        self.P[rows, rows] = np.diag(variance)
        self._accepted_s[key] = t_s
        if not self._replaying:
            self._resets[key] = self._resets.get(key, 0) + 1
        return True

    def _fuse_baro_now(self, t_s: float, altitude_m: float) -> None:
        c = self.config
        if c.height_source == "gnss":
            if t_s - self._last_gnss_s < c.baro_fallback_s:
                # learn the baro's offset from the GNSS height (its drift), as EKF2 does for a
                # secondary height source; a first-order filter of time constant baro_offset_tau_s
                offset = altitude_m + self.nominal[2]
                if self._baro_offset_s is None:
                    self._baro_offset = offset
                else:
                    gain = min(1.0, (t_s - self._baro_offset_s) / c.baro_offset_tau_s)
                    self._baro_offset += gain * (offset - self._baro_offset)
                self._baro_offset_s = t_s
                return
            altitude_m -= self._baro_offset
        H = np.zeros((1, N_ERR))
        H[0, 2] = -1.0
        residual = np.array([altitude_m + self.nominal[2]])
        self._update("baro", t_s, H, residual, np.array([c.baro_sigma ** 2]), c.baro_gate)

    def _fuse_mag_now(self, t_s: float, mag: np.ndarray) -> None:
        """The field vector: ``y = m - (R^T m_n + b_m)``, ``H = [0, 0, [R^T m_n]x, 0, 0, I]`` (EKF2's 3-D fusion).

        To first order ``R_true^T = (I - [dtheta]x) R^T``, so the predicted field moves by
        ``[R^T m_n]x dtheta + db_m``: the tilt and heading errors and the hard iron are told apart as the
        attitude changes (a heading-only update cannot, and leaves the hard iron in the heading).
        """
        c = self.config
        H, residual = np.zeros((3, N_ERR)), np.empty(3)
        mag_measurement_reference(self.nominal, self._earth, mag, H, residual)
        self._update("mag", t_s, H, residual, self._mag_noise, c.mag_gate)

    def _fuse(self, event: tuple) -> None:
        kind, t_s, args = event
        if kind == "gnss":
            self._fuse_gnss_now(t_s, *args)
        elif kind == "baro":
            self._fuse_baro_now(t_s, *args)
        else:
            self._fuse_mag_now(t_s, *args)

    def _record(self, event: tuple) -> None:
        if self._history:
            self._history[-1].events.append(event)

    def _rewind_and_fuse(self, index: int, event: tuple) -> None:
        """Restore the state after step ``index``, fuse ``event`` there, re-propagate to now."""
        history = self._history
        step = history[index]
        self.nominal = step.nominal  # copied in
        self.P = step.P
        self._replaying = True
        try:
            for old in step.events:
                self._fuse(old)
            self._replaying = False
            self._fuse(event)
            self._replaying = True
            step.events.append(event)
            for k in range(index + 1, len(history)):
                later = history[k]
                self._propagate(later.dt_s, later.accel, later.gyro, later.q_diag)
                later.nominal = self.nominal.copy()
                later.P = self.P.copy()
                for old in later.events:
                    self._fuse(old)
        finally:
            self._replaying = False

    def _now(self, event: tuple) -> None:
        if self.aligned:
            self._filter_step()  # the filter to now, so the sample fuses on a current state and covariance
            self._fuse(event)
            self._record(event)
            self._x_out[:] = self.nominal
