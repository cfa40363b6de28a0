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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcs.control.sensing import ALIGN_S, RATIO_GROUPS, GnssSample, VehicleEstimate, vehicle_estimate
from heliform.sensor_profiles import PREROLL_S, SensorProfile, load_sensor_profile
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


@dataclass
class FleetSensing:
    """Sensors and estimators of every follower, and what they recorded.

    Attributes
    ----------
    sensors : FleetSensors
        World side.
    estimates : list of VehicleEstimate
        Controller side, one per follower.
    x_hat : (N, 12) ndarray
        The estimates the controllers read, ``[p, v, euler, omega_b]``; held between inner samples.
    inner_us : int
        IMU (inner-loop) period, us.
    """

    sensors: FleetSensors
    estimates: list[VehicleEstimate]
    x_hat: np.ndarray
    inner_us: int

    @classmethod
    def build(cls, profile: SensorProfile | str, n: int, seed: int, inner_us: int, g: float = 9.81) -> FleetSensing:
        """Sensors and estimators for ``n`` followers, IMU at the inner period ``inner_us``."""
        if isinstance(profile, str):
            profile = load_sensor_profile(profile)
        sensors = FleetSensors(profile, range(n), seed, inner_us, g=g)
        return cls(sensors, [vehicle_estimate(profile, inner_us, g=g) for _ in range(n)], np.zeros((n, 12)), inner_us)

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
            for i in range(len(self.estimates)):
                self._sense(i, tau_us, x0[i], still, record=False)
        missing = [i for i, est in enumerate(self.estimates) if not est.aligned]
        if missing:
            raise RuntimeError(f"followers {missing}: no GNSS fix in the {PREROLL_S} s pre-roll to align on")

    # -- the run ---------------------------------------------------------------------------------
    def step(self, t_us: int, plant: FleetPlant) -> None:
        """At an inner sample ``t_us`` (scenario time): read the sensors of every vehicle, update ``x_hat``."""
        a_ned = plant.derivative_now()[:, 3:6]
        x = plant.x
        for i in range(len(self.estimates)):
            self._sense(i, t_us + self.preroll_us, x[i], a_ned[i], record=True)

    def _sense(self, i: int, tau_us: int, x: np.ndarray, a_ned: np.ndarray, record: bool) -> None:
        """One inner sample of follower ``i`` at sensor time ``tau_us``: read, feed."""
        r = self.sensors.read(i, tau_us, x, a_ned)
        est = self.estimates[i]
        est.feed(tau_us, r.accel, r.gyro, gnss_sample(r.fix), r.baro_m, r.mag, record=record)
        self.x_hat[i] = est.x_hat

    def summary(self) -> dict:
        """What ``report.json`` carries of the sensing: the profile, test-ratio maxima, rejections."""
        return {"profile": self.profile.name, "preroll_s": self.preroll_us * 1e-6, "align_s": ALIGN_S,
                "gyro_bias_walk": self.estimates[0].estimator.config.gyro_bias_walk,
                "test_ratio_max": {k: v.tolist() for k, v in self.ratio_max.items()},
                "rejected": {k: v.tolist() for k, v in self.rejected.items()}}
