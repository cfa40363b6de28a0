"""From sensor samples to the controller's state: one vehicle's estimator, its alignment and its record.

The same code runs in process (:mod:`gcs_tools.sim.sensing`, samples straight from the world's
models) and in heli-fcs (:mod:`fcs.plant_link`, samples decoded from ``HIL_SENSOR`` and
``HIL_GPS``). Time is the sensors' clock in integer microseconds; it starts ``PREROLL_S`` before
the scenario's t = 0, a span in which the world holds every vehicle at its start state (at rest,
level: the hover it starts from) so the estimators align before the controllers fly on them.

Per IMU sample (:meth:`VehicleEstimate.feed`, the inner rate):

* **alignment.** Until aligned, the accelerometer and magnetometer samples of the first
  ``ALIGN_S`` are averaged; at the first sample after it with a GNSS fix delivered so far,
  :meth:`fcs.control.estimator.Estimator.align` takes the attitude from the averages (roll/pitch
  from the levelled specific force, yaw from the tilt-compensated field) and position and
  velocity from the latest fix;
* **flying.** :meth:`~fcs.control.estimator.Estimator.predict` takes the IMU sample (its output
  predictor integrates it; the filter predicts every ``filter_period_s``, 10 ms), then the GNSS fix
  delivered with it (if any) is fused at its time of validity, then the baro and the magnetometer
  samples taken with it (if any), each on the filter brought to the sample's time first.

The estimator's config is :func:`estimator_config` of the profile with the
gyro-bias random walk raised to EKF2's default (``GYRO_BIAS_WALK``) so the turn-on bias is
tracked within the first seconds; rotor vibration stays out of its noise model (that function's
docstring). The velocity and the body rate the controller reads pass a notch at the rotor
frequency (:class:`RateNotch`, PX4's ``IMU_GYRO_NF0_FRQ``/``IMU_GYRO_NF0_BW``): the
accelerometer's rotor tone, integrated into the velocity estimate, is what the outer observer's
square-root and switching terms pass on to the formation under turbulence (docs/theory.md
section 19, the study). Pure math: no clocks, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcs.control import eskf_book as eb
from fcs.control import eskf_fusion as ef
from fcs.control import imu_rate as ir
from fcs.control.eskf_imu import estimation_error_add, notch_step
from fcs.control.estimator import Estimator, EstimatorConfig
from heliform.sensor_profiles import PREROLL_S, SensorProfile

__all__ = ["ALIGN_S", "GYRO_BIAS_WALK", "MAG_SIGMA_MIN", "NOTCH_BANDWIDTH_HZ", "PREROLL_S", "RATIO_GROUPS",
           "EstimationError", "GnssSample", "RateNotch", "VehicleEstimate", "estimator_config", "preroll_us",
           "profile_estimator_config", "vehicle_estimate", "warm_up_estimator"]

#: Span of the pre-roll over which accelerometer and magnetometer are averaged for the alignment, s.
ALIGN_S = 0.5
#: Gyro-bias random walk of the estimator's model, rad/s/sqrt(s) (PX4 EKF2_GYR_B_NOISE default).
GYRO_BIAS_WALK = 1.0e-3
#: -3 dB width of the rate notch at the rotor frequency, Hz (PX4 IMU_GYRO_NF0_BW; 0 turns the notch off).
NOTCH_BANDWIDTH_HZ = 10.0
#: Test-ratio keys of :meth:`Estimator.test_ratios` and the innovation groups they come from.
RATIO_GROUPS = {"pos_horiz": "gnss_pos", "pos_vert": "gnss_pos", "vel": "gnss_vel", "hgt": "baro", "mag": "mag"}


#: Floor on the filter's magnetometer noise per axis, gauss (:func:`estimator_config`).
MAG_SIGMA_MIN = 1.0e-3


def estimator_config(profile: SensorProfile, **overrides: object) -> EstimatorConfig:
    """An :class:`EstimatorConfig` tuned to a sensor profile (the same data as the world's sensors).

    The rotor-vibration tone is left out of the noise model: it is far above the filter's bandwidth
    and integrates to a velocity ripple of only ``A / (2 pi f)`` (6 mm/s for 1 m/s^2 at 25 Hz),
    whereas folding its power into the white noise (``A sqrt(dt / 2)`` per sqrt(Hz)) would spread it
    over the low frequencies that observe tilt and degrade the attitude (measured: 0.1 -> 0.6 deg).
    The RTK profile (fix type >= 5) takes the GNSS as height reference, the others the baro.
    The magnetometer's noise is the sensor's raised to ``MAG_SIGMA_MIN``: the predicted field also
    carries the gyro's unmodelled scale error, and at 0.15 mG the gate rejected 143 samples of
    ``paper-rtk`` (docs/theory.md section 19). The hard iron starts at the profile's residual.

    Parameters
    ----------
    profile : SensorProfile
        Sensor figures (``heliform.sensor_profiles``).
    **overrides
        Any :class:`EstimatorConfig` field.
    """
    imu, gnss, baro, mag = profile.imu, profile.gnss, profile.baro, profile.mag
    values: dict[str, object] = {
        "gyro_noise_density": max(imu.gyro_noise_density, 1e-6),
        "accel_noise_density": max(imu.accel_noise_density, 1e-5),
        "gyro_bias_walk": max(imu.gyro_bias_walk, 1e-7),
        "accel_bias_walk": max(imu.accel_bias_walk, 1e-6),
        "gnss_pos_sigma_min": max(0.5 * min(gnss.horizontal_sigma, gnss.vertical_sigma), 1e-3),
        "gnss_vel_sigma_min": max(0.5 * gnss.velocity_sigma, 1e-3),
        "baro_sigma": max(3.0 * baro.noise_sigma, 0.3),  # drift and lag are no states (EKF2_BARO_NOISE 3.5 m)
        "height_source": "gnss" if gnss.fix_type >= 5 else "baro",
        "mag_sigma": max(mag.noise_sigma, MAG_SIGMA_MIN),
        "init_mag_bias_sigma": max(mag.hard_iron_sigma, 1e-4),
        "earth_field": tuple(mag.earth_field),
        "init_gyro_bias_sigma": max(imu.gyro_bias_sigma, 1e-3),
        "init_accel_bias_sigma": max(imu.accel_bias_sigma, 1e-2),
        "buffer_s": max(0.3, 2.0 * gnss.latency_s + 0.1),
        "accel_clip_mps2": imu.accel_range,
    }
    values.update(overrides)
    return EstimatorConfig(**values)  # type: ignore[arg-type]


def profile_estimator_config(profile: SensorProfile, g: float = 9.81) -> EstimatorConfig:
    """The estimator config every vehicle flying on ``profile`` uses (module docstring)."""
    return estimator_config(profile, gyro_bias_walk=max(GYRO_BIAS_WALK, profile.imu.gyro_bias_walk), gravity=g)


def vehicle_estimate(profile: SensorProfile, inner_us: int, g: float = 9.81,
                     arrays: tuple[np.ndarray, ...] | None = None) -> VehicleEstimate:
    """The :class:`VehicleEstimate` of a vehicle on ``profile``: its estimator and the rate notch at its rotor
    (``arrays``: :class:`VehicleEstimate`'s ``row``, ``x_hat``, ``nominal``, ``P``, ``book`` and ``history``; its
    own when None)."""
    notch = profile.imu.rotor_hz if NOTCH_BANDWIDTH_HZ > 0.0 else 0.0
    row, x_hat, nominal, P, book, *history = arrays or (None,) * 5
    return VehicleEstimate(profile_estimator_config(profile, g=g), inner_us, notch, NOTCH_BANDWIDTH_HZ, row, x_hat,
                           nominal, P, book, tuple(history) or None)


class RateNotch:
    """A second-order notch on a 3-vector, e.g. velocity or body rates (RBJ biquad, transposed direct form II).

    ``H(z)`` has unit gain at 0 Hz and a zero at ``f0``; at 500 Hz, ``f0 = 25`` Hz and a 10 Hz width it
    delays a 2 Hz rate by 2 deg of phase.

    Parameters
    ----------
    f0_hz, bandwidth_hz : float
        Notch frequency and -3 dB width, Hz.
    rate_hz : float
        Sample rate, Hz (> 2 ``f0_hz``).
    state : (12,) ndarray, optional
        Where the coefficients ``[b0, b1, b2, a1, a2]`` and the state ``[z1 (3), z2 (3), started]`` live (a
        slice of a :class:`VehicleEstimate`'s row); its own when None.
    """

    def __init__(self, f0_hz: float, bandwidth_hz: float, rate_hz: float, state: np.ndarray | None = None) -> None:
        w0 = 2.0 * math.pi * f0_hz / rate_hz
        alpha = math.sin(w0) * bandwidth_hz / (2.0 * f0_hz)
        a0 = 1.0 + alpha
        self.b0, self.b1, self.b2 = 1.0 / a0, -2.0 * math.cos(w0) / a0, 1.0 / a0
        self.a1, self.a2 = -2.0 * math.cos(w0) / a0, (1.0 - alpha) / a0
        state = np.zeros(12) if state is None else state
        self.coef, self._z = state[0:5], state[5:12]  # the kernel's: coefficients; z1 (3), z2 (3), started
        self.coef[:], self._z[:] = (self.b0, self.b1, self.b2, self.a1, self.a2), 0.0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample ``(3,)`` (rad/s); the first sample starts the filter in its steady state."""
        y = np.array(x, dtype=float)
        notch_step(self.coef, self._z, y, 0)
        return y

    def filter_in_place(self, v: np.ndarray, start: int) -> None:
        """Filter the sample ``v[start:start + 3]`` of a float64 vector in place (one compiled call)."""
        notch_step(self.coef, self._z, v, start)


def preroll_us(inner_us: int) -> int:
    """The pre-roll in whole IMU periods ``inner_us``, us."""
    return round(PREROLL_S * 1e6 / inner_us) * inner_us


@dataclass(frozen=True)
class GnssSample:
    """One GNSS fix as the estimator takes it.

    Attributes
    ----------
    t_valid_s : float
        Time of validity on the sensors' clock, s.
    p_ned : (3,) ndarray
        Position, m, NED from home.
    v_ned : (3,) ndarray
        Velocity, m/s, NED.
    eph_m, epv_m, sacc_mps : float
        Reported 1-sigma accuracies: horizontal and vertical position (m), speed (m/s).
    """

    t_valid_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    eph_m: float
    epv_m: float
    sacc_mps: float


class VehicleEstimate:
    """One vehicle's estimator fed sample by sample (module docstring).

    Parameters
    ----------
    config : EstimatorConfig
        :func:`profile_estimator_config` of the vehicle's sensor profile.
    inner_us : int
        IMU period, us (the alignment span is a whole number of them).
    notch_hz, notch_bandwidth_hz : float
        :class:`RateNotch` on the velocity and rates of :attr:`x_hat` (0: none; :func:`vehicle_estimate`: the
        rotor's).
    row : (R_SIZE,) ndarray, optional
        Where the IMU-rate state lives (``fcs.control.imu_rate``: the estimator's, the sample count, the
        notches); a row of a fleet's array, or its own when None.
    x_hat : (12,) ndarray, optional
        The array :attr:`x_hat` is (e.g. a row of the array a fleet's controllers read); its own when None.
    nominal, P : (19,) and (18, 18) ndarray, optional
        The arrays of the estimator's nominal state and covariance (rows of a fleet's); its own when None.
    book, history : ndarray and tuple of ndarray, optional
        The estimator's book and history (``fcs.control.eskf_book``; rows of a fleet's); its own when None.

    Attributes
    ----------
    estimator : Estimator
    x_hat : (12,) ndarray
        The latest estimate ``[p, v, euler, omega_b]`` (zeros until aligned).
    samples : int
        IMU samples fed.
    ratio_max : dict of str to float
        Largest innovation test ratio seen per :data:`RATIO_GROUPS` key (recorded samples only).
    rejected : dict of str to int
        Innovations rejected by their gate per group (recorded samples only).
    """

    def __init__(self, config: EstimatorConfig, inner_us: int, notch_hz: float = 0.0,
                 notch_bandwidth_hz: float = NOTCH_BANDWIDTH_HZ, row: np.ndarray | None = None,
                 x_hat: np.ndarray | None = None, nominal: np.ndarray | None = None,
                 P: np.ndarray | None = None, book: np.ndarray | None = None,
                 history: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        self.row = np.zeros(ir.R_SIZE) if row is None else row
        self.estimator = Estimator(config, self.row, nominal, P, book, history)
        on = notch_hz > 0.0
        notch = ir.R_NOTCH
        self.notches = (RateNotch(notch_hz, notch_bandwidth_hz, 1e6 / inner_us, self.row[notch:notch + 12]),
                        RateNotch(notch_hz, notch_bandwidth_hz, 1e6 / inner_us, self.row[notch + 12:notch + 24])
                        ) if on else None
        self.row[ir.R_NOTCH_ON] = 1.0 if on else 0.0
        self.align_us = round(ALIGN_S * 1e6 / inner_us) * inner_us
        self.x_hat = np.zeros(12) if x_hat is None else x_hat
        self.x_hat[:] = 0.0
        self._accel_sum = np.zeros(3)
        self._mag_sum = np.zeros(3)
        self._imu_count = 0
        self._mag_count = 0
        self._last_fix: GnssSample | None = None
        groups = sorted(set(RATIO_GROUPS.values()))
        self._ratio_max = dict.fromkeys(RATIO_GROUPS, 0.0)
        self._rejected = dict.fromkeys(groups, 0)
        self._seen = dict.fromkeys(groups, math.nan)
        self._updates_seen = 0
        self._baro_in, self._mag_in = np.full(1, math.nan), np.full(3, math.nan)  # the compiled feed's samples
        self._fix_in = np.zeros(eb.EW)  # and its fix, an update of the history's (fcs.control.eskf_book)

    @property
    def ratio_max(self) -> dict[str, float]:
        """Largest innovation test ratio seen per :data:`RATIO_GROUPS` key (recorded samples only)."""
        if not self.estimator.compiled:
            return self._ratio_max
        return {key: float(self.estimator.book[eb.B_RATIO_MAX + k]) for k, key in enumerate(eb.RATIO_KEYS)}

    @property
    def rejected(self) -> dict[str, int]:
        """Innovations rejected by their gate per group (recorded samples only)."""
        if not self.estimator.compiled:
            return self._rejected
        counts = {key: int(self.estimator.book[eb.B_REJECTED + g]) for g, key in enumerate(eb.GROUPS)}
        return {key: counts[key] for key in self._rejected}

    @property
    def aligned(self) -> bool:
        return self.estimator.aligned

    @property
    def samples(self) -> int:
        """IMU samples fed."""
        return int(self.row[ir.R_SAMPLES])

    def feed(self, tau_us: int, accel_frd: np.ndarray, gyro_frd: np.ndarray, fix: GnssSample | None = None,
             baro_m: float | None = None, mag_frd: np.ndarray | None = None, record: bool = True) -> bool:
        """One IMU sample at ``tau_us`` (sensors' clock, us) with what was delivered with it; True once aligned.

        Parameters
        ----------
        accel_frd, gyro_frd : (3,) float
            Specific force m/s^2 and rate rad/s, body FRD.
        fix : GnssSample, optional
            A fix delivered at this sample.
        baro_m : float, optional
            Barometric altitude above home taken at this sample, m.
        mag_frd : (3,) float, optional
            Magnetic field taken at this sample, gauss, FRD.
        record : bool
            Fold the innovations into :attr:`ratio_max` and :attr:`rejected`.
        """
        est = self.estimator
        tau = tau_us * 1e-6
        if est.aligned and est.compiled:  # the kernels the in-process runner calls for a fleet at once
            accel, gyro = np.ascontiguousarray(accel_frd, dtype=float), np.ascontiguousarray(gyro_frd, dtype=float)
            # the whole sample in one call; with a fix (it fuses first) only the IMU sample
            self._stage(baro_m, mag_frd)
            code = ef.vehicle_sample(self.row, est.book, est.nominal, est.P, *est.history_arrays, accel, gyro, tau,
                                     self.x_hat, self._baro_in, self._mag_in, fix is not None, record)
            if code != ir.VEHICLE_DONE:  # a fix to fuse, or a gap to coast first
                est.imu_taken(code, tau, accel, gyro)
                self._fuse_staged(tau, fix, record)
            return True
        self.row[ir.R_SAMPLES] += 1.0
        if not est.aligned:
            self._last_fix = fix if fix is not None else self._last_fix
            if tau_us < self.align_us:
                self._accel_sum += accel_frd
                self._imu_count += 1
                if mag_frd is not None:
                    self._mag_sum += mag_frd
                    self._mag_count += 1
            elif self._last_fix is not None and self._imu_count:
                f = self._last_fix
                est.align(tau, self._accel_sum / self._imu_count, self._mag_sum / max(self._mag_count, 1),
                          f.p_ned, f.v_ned)
                self.x_hat[:] = est.state()
            return est.aligned
        est.predict(tau, accel_frd, gyro_frd)
        self.fuse_and_output(tau, fix, baro_m, mag_frd, record)
        return True

    def unseen(self, record: bool) -> bool:
        """Whether a recorded sample has innovations to fold into ``ratio_max`` and ``rejected`` (the pre-roll's; the
        reference path's: the compiled one's record is ``eskf_fusion.note_innovations``)."""
        return record and self.estimator.updates != self._updates_seen

    def fuse_and_output(self, tau: float, fix: GnssSample | None, baro_m: float | None, mag_frd: np.ndarray | None,
                        record: bool) -> None:
        """The rest of :meth:`feed` after the IMU sample at ``tau`` (s) is taken: fuse what was delivered with it,
        write :attr:`x_hat` (notched) and fold the innovations in."""
        est = self.estimator
        if est.compiled:
            self._stage(baro_m, mag_frd)
            self._fuse_staged(tau, fix, record)
            return
        if fix is not None:
            est.fuse_gnss(fix.t_valid_s, fix.p_ned, fix.v_ned, fix.eph_m, fix.epv_m, fix.sacc_mps)
        if baro_m is not None:
            est.fuse_baro(tau, baro_m)
        if mag_frd is not None:
            est.fuse_mag(tau, mag_frd)
        est.state(self.x_hat)
        if self.notches is not None:
            self.notches[0].filter_in_place(self.x_hat, 3)
            self.notches[1].filter_in_place(self.x_hat, 9)
        if self.unseen(record):  # new innovations to fold in
            self._updates_seen = est.updates
            self._note_innovations()

    def _stage(self, baro_m: float | None, mag_frd: np.ndarray | None) -> None:
        """The baro (m) and magnetometer (gauss FRD) samples into the compiled calls' inputs (nan: none)."""
        self._baro_in[0] = math.nan if baro_m is None else baro_m
        self._mag_in[:] = math.nan if mag_frd is None else mag_frd

    def _fuse_staged(self, tau: float, fix: GnssSample | None, record: bool) -> None:
        """The compiled rest of a sample at ``tau`` (s) with its samples staged (:meth:`_stage`): one call for the
        updates, the estimate as the IMU-rate kernel writes it, and the record (``eskf_fusion.vehicle_fix``)."""
        est, ev = self.estimator, self._fix_in
        ev[0] = 0.0
        if fix is not None:
            eb.gnss_event(ev, fix.t_valid_s, fix.p_ned, fix.v_ned, fix.eph_m, fix.epv_m, fix.sacc_mps)
        ef.vehicle_fix(self.row, est.book, est.nominal, est.P, *est.history_arrays, ev, tau, self._baro_in,
                       self._mag_in, self.x_hat, record)

    def _note_innovations(self) -> None:
        """Fold the innovations fused since the last sample into ``ratio_max`` and ``rejected``."""
        est, seen = self.estimator, self._seen
        fresh = {g for g, inn in est.innovations.items() if inn.t_s != seen[g] and not math.isnan(inn.t_s)}
        if not fresh:
            return
        for key, ratio in est.test_ratios(fresh).items():
            self._ratio_max[key] = max(self._ratio_max[key], ratio)
        for group in fresh:
            seen[group] = est.innovations[group].t_s
            self._rejected[group] += not est.innovations[group].accepted


class EstimationError:
    """Running RMS and max of an estimate against the truth, over the samples after each of ``after_s``.

    Errors as :func:`gcs_tools.sim.metrics.estimation_metrics` takes them: ``|p_hat - p|`` (m),
    ``|v_hat - v|`` (m/s) and the attitude error angle (rad, the angle of ``R_hat^T R``).

    Parameters
    ----------
    after_s : tuple of float
        Window starts, s of the lockstep clock (a sample counts in a window when ``t > after``).
    """

    KEYS = ("position_m", "velocity_mps", "attitude_rad")

    def __init__(self, after_s: tuple[float, ...] = (0.0, 15.0)) -> None:
        self.after_s = tuple(float(a) for a in after_s)
        self._after = np.array(self.after_s)
        self._counts = np.zeros(len(self.after_s))
        self._sq = np.zeros((len(self.after_s), 3))
        self._top = np.zeros((len(self.after_s), 3))

    def add(self, t_s: float, x_hat: np.ndarray, truth: np.ndarray) -> None:
        """One sample at ``t_s``: estimate and truth ``(12,)`` ``[p, v, euler, omega_b]``."""
        # one compiled call: heli-fcs adds one sample per state flown (2,400 a simulated second for 4 followers)
        estimation_error_add(float(t_s), np.ascontiguousarray(x_hat, dtype=float),
                             np.ascontiguousarray(truth, dtype=float), self._after, self._counts, self._sq, self._top)

    def summary(self) -> dict:
        """``{"after_<a>s": {"samples", "<key>_rms", "<key>_max", ...}}`` per window (None values before any sample)."""
        out = {}
        for w, after in enumerate(self.after_s):
            n = int(self._counts[w])
            row: dict = {"samples": n}
            for k, key in enumerate(self.KEYS):
                row[f"{key}_rms"] = math.sqrt(float(self._sq[w, k]) / n) if n else None
                row[f"{key}_max"] = float(self._top[w, k]) if n else None
            out[f"after_{after:g}s"] = row
        return out


def warm_up_estimator() -> None:
    """IMU samples with a filter step, the output state, one GNSS, baro and mag update, the notch and the error
    against the truth: compiles (or loads) the estimator's kernels, each of one signature (contiguous float64
    arrays), so nothing is left to compile in flight."""
    est = Estimator(EstimatorConfig(height_source="baro"))
    est.reset(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
    for t_s in (0.004, 0.008, 0.012):  # a filter step and an output-predictor sample
        est.predict(t_s, np.array([0.0, 0.0, -9.81]), np.zeros(3))
    est.state()
    notch_step(np.ones(5), np.zeros(7), np.zeros(12), 3)
    estimation_error_add(1.0, np.zeros(12), np.zeros(12), np.zeros(2), np.zeros(2), np.zeros((2, 3)),
                         np.zeros((2, 3)))
    est.fuse_gnss(0.008, np.zeros(3), np.zeros(3), 0.1, 0.1, 0.1)
    est.fuse_baro(0.008, 0.0)
    est.fuse_mag(0.008, np.array(est.config.earth_field))
    vehicle = VehicleEstimate(EstimatorConfig(), 2000, 25.0)  # the IMU-rate kernel of a whole sample
    vehicle.estimator.reset(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
    vehicle.feed(2000, np.array([0.0, 0.0, -9.81]), np.zeros(3))
    vehicle.feed(4000, np.array([0.0, 0.0, -9.81]), np.zeros(3), baro_m=0.0, mag_frd=np.array(est.config.earth_field))
    fix = GnssSample(0.002, np.zeros(3), np.zeros(3), 0.1, 0.1, 0.1)  # past: a rewind
    vehicle.feed(6000, np.array([0.0, 0.0, -9.81]), np.zeros(3), fix=fix)
