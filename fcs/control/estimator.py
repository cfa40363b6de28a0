"""Onboard state estimator: an 18-state error-state Kalman filter (ESKF) on IMU, GNSS, baro and mag.

Reference: J. Sola, "Quaternion kinematics for the error-state Kalman filter", arXiv:1711.02508
(2017), sections 5 (ESKF with an IMU), 6 (fusing observations, injection, reset) and 7.2 (discrete
transition matrices). The nominal state is ``[p_ned(3), v_ned(3), q(4), b_g(3), b_a(3), b_m(3)]``
with the unit quaternion ``q = (w, x, y, z)`` rotating body FRD to NED (``heliform.kinematics``) and
``b_m`` the magnetometer's hard-iron offset (gauss, FRD; EKF2's body field states); the error state is
``[dp, dv, dtheta, db_g, db_a, db_m]`` (18) with the attitude error local (body):
``q_true = q (x) Exp(dtheta)``. Gravity acts along +z NED.

* :meth:`Estimator.predict` takes one IMU sample (inner rate; the mean of the samples at both ends
  of its span, a trapezoid) as PX4's EKF2 does: the output predictor integrates the nominal state
  over it (:meth:`Estimator.state` is current at every sample) and the sample is accumulated into a
  delta velocity and delta angle (EKF2's IMU down-sampler); every ``filter_period_s``
  (EKF2_PREDICT_US), and before any update, the filter predicts its nominal state and covariance over
  the accumulated span at once, keeps them in its history, and the output predictor restarts from it;
* :meth:`Estimator.fuse_gnss` fuses a position/velocity fix at its time of validity: the filter
  keeps the last ``buffer_s`` of filter steps with the state and covariance after each, rewinds to
  the step nearest the fix's time, fuses, and re-propagates (re-fusing the baro/mag samples of that span);
* :meth:`Estimator.fuse_baro` (altitude; with the GNSS as height reference only after
  ``baro_fallback_s`` without a fix, less the baro offset learnt meanwhile) and
  :meth:`Estimator.fuse_mag` (the field vector ``R^T m_ned + b_m``, EKF2's 3-D fusion) fuse at once;
* every update is gated per axis by EKF2's test ratio ``innovation^2 / (gate^2 * variance)``: a
  group with a ratio > 1 is rejected whole; a GNSS group rejected for ``gnss_reset_s`` is reset;
* :meth:`Estimator.align` initialises at rest: roll/pitch from the averaged accelerometer, yaw from
  the tilt-compensated magnetometer, biases zero, the covariance from the config.

Two paths run this (``Estimator.compiled``): with numba, every filter step, update and rewind is one
compiled call on arrays (:mod:`fcs.control.eskf_fusion`: the book of the updates' figures, state and
last innovations, and the history as a ring, :mod:`fcs.control.eskf_book`), so that a fleet's kernel
runs whole samples of every vehicle at once; without it, the numpy reference path
(:mod:`fcs.control.estimator_reference`) with a deque and numpy's products. They agree to round-off.

Why 18 states: hard iron read as white heading noise is a heading error the filter cannot remove
and hands to roll and pitch; as states with the 3-D field it is learnt (docs/theory.md section 19).
:meth:`Estimator.state` gives the controller's ``[p, v, euler, omega_b]`` (12), the rate bias-corrected.
Pure math: numpy and heliform only, no clocks; time is an argument.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from fcs.control import eskf_book as eb
from fcs.control import eskf_fusion as ef
from fcs.control import eskf_imu
from fcs.control import imu_rate as ir
from fcs.control.eskf_math import N_ERR, align_attitude, coast_covariance
from fcs.control.estimator_config import EstimatorConfig
from fcs.control.estimator_reference import Innovation, ReferencePath, _Step
from heliform import jit
from heliform.kinematics import euler_to_quaternion

__all__ = ["Estimator", "EstimatorConfig", "Innovation", "align_attitude"]

#: Test-ratio key: the innovation group and the rows of it whose largest ratio it is (Estimator.test_ratios).
_RATIO_ROWS = {"pos_horiz": ("gnss_pos", slice(0, 2)), "pos_vert": ("gnss_pos", slice(2, 3)),
               "vel": ("gnss_vel", slice(0, 3)), "hgt": ("baro", slice(0, 1)), "mag": ("mag", slice(0, 3))}
_ACC0 = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # accumulators at a filter step: nothing, no rotation


class Estimator(ReferencePath):
    """The ESKF of one vehicle.

    Parameters
    ----------
    config : EstimatorConfig
        Noise model and gates (:func:`fcs.control.sensing.estimator_config` derives one from a sensor profile).
    row : (R_SIZE,) ndarray, optional
        Where the IMU-rate state lives (``fcs.control.imu_rate``; a row of a fleet's array); its own when None.

    Attributes
    ----------
    aligned : bool
        Whether :meth:`align` or :meth:`reset` has initialised the filter.
    t_s : float
        Time of the estimate, s.
    nominal : (19,) ndarray
        ``[p(3), v(3), q(4), b_g(3), b_a(3), b_m(3)]``.
    P : (18, 18) ndarray
        Error-state covariance.
    innovations : dict of str to Innovation
        Last innovations of ``"gnss_pos"``, ``"gnss_vel"``, ``"baro"`` and ``"mag"``.
    resets : dict of str to int
        GNSS groups reset to a fix after ``gnss_reset_s`` without fusing (``_reset_if_timed_out``).
    compiled : bool
        Whether predict and update run the numba kernels of :mod:`fcs.control.eskf_math`
        (``heliform.jit.ENABLED``); False runs the numpy reference code. Both give the same
        estimates to round-off (``tests/unit/test_estimator.py``).
    """

    def __init__(self, config: EstimatorConfig | None = None, row: np.ndarray | None = None,
                 nominal: np.ndarray | None = None, P: np.ndarray | None = None, book: np.ndarray | None = None,
                 history: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        self.config = c = config if config is not None else EstimatorConfig()
        self._row = r = np.zeros(ir.R_SIZE) if row is None else row
        r[ir.R_GRAVITY], r[ir.R_FILTER_S], r[ir.R_GAP_S] = c.gravity, c.filter_period_s, c.imu_gap_s
        r[ir.R_CLIP_AT] = c.accel_clip_mps2 * (1.0 - 1e-6)  # a clipped float32 field reads just below it
        self.aligned, self.t_s = False, 0.0
        # the arrays the attributes are for good (assigning them copies in): a fleet's kernel holds rows of its own
        self._nominal = np.zeros(N_ERR + 1) if nominal is None else nominal
        self._P = np.zeros((N_ERR, N_ERR)) if P is None else P
        self.nominal = np.zeros(N_ERR + 1)
        self.nominal[6] = 1.0
        self.P = np.eye(N_ERR)
        self._innovations = {key: Innovation() for key in eb.GROUPS}
        self.compiled = jit.ENABLED
        # the compiled path's book and history (fcs.control.eskf_book); the reference path's are below
        self.book = np.zeros(eb.B_SIZE) if book is None else book
        self._hist, self._hist_P, self._hist_ev = history or eb.new_history(
            eb.history_capacity(c.buffer_s, c.filter_period_s))
        self._earth = np.array(self.config.earth_field, dtype=float)
        self._mag_noise = np.full(3, self.config.mag_sigma ** 2)
        self._q_diag = r[ir.R_Q_DIAG:ir.R_Q_DIAG + N_ERR]  # of the span r[R_Q_DT] (nan: none yet)
        r[ir.R_Q_DT] = math.nan
        # views of the row: the output predictor's nominal state (module docstring), the filter's next span
        # [s, delta velocity (3), dq (4)] (eskf_imu_sample), the last IMU sample [accel, gyro, 1.0] (0.0: none)
        self._x_out, self._acc = r[ir.R_X:ir.R_X + N_ERR + 1], r[ir.R_ACC:ir.R_ACC + 8]
        self._prev, self._gyro = r[ir.R_PREV:ir.R_PREV + 7], r[ir.R_GYRO:ir.R_GYRO + 3]
        self._x_out[:], self._acc[:], self._prev[:], self._gyro[:] = self.nominal, _ACC0, 0.0, 0.0
        self._updates = 0
        self._history: deque[_Step] = deque()
        self._last_gnss_s, self._replaying = -math.inf, False
        self._accepted_s: dict[str, float] = {}  # per GNSS group, when it last fused
        self._resets: dict[str, int] = {}
        self._baro_offset, self._baro_offset_s = 0.0, None
        eb.write_figures(self.book, c)

    @property
    def updates(self) -> int:
        """Updates gated (not replays): a change tells a reader of :attr:`innovations` there are new ones."""
        return int(self.book[eb.B_UPDATES]) if self.compiled else self._updates

    @property
    def innovations(self) -> dict[str, Innovation]:
        """The last innovation of each group, ``"gnss_pos"``, ``"gnss_vel"``, ``"baro"`` and ``"mag"``."""
        if not self.compiled:
            return self._innovations
        return {key: Innovation(*fields) for key, fields in eb.innovations(self.book).items()}

    @property
    def resets(self) -> dict[str, int]:
        """GNSS groups reset to a fix after ``gnss_reset_s`` without fusing, per group (only those reset)."""
        if not self.compiled:
            return self._resets
        counts = self.book[eb.B_RESETS:eb.B_RESETS + 2]
        return {key: int(n) for key, n in zip(("gnss_pos", "gnss_vel"), counts, strict=True) if n}

    @property
    def history_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled path's history ``(hist, hist_P, hist_ev)`` (``fcs.control.eskf_book``)."""
        return self._hist, self._hist_P, self._hist_ev

    def history(self) -> list[_Step]:
        """The filter steps kept for late fixes, oldest first (copies; ``events`` as ``(kind, t_s)``)."""
        if not self.compiled:
            return [_Step(s.t_s, s.dt_s, s.accel.copy(), s.gyro.copy(), s.nominal.copy(), s.P.copy(),
                          [(e[0], e[1]) for e in s.events], s.q_diag) for s in self._history]
        return [_Step(*fields) for fields in eb.history_steps(self.book, *self.history_arrays)]

    # -- initialisation --------------------------------------------------------------------------
    def reset(self, t_s: float, p_ned: np.ndarray, v_ned: np.ndarray, euler_rad: np.ndarray,
              sigmas: np.ndarray | None = None) -> None:
        """Initialise the nominal state (biases and hard iron zero) and a diagonal covariance.

        Parameters
        ----------
        t_s : float
            Time, s.
        p_ned, v_ned, euler_rad : (3,) float
            Position m, velocity m/s, Z-Y-X Euler angles rad.
        sigmas : (18,) float, optional
            1-sigma of the error state; the config's initial uncertainties when None.
        """
        c = self.config
        if sigmas is None:
            sigmas = np.array([c.init_pos_sigma] * 3 + [c.init_vel_sigma] * 3 + [c.init_tilt_sigma] * 2
                              + [c.init_yaw_sigma] + [c.init_gyro_bias_sigma] * 3 + [c.init_accel_bias_sigma] * 3
                              + [c.init_mag_bias_sigma] * 3)
        self.t_s = float(t_s)
        self.nominal = np.zeros(N_ERR + 1)
        self.nominal[0:3] = p_ned
        self.nominal[3:6] = v_ned
        self.nominal[6:10] = euler_to_quaternion(float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2]))
        self.P = np.diag(np.asarray(sigmas, dtype=float) ** 2)
        self._x_out[:] = self.nominal
        self._acc[:] = _ACC0
        self._history.clear()
        self._last_gnss_s = -math.inf
        self._baro_offset, self._baro_offset_s = 0.0, None
        self._accepted_s.clear()
        eb.reset_state(self.book)
        self.aligned, self._row[ir.R_ALIGNED] = True, 1.0

    @property
    def nominal(self) -> np.ndarray:
        """``(19,)`` ``[p(3), v(3), q(4), b_g(3), b_a(3), b_m(3)]`` (assigning copies into the array)."""
        return self._nominal

    @nominal.setter
    def nominal(self, value: np.ndarray) -> None:
        self._nominal[:] = value

    @property
    def P(self) -> np.ndarray:
        """``(18, 18)`` error-state covariance (assigning copies into the array)."""
        return self._P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        self._P[:] = value

    @property
    def t_s(self) -> float:
        """Time of the estimate, s (in the row: the IMU-rate kernel advances it)."""
        return float(self._row[ir.R_T])

    @t_s.setter
    def t_s(self, value: float) -> None:
        self._row[ir.R_T] = value

    def align(self, t_s: float, accel_mean_frd: np.ndarray, mag_mean_frd: np.ndarray | None,
              p_ned: np.ndarray, v_ned: np.ndarray | None = None) -> None:
        """Initial alignment at rest: attitude from :func:`align_attitude`, then :meth:`reset`.

        Parameters
        ----------
        t_s : float
            Time, s.
        accel_mean_frd : (3,) float
            Specific force averaged over the alignment span (e.g. 1-2 s), m/s^2.
        mag_mean_frd : (3,) float or None
            Magnetic field averaged likewise (None: yaw 0 with the config's yaw uncertainty).
        p_ned : (3,) float
            Initial position (e.g. the first fix), m.
        v_ned : (3,) float, optional
            Initial velocity, m/s (zero).
        """
        euler = align_attitude(accel_mean_frd, mag_mean_frd, self.config.earth_field)
        self.reset(t_s, np.asarray(p_ned, dtype=float), np.zeros(3) if v_ned is None else v_ned, np.array(euler))

    # -- prediction ------------------------------------------------------------------------------
    def _coast(self, dt: float) -> None:
        """Across lost IMU samples (a cut line): position on the velocity, velocity and attitude held, their
        variances grown by the unknown motion, so that the next fixes and fields pass their gates. Measured:
        one trapezoid over a 3 s gap at rest, on samples carrying the rotor tone, put the estimate 4 m and
        1.3 deg off and locked the magnetometer out for 10 s."""
        self.nominal[0:3] += self.nominal[3:6] * dt
        self.P = coast_covariance(self.P, dt, self.config.gap_accel_sigma, self.config.gap_rate_sigma)

    def predict(self, t_s: float, accel_frd: np.ndarray, gyro_frd: np.ndarray) -> None:
        """Take one IMU sample taken at ``t_s``: the output predictor integrates it, the filter accumulates it
        and predicts when its span reaches ``filter_period_s`` (less half a sample; module docstring).

        Parameters
        ----------
        t_s : float
            Sample time, s.
        accel_frd : (3,) float
            Specific force, m/s^2, FRD.
        gyro_frd : (3,) float
            Angular rate, rad/s, FRD.
        """
        # contiguous float64: one signature of the compiled kernel, whatever the caller passes
        accel = np.ascontiguousarray(accel_frd, dtype=float)
        gyro = np.ascontiguousarray(gyro_frd, dtype=float)
        t_s = float(t_s)
        step = ir.imu_rate_step if self.compiled else ir.imu_rate_reference
        self.imu_taken(step(self._row, accel, gyro, t_s), t_s, accel, gyro)

    def imu_taken(self, code: int, t_s: float, accel: np.ndarray, gyro: np.ndarray) -> None:
        """What :func:`fcs.control.imu_rate.imu_rate_step` left of a sample ``(accel, gyro)`` at ``t_s`` (s): the
        filter step it made due, or the coast across a gap (then the estimate at the sample's time)."""
        if code == ir.IMU_FILTER:
            self._filter_step()
        elif code == ir.IMU_GAP:
            dt = t_s - self.t_s
            self._filter_step()  # what was accumulated before the gap
            self._coast(dt)
            self._history.clear()  # no fix is rewound across the gap
            eb.history_clear(self.book)
            self._prev[0:3], self._prev[3:6], self._prev[6] = accel, gyro, 1.0
            self.t_s = t_s
            self._remember(dt, accel, gyro)
            self._x_out[:] = self.nominal

    def _filter_step(self) -> None:
        """Predict the filter over the span accumulated since its last step (to :attr:`t_s`; none: nothing)."""
        if self.compiled:  # one call: the prediction, the output predictor restarted, the step kept
            ef.filter_step_now(self._row, self.book, self.nominal, self.P, self._hist, self._hist_P)
            return
        span = float(self._acc[0])
        if span <= 0.0:
            return
        accel, gyro = np.empty(3), np.empty(3)
        q_diag, clipped = self._noise(span), self._row[ir.R_CLIPPED] != 0.0
        if clipped:  # the clip lost an unknown part of the span's velocity change
            self._row[ir.R_CLIPPED] = 0.0
            q_diag = q_diag.copy()
            q_diag[3:6] += (self.config.clip_accel_sigma * span) ** 2
        span = eskf_imu.span_means(self._acc, self.nominal, accel, gyro)
        self._propagate(span, accel, gyro, q_diag)
        self._x_out[:] = self.nominal
        self._remember(span, accel, gyro, q_diag if clipped else None)

    def _remember(self, span: float, accel: np.ndarray, gyro: np.ndarray, q_diag: np.ndarray | None = None) -> None:
        """The filter step just taken into the history (``q_diag``: its noise, when not the span's own), and
        the steps older than ``buffer_s`` out of it."""
        if self.compiled:  # a coast's step (imu_taken)
            eb.history_push(self.book, self._hist, self._hist_P, self.t_s, span, accel, gyro, self.nominal, self.P,
                            self._q_diag, False)
            return
        history, t_s = self._history, self.t_s
        history.append(_Step(t_s, span, accel, gyro, self.nominal.copy(), self.P.copy(), q_diag=q_diag))
        while history[0].t_s < t_s - self.config.buffer_s:
            history.popleft()

    def fuse_gnss(self, t_valid_s: float, p_ned: np.ndarray, v_ned: np.ndarray, eph_m: float, epv_m: float,
                  sacc_mps: float) -> None:
        """Fuse a GNSS fix at its time of validity (rewinding the filter's history when it is past).

        Parameters
        ----------
        t_valid_s : float
            Time of validity, s (``sitl.sensors.GnssFix.t_valid_s``).
        p_ned, v_ned : (3,) float
            Position m and velocity m/s, NED.
        eph_m, epv_m, sacc_mps : float
            Reported 1-sigma accuracies (floored by the config).
        """
        if not self.aligned:
            return
        if self.compiled:
            fix = eb.gnss_event(np.empty(eb.EW), t_valid_s, p_ned, v_ned, eph_m, epv_m, sacc_mps)
            ef.fuse_event(self._row, self.book, self.nominal, self.P, self._hist, self._hist_P, self._hist_ev, fix)
            return
        self._filter_step()  # the filter to now: the fix fuses on a current state and history
        event = ("gnss", float(t_valid_s), (np.asarray(p_ned, float), np.asarray(v_ned, float),
                                            float(eph_m), float(epv_m), float(sacc_mps)))
        history = self._history
        half = 0.5 * history[-1].dt_s if history else 0.0
        if not history or t_valid_s >= self.t_s - half:
            self._fuse(event)
            self._record(event)
        else:
            # the step nearest the time of validity (the oldest kept when the fix is older still)
            index = 0
            for k in range(len(history) - 1, -1, -1):
                if history[k].t_s <= t_valid_s + half:
                    index = k
                    break
            self._rewind_and_fuse(index, event)
        self._x_out[:] = self.nominal

    def _fuse_event(self, kind: float, t_s: float, values) -> None:
        """The compiled path's baro or magnetometer update (``values`` (3,): the altitude and two zeros, or the
        field)."""
        event = np.zeros(eb.EW)
        event[0], event[1], event[2:5] = kind, t_s, values
        ef.fuse_event(self._row, self.book, self.nominal, self.P, self._hist, self._hist_P, self._hist_ev, event)

    def fuse_baro(self, t_s: float, altitude_m: float) -> None:
        """Fuse a barometric altitude above home, m (taken as valid now; see ``height_source``)."""
        if self.compiled:
            self._fuse_event(eb.EV_BARO, t_s, (altitude_m, 0.0, 0.0))
            return
        self._now(("baro", float(t_s), (float(altitude_m),)))

    def fuse_mag(self, t_s: float, mag_frd: np.ndarray) -> None:
        """Fuse a magnetometer sample (FRD, the unit of ``config.earth_field``): field vector and hard iron."""
        if self.compiled:
            self._fuse_event(eb.EV_MAG, t_s, mag_frd)
            return
        self._now(("mag", float(t_s), (np.asarray(mag_frd, dtype=float),)))

    # -- outputs ---------------------------------------------------------------------------------
    def state(self, out: np.ndarray | None = None) -> np.ndarray:
        """The controller's state ``[p_ned(3), v_ned(3), euler_rad(3), omega_b(3)]`` at the last IMU sample (the
        output predictor's), omega bias-corrected; written into ``out`` (12,) when given."""
        out = np.empty(12) if out is None else out
        (eskf_imu.eskf_output if self.compiled else eskf_imu.output_reference)(self._x_out, self._gyro, out)
        return out

    def quaternion(self) -> np.ndarray:
        """Attitude ``(w, x, y, z)``, body FRD -> NED, at the last IMU sample (the output predictor's)."""
        return self._x_out[6:10].copy()

    def biases(self) -> tuple[np.ndarray, np.ndarray]:
        """Estimated ``(gyro bias rad/s, accel bias m/s^2)``, FRD."""
        return self.nominal[10:13].copy(), self.nominal[13:16].copy()

    def hard_iron(self) -> np.ndarray:
        """Estimated magnetometer offset, gauss, FRD."""
        return self.nominal[16:19].copy()

    def covariance_diagonal(self) -> np.ndarray:
        """``(18,)`` variances of ``[dp, dv, dtheta, db_g, db_a, db_m]`` (m^2, (m/s)^2, rad^2, ..., gauss^2)."""
        return np.diag(self.P).copy()

    def test_ratios(self, groups: set[str] | None = None) -> dict[str, float]:
        """EKF2-style test ratios of the last updates: ``pos_horiz``, ``pos_vert``, ``vel``, ``hgt``, ``mag`` (only
        those of the innovation groups ``groups`` when given, e.g. ``{"gnss_pos"}``)."""
        out = {}
        for key, (group, rows) in _RATIO_ROWS.items():
            if groups is None or group in groups:
                ratio = self.innovations[group].test_ratio[rows].tolist()  # Python's max: a hot path
                out[key] = max(ratio) if ratio else 0.0
        return out

