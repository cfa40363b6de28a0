"""Flying on sensors in process: the world's sensor models wired to the onboard estimators.

:func:`gcs_tools.sim.inprocess.run_inprocess` flies a scenario on its true states when the sensor
profile is ``truth`` (no estimator: bit for bit today's run) and otherwise through
:class:`FleetSensing`: per follower i, a world-side :class:`sitl.sensors.SensorSuite` seeded from
``SeedSequence([scenario seed, SENSOR_STREAM, i])`` and a controller-side
:class:`fcs.control.estimator.Estimator`. The plant still integrates the truth; the controllers
(their own state and the neighbour states they share) read the estimates.

Timing (``t`` the scenario's time; all loops on the plant's integer microseconds):

* every inner-loop sample (the IMU rate; the estimator is consistent best at 500 Hz): the IMU is
  read from the true state and the true acceleration (``FleetPlant.derivative_now``) and
  :meth:`Estimator.predict` integrates it; then any GNSS fix the suite delivers (at its rate, its
  latency later) is fused at its time of validity; the baro and the magnetometer are read and
  fused on the inner samples that fall on their own periods (50 Hz); the estimate is then held
  until the next inner sample;
* **alignment, airborne start.** Every shipped scenario starts airborne, at rest and level. The
  estimators initialise in a pre-roll of ``PREROLL_S`` before t = 0 in which the world holds every
  vehicle at its start state (zero acceleration: the hover it starts from): the accelerometer and
  magnetometer are averaged over the first ``ALIGN_S``, then :meth:`Estimator.align` takes the
  attitude from them (roll/pitch from the levelled specific force, yaw from the tilt-compensated
  field) and position and velocity from the latest GNSS fix delivered; the filter runs on its
  sensors for the rest of the pre-roll. The sensors' clock counts from the start of the pre-roll
  (scheduled GNSS outages are given in scenario time and shifted by it).

The estimator's config is :func:`fcs.control.estimator.estimator_config` of the profile with the
gyro-bias random walk raised to EKF2's default (``GYRO_BIAS_WALK``) so the turn-on bias is tracked
within the first seconds; rotor vibration stays out of its noise model (that function's docstring).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from fcs.control.estimator import Estimator, estimator_config
from heliform.sensor_profiles import SensorProfile, load_sensor_profile
from sitl.fleet import FleetPlant
from sitl.sensors import SensorSuite

__all__ = ["ALIGN_S", "GYRO_BIAS_WALK", "PREROLL_S", "SENSOR_STREAM", "FleetSensing", "fleet_sensing"]

#: Pre-roll before t = 0 in which the vehicles are held at their start states, s.
PREROLL_S = 1.0
#: Span of the pre-roll over which accelerometer and magnetometer are averaged for the alignment, s.
ALIGN_S = 0.5
#: Gyro-bias random walk of the estimator's model, rad/s/sqrt(s) (PX4 EKF2_GYR_B_NOISE default).
GYRO_BIAS_WALK = 1.0e-3
#: Second word of every sensor seed, so the sensors' streams differ from the disturbances'.
SENSOR_STREAM = 17
#: Test-ratio keys of :meth:`Estimator.test_ratios` and the innovation groups they come from.
RATIO_GROUPS = {"pos_horiz": "gnss_pos", "pos_vert": "gnss_pos", "vel": "gnss_vel", "hgt": "baro", "mag": "mag"}


def sensor_seed(seed: int, index: int) -> int:
    """The sensor seed of follower ``index`` in a run of seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), SENSOR_STREAM, int(index)]).generate_state(1)[0])


def fleet_sensing(profile: SensorProfile | str, plant: FleetPlant, seed: int, inner_us: int,
                  g: float = 9.81) -> FleetSensing | None:
    """The sensing of a run, aligned in its pre-roll on the plant's start states; None for an exact profile."""
    if isinstance(profile, str):
        profile = load_sensor_profile(profile)
    if profile.exact:
        return None
    sensing = FleetSensing.build(profile, plant.n_vehicles, seed, inner_us, g=g)
    sensing.preroll(plant.x)
    return sensing


def _period_us(rate_hz: float, inner_us: int, what: str) -> int:
    """A sensor period rounded to whole inner periods (at least one), us."""
    if rate_hz <= 0.0:
        raise ValueError(f"{what} rate {rate_hz} Hz: must be > 0")
    return max(1, round(1e6 / rate_hz / inner_us)) * inner_us


@dataclass
class FleetSensing:
    """Sensors and estimators of every follower, and what they recorded.

    Attributes
    ----------
    profile : SensorProfile
        The world's sensor figures (GNSS outages shifted by the pre-roll).
    suites : list of SensorSuite
        World side, one per follower.
    estimators : list of Estimator
        Controller side, one per follower.
    x_hat : (N, 12) ndarray
        The estimates the controllers read, ``[p, v, euler, omega_b]``; held between inner samples.
    inner_us, baro_us, mag_us, preroll_us : int
        IMU (inner-loop) period, baro and magnetometer periods, and the pre-roll, us.
    ratio_max : dict of str to (N,) ndarray
        Largest innovation test ratio seen per :meth:`Estimator.test_ratios` key (from t = 0).
    rejected : dict of str to (N,) ndarray
        Innovation groups rejected by their gate per group (from t = 0).
    """

    profile: SensorProfile
    suites: list[SensorSuite]
    estimators: list[Estimator]
    x_hat: np.ndarray
    inner_us: int
    baro_us: int
    mag_us: int
    preroll_us: int
    ratio_max: dict[str, np.ndarray] = field(default_factory=dict)
    rejected: dict[str, np.ndarray] = field(default_factory=dict)
    _seen: list[dict[str, float]] = field(default_factory=list)

    @classmethod
    def build(cls, profile: SensorProfile | str, n: int, seed: int, inner_us: int, g: float = 9.81) -> FleetSensing:
        """Sensors and estimators for ``n`` followers, IMU at the inner period ``inner_us``."""
        if isinstance(profile, str):
            profile = load_sensor_profile(profile)
        preroll_us = round(PREROLL_S * 1e6 / inner_us) * inner_us
        shift = preroll_us * 1e-6
        gnss = dataclasses.replace(profile.gnss, outages=tuple((a + shift, b + shift) for a, b in profile.gnss.outages))
        profile = dataclasses.replace(profile, gnss=gnss)
        dt = inner_us * 1e-6
        suites = [SensorSuite(profile, sensor_seed(seed, i), dt, g=g) for i in range(n)]
        config = estimator_config(profile, gyro_bias_walk=max(GYRO_BIAS_WALK, profile.imu.gyro_bias_walk), gravity=g)
        estimators = [Estimator(config) for _ in range(n)]
        groups = sorted(set(RATIO_GROUPS.values()))
        return cls(profile, suites, estimators, np.zeros((n, 12)), inner_us,
                   _period_us(profile.baro.rate_hz, inner_us, "baro"), _period_us(profile.mag.rate_hz, inner_us, "mag"),
                   preroll_us, {k: np.zeros(n) for k in RATIO_GROUPS}, {k: np.zeros(n, dtype=int) for k in groups},
                   [{k: math.nan for k in groups} for _ in range(n)])

    # -- the pre-roll ----------------------------------------------------------------------------
    def preroll(self, x0: np.ndarray) -> None:
        """Align every estimator on its vehicle held at ``x0 (N, 12)`` (module docstring) and run it to t = 0."""
        n = len(self.suites)
        align_us = round(ALIGN_S * 1e6 / self.inner_us) * self.inner_us
        accel_sum, mag_sum = np.zeros((n, 3)), np.zeros((n, 3))
        imu_count, mag_count = 0, 0
        last_fix: list = [None] * n
        still = np.zeros(3)
        for tau_us in range(0, self.preroll_us, self.inner_us):
            tau = tau_us * 1e-6
            for i, (suite, est) in enumerate(zip(self.suites, self.estimators, strict=True)):
                if est.aligned:
                    self._sense(i, tau_us, x0[i], still, record=False)
                    continue
                accel, _ = suite.imu(tau, x0[i], still)
                fix = suite.gnss(tau, x0[i])
                last_fix[i] = fix if fix is not None else last_fix[i]
                mag = suite.mag(tau, x0[i]) if tau_us % self.mag_us == 0 else None
                if tau_us % self.baro_us == 0:
                    suite.baro(tau, x0[i])  # the baro's lag starts from the held altitude
                if tau_us < align_us:
                    accel_sum[i] += accel
                    if mag is not None:
                        mag_sum[i] += mag
                elif last_fix[i] is not None:
                    est.align(tau, accel_sum[i] / imu_count, mag_sum[i] / max(mag_count, 1), last_fix[i].p_ned,
                              last_fix[i].v_ned)
            if tau_us < align_us:
                imu_count += 1
                mag_count += tau_us % self.mag_us == 0
        missing = [i for i, est in enumerate(self.estimators) if not est.aligned]
        if missing:
            raise RuntimeError(f"followers {missing}: no GNSS fix in the {PREROLL_S} s pre-roll to align on")
        for i, est in enumerate(self.estimators):
            self.x_hat[i] = est.state()

    # -- the run ---------------------------------------------------------------------------------
    def step(self, t_us: int, plant: FleetPlant) -> None:
        """At an inner sample ``t_us`` (scenario time): read the sensors of every vehicle, update ``x_hat``."""
        a_ned = plant.derivative_now()[:, 3:6]
        x = plant.x
        for i in range(len(self.suites)):
            self._sense(i, t_us + self.preroll_us, x[i], a_ned[i], record=True)

    def _sense(self, i: int, tau_us: int, x: np.ndarray, a_ned: np.ndarray, record: bool) -> None:
        """One inner sample of follower ``i`` at sensor time ``tau_us``: predict, fuse what is due."""
        suite, est = self.suites[i], self.estimators[i]
        tau = tau_us * 1e-6
        est.predict(tau, *suite.imu(tau, x, a_ned))
        fix = suite.gnss(tau, x)
        if fix is not None:
            est.fuse_gnss(fix.t_valid_s, fix.p_ned, fix.v_ned, fix.eph_m, fix.epv_m, fix.sacc_mps)
        if tau_us % self.baro_us == 0:
            est.fuse_baro(tau, suite.baro(tau, x))
        if tau_us % self.mag_us == 0:
            est.fuse_mag(tau, suite.mag(tau, x))
        self.x_hat[i] = est.state()
        if record:
            self._note_innovations(i, est)

    def _note_innovations(self, i: int, est: Estimator) -> None:
        """Fold the innovations fused since the last sample into ``ratio_max`` and ``rejected``."""
        seen = self._seen[i]
        fresh = {g for g, inn in est.innovations.items() if inn.t_s != seen[g] and not math.isnan(inn.t_s)}
        if not fresh:
            return
        ratios = est.test_ratios()
        for key, group in RATIO_GROUPS.items():
            if group in fresh:
                self.ratio_max[key][i] = max(self.ratio_max[key][i], ratios[key])
        for group in fresh:
            seen[group] = est.innovations[group].t_s
            self.rejected[group][i] += not est.innovations[group].accepted

    def summary(self) -> dict:
        """What ``report.json`` carries of the sensing: the profile, test-ratio maxima, rejections."""
        return {"profile": self.profile.name, "preroll_s": self.preroll_us * 1e-6, "align_s": ALIGN_S,
                "gyro_bias_walk": self.estimators[0].config.gyro_bias_walk,
                "test_ratio_max": {k: v.tolist() for k, v in self.ratio_max.items()},
                "rejected": {k: v.tolist() for k, v in self.rejected.items()}}
