"""Flying on sensors in process: the world's sensor models wired to the onboard estimators.

:func:`gcs_tools.sim.inprocess.run_inprocess` flies a scenario on its true states when the sensor
profile is ``truth`` (no estimator: bit for bit today's run) and otherwise through
:class:`FleetSensing`: the world-side :class:`sitl.sensors.FleetSensors` (follower i seeded from
``SeedSequence([scenario seed, SENSOR_STREAM, i])``) and per follower the controller-side
:class:`fcs.control.sensing.VehicleEstimate`, the same pair heli-sitl and heli-fcs run in
lockstep (``HIL_SENSOR`` and ``HIL_GPS`` between them). The plant still integrates the truth; the
controllers (their own state and the neighbour states they share) read the estimates.

Timing (``t`` the scenario's time; all loops on the plant's integer microseconds): every
inner-loop sample (the IMU rate) the sensors are read from the true state and the true
acceleration (``FleetPlant.derivative_now``) and fed to the estimator
(:meth:`VehicleEstimate.feed`: predict, then the GNSS fix, baro and magnetometer samples
delivered with it); the estimate is held until the next inner sample. Before t = 0 a pre-roll of
``PREROLL_S`` holds every vehicle at its start state while the estimators align
(:mod:`fcs.control.sensing`).

Cost: the sensors' and estimators' state lives in rows of fleet arrays (a vehicle's side by side:
``FleetSensors.world``, :attr:`FleetSensing.est`), and one compiled call per sample
(:func:`gcs_tools.sim.sensing_kernel.sense_fleet`) reads every vehicle's sensors, takes the world's
GNSS fixes into a ring of fixes in flight, and runs every estimator's whole sample with the fix
delivered at it; Python runs only a coast across an IMU gap and the alignment, with the code of
:meth:`VehicleEstimate.feed`. Same samples, same estimates, bit for bit, as a feed per vehicle
(``tests/unit/test_sensing_fleet.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcs.control import eskf_book as eb
from fcs.control.imu_rate import IMU_GAP, R_SIZE, VEHICLE_DONE, VEHICLE_UNALIGNED
from fcs.control.sensing import (
    ALIGN_S,
    RATIO_GROUPS,
    GnssSample,
    VehicleEstimate,
    profile_estimator_config,
    vehicle_estimate,
)
from gcs_tools.sim import sensing_kernel as sk
from gcs_tools.sim.sensing_kernel import sense_fleet
from heliform.sensor_profiles import PREROLL_S, SensorProfile, load_sensor_profile
from sitl.disturbances import DisturbanceSample
from sitl.fleet import FleetPlant
from sitl.sensors import FleetSensors, GnssFix

__all__ = ["FleetSensing", "fleet_sensing", "gnss_sample"]


def gnss_sample(fix: GnssFix | None) -> GnssSample | None:
    """The estimator's view of a world fix (None passes through)."""
    if fix is None:
        return None
    return GnssSample(fix.t_valid_s, fix.p_ned, fix.v_ned, fix.eph_m, fix.epv_m, fix.sacc_mps)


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


def _est_views(est: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The estimators' IMU-rate rows, books, nominal states and estimates: views of ``est (N, EST_WIDTH)``."""
    return (est[:, sk.O_ROW:sk.O_ROW + R_SIZE], est[:, sk.O_BOOK:sk.O_BOOK + eb.B_SIZE],
            est[:, sk.O_NOMINAL:sk.O_NOMINAL + 19], est[:, sk.O_X_HAT:sk.O_X_HAT + 12])


@dataclass
class FleetSensing:
    """Sensors and estimators of every follower, and what they recorded.

    Attributes
    ----------
    sensors : FleetSensors
        World side.
    estimates : list of VehicleEstimate
        Controller side, one per follower.
    inner_us : int
        IMU (inner-loop) period, us.
    est : (N, EST_WIDTH) ndarray
        Each estimator's rows side by side, a row per follower (``gcs_tools.sim.sensing_kernel.O_*``): the
        compiled call reads a vehicle's from one row; ``rows``, ``book``, ``nominal`` and ``x_hat`` are views of it.
    P, hist, hist_P, hist_ev : ndarray
        The estimators' covariances ``(N, 18, 18)`` and histories (``fcs.control.eskf_book``), a row each (each
        estimator's ``P`` and history are its rows).
    fused : bool
        One compiled call per sample for the fleet (module docstring) when the estimators run their compiled
        kernels; False: a read and a ``feed`` per vehicle.
    x_hat : (N, 12) ndarray
        The estimates the controllers read, ``[p, v, euler, omega_b]``; held between inner samples (each
        estimate's ``x_hat`` is its row).
    rows, book, nominal : ndarray
        The estimators' IMU-rate rows (``fcs.control.imu_rate``), books and nominal states ``(N, 19)`` (each
        estimate's ``row``, ``Estimator.book`` and ``Estimator.nominal`` is its row).
    """

    sensors: FleetSensors
    estimates: list[VehicleEstimate]
    inner_us: int
    est: np.ndarray
    P: np.ndarray
    hist: np.ndarray
    hist_P: np.ndarray
    hist_ev: np.ndarray
    fused: bool = True

    def __post_init__(self) -> None:
        n = len(self.estimates)
        self.rows, self.book, self.nominal, self.x_hat = _est_views(self.est)
        self._imu = self.est[:, sk.O_IMU:sk.O_IMU + 6]  # the IMU, baro and magnetometer samples the call took
        self._aux = self.est[:, sk.O_AUX:sk.O_AUX + 4]
        # the fixes taken and not yet delivered, a ring per vehicle: [t_arrival s, the update (EW,)]; its first slot
        # and length, the GNSS flag and the code of each vehicle's sample (sense_fleet)
        gnss = self.sensors.profile.gnss
        self._pending = np.zeros((n, math.ceil(gnss.latency_s * gnss.rate_hz) + 2, 1 + eb.EW))
        self._ints = np.zeros((n, 4), dtype=np.int64)
        self._pending_at, self._gnss_due, self._codes = self._ints[:, 0:2], self._ints[:, 2], self._ints[:, 3]
        self._held = (np.zeros((n, 4)), np.zeros((n, 1)), np.zeros((n, 3)))  # no plant in the pre-roll
        # the fused call runs the compiled kernels; the numpy reference path (no numba) feeds vehicle by vehicle
        self._fused = self.fused and all(e.estimator.compiled for e in self.estimates)
        s = self.sensors  # the arguments of sense_fleet that are the same arrays at every call
        self._fixed_args = (
            (s.world, s.imu_normals, s.mag_normals, s.counts),
            (self._pending, self._ints, self.est, self.P, self.hist, self.hist_P, self.hist_ev))
        self._preroll_us = s.preroll_us

    @classmethod
    def build(cls, profile: SensorProfile | str, n: int, seed: int, inner_us: int, g: float = 9.81,
              fused: bool = True) -> FleetSensing:
        """Sensors and estimators for ``n`` followers, IMU at the inner period ``inner_us`` (``fused``: the
        attribute)."""
        if isinstance(profile, str):
            profile = load_sensor_profile(profile)
        sensors = FleetSensors(profile, range(n), seed, inner_us, g=g)
        est, P = np.zeros((n, sk.EST_WIDTH)), np.zeros((n, 18, 18))
        rows, book, nominal, x_hat = _est_views(est)
        config = profile_estimator_config(profile, g=g)
        k = eb.history_capacity(config.buffer_s, config.filter_period_s)
        hist = np.zeros((n, k, eb.HW))
        hist_P, hist_ev = np.zeros((n, k, 18, 18)), np.zeros((n, k, eb.EVENTS, eb.EW))
        estimates = [vehicle_estimate(profile, inner_us, g=g, arrays=(
            rows[i], x_hat[i], nominal[i], P[i], book[i], hist[i], hist_P[i], hist_ev[i])) for i in range(n)]
        return cls(sensors, estimates, inner_us, est, P, hist, hist_P, hist_ev, fused)

    @property
    def profile(self) -> SensorProfile:
        """The world's sensor figures (GNSS outages shifted by the pre-roll)."""
        return self.sensors.profile

    @property
    def preroll_us(self) -> int:
        return self.sensors.preroll_us

    @property
    def ratio_max(self) -> dict[str, np.ndarray]:
        """Largest innovation test ratio seen per :meth:`Estimator.test_ratios` key (from t = 0), per follower."""
        return {k: np.array([e.ratio_max[k] for e in self.estimates]) for k in RATIO_GROUPS}

    @property
    def rejected(self) -> dict[str, np.ndarray]:
        """Innovation groups rejected by their gate per group (from t = 0), per follower."""
        return {g: np.array([e.rejected[g] for e in self.estimates], dtype=int) for g in self.estimates[0].rejected}

    # -- the pre-roll ----------------------------------------------------------------------------
    def preroll(self, x0: np.ndarray) -> None:
        """Align every estimator on its vehicle held at ``x0 (N, 12)`` (module docstring) and run it to t = 0."""
        still = np.zeros(3)
        for tau_us in range(0, self.preroll_us, self.inner_us):
            if self._fused:
                self._sense_fleet(tau_us, x0, None, record=False)
                continue
            for i in range(len(self.estimates)):
                self._sense(i, tau_us, x0[i], still, record=False)
        missing = [i for i, est in enumerate(self.estimates) if not est.aligned]
        if missing:
            raise RuntimeError(f"followers {missing}: no GNSS fix in the {PREROLL_S} s pre-roll to align on")

    # -- the run ---------------------------------------------------------------------------------
    def step(self, t_us: int, plant: FleetPlant) -> DisturbanceSample:
        """At an inner sample ``t_us`` (scenario time): read the sensors of every vehicle, update ``x_hat``; returns
        the plant's disturbance now (``FleetPlant.disturbance_now``), which its next step may hold."""
        if self._fused:
            return self._sense_fleet(t_us + self._preroll_us, plant.x, plant, record=True)
        a_ned = plant.derivative_now()[:, 3:6]
        x = plant.x
        for i in range(len(self.estimates)):
            self._sense(i, t_us + self.preroll_us, x[i], a_ned[i], record=True)
        return plant.disturbance_now()

    def _sense_fleet(self, tau_us: int, x: np.ndarray, plant: FleetPlant | None,
                     record: bool) -> DisturbanceSample | None:
        """One inner sample of every follower at sensor time ``tau_us`` (``plant`` None: held at ``x``), one
        compiled call (:func:`sense_fleet`) and, where it leaves something, :meth:`_finish`; the plant's
        disturbance now (None in the pre-roll)."""
        sensors = self.sensors
        baro, mag = tau_us % sensors.baro_us == 0, tau_us % sensors.mag_us == 0
        d = None
        if plant is None:
            u, prm, d_acc = self._held
            d_tau = d_wind = d_acc
        else:
            d = plant.disturbance_now()
            u, prm, d_acc, d_tau, d_wind = plant.u_applied, plant.prm, d.acc_ned, d.tau_b, d.wind_ned
        fixed = self._fixed_args
        args = (tau_us, plant is None, x, u, prm, d_acc, d_tau, d_wind) + fixed[0] + (baro, mag) + fixed[1] + (
            record,)
        left = sense_fleet(*args)
        if left < 0:  # an IMU's block of draws used up: the next blocks, then the sample
            sensors.draw_imu_normals()
            left = sense_fleet(*args)
        if left:
            for i, code in enumerate(self._codes.tolist()):
                if code != VEHICLE_DONE:
                    self._finish(i, code, tau_us, baro, mag, record)
        return d

    def _finish(self, i: int, code: int, tau_us: int, baro: bool, mag: bool, record: bool) -> None:
        """What :func:`sense_fleet` left of follower ``i``'s sample ``code`` at ``tau_us`` (a coast across a gap, the
        alignment): the fix delivered with it, the baro and mag samples the call took, the rest of
        :meth:`VehicleEstimate.feed`."""
        tau = tau_us * 1e-6
        fix = self._delivered(i, tau) if self._gnss_due[i] else None
        baro_m = float(self._aux[i, 0]) if baro else None
        mag_frd = self._aux[i, 1:4].copy() if mag else None
        accel, gyro = self._imu[i, 0:3], self._imu[i, 3:6]
        if code == IMU_GAP:  # the coast keeps the sample in the history: its own arrays
            accel, gyro = accel.copy(), gyro.copy()
        est = self.estimates[i]
        if code == VEHICLE_UNALIGNED:
            est.feed(tau_us, accel, gyro, fix, baro_m, mag_frd, record=record)
        else:
            est.estimator.imu_taken(code, tau, accel, gyro)
            est.fuse_and_output(tau, fix, baro_m, mag_frd, record)

    def _delivered(self, i: int, tau: float) -> GnssSample | None:
        """The first fix of follower ``i``'s ring when it is delivered by ``tau`` (s), taken off it; else None."""
        ring, (first, count) = self._pending[i], self._pending_at[i].tolist()
        if count == 0 or ring[first, 0] > tau + 1e-9:
            return None
        row = ring[first]
        self._pending_at[i] = (first + 1) % ring.shape[0], count - 1
        return GnssSample(float(row[2]), row[3:6].copy(), row[6:9].copy(), float(row[9]), float(row[10]),
                          float(row[11]))

    def _sense(self, i: int, tau_us: int, x: np.ndarray, a_ned: np.ndarray, record: bool) -> None:
        """One inner sample of follower ``i`` at sensor time ``tau_us``: read, feed."""
        r = self.sensors.read(i, tau_us, x, a_ned)
        est = self.estimates[i]
        est.feed(tau_us, r.accel, r.gyro, gnss_sample(r.fix), r.baro_m, r.mag, record=record)

    def summary(self) -> dict:
        """What ``report.json`` carries of the sensing: the profile, test-ratio maxima, rejections."""
        return {"profile": self.profile.name, "preroll_s": self.preroll_us * 1e-6, "align_s": ALIGN_S,
                "gyro_bias_walk": self.estimates[0].estimator.config.gyro_bias_walk,
                "test_ratio_max": {k: v.tolist() for k, v in self.ratio_max.items()},
                "rejected": {k: v.tolist() for k, v in self.rejected.items()}}
