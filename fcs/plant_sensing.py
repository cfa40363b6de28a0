"""heli-fcs flying on its sensors: ``HIL_SENSOR`` and ``HIL_GPS`` decoded into the onboard estimator.

With the ``ekf`` state source (``heli-fcs --state-source``; the default when the scenario's
``[sensors] profile`` is not ``truth``) the plant link (:class:`fcs.plant_link.PlantLink`) hands
every ``HIL_SENSOR`` and ``HIL_GPS`` of the world to a :class:`PlantEstimator`, and the state a
tick flies on is the estimate, not ``ODOMETRY`` (which stays the lockstep message and the truth
kept beside it, :attr:`fcs.plant_link.PlantSample.truth`). The estimator and its alignment are
:class:`fcs.control.sensing.VehicleEstimate`, the code the in-process runner runs.

The world sends per IMU sample (the inner rate) a ``HIL_GPS`` when a fix is delivered, then the
``HIL_SENSOR``, both stamped on the sensors' clock (it starts ``PREROLL_S`` before the lockstep's
t = 0; the world holds the vehicles meanwhile, sitl.world_hil). Decoded as PX4 does:

* ``HIL_SENSOR``: accel (m/s^2) and gyro (rad/s) every sample; the magnetometer (gauss) when
  ``fields_updated`` has bits 6-8; the baro altitude above home ``pressure_alt - home alt`` (m)
  when bit 11. Each ``HIL_SENSOR`` is one :meth:`VehicleEstimate.feed` with the fix that came
  just before it;
* ``HIL_GPS``: lat/lon 1e-7 deg, alt mm MSL -> NED around the fleet's home (flat earth,
  :mod:`heliform.geodesy`); vn/ve/vd cm/s; eph/epv cm; the time of validity is the stamp less the
  profile's GNSS latency (PX4's ``EKF2_GPS_DELAY``); HIL_GPS has no speed accuracy, the profile's
  velocity sigma stands in. A fix with ``fix_type`` < 3 is no fix.

A frame with a non-finite value, or stamped not after the last sample, is counted
(:attr:`PlantEstimator.rejected`) and dropped.
"""

from __future__ import annotations

import math

import numpy as np

from fcs.control.sensing import EstimationError, GnssSample, preroll_us, vehicle_estimate, warm_up_estimator
from heliform.geodesy import geodetic_to_ned
from heliform.hil import MSG_HIL_GPS, MSG_HIL_SENSOR, decode_hil_gps, decode_hil_sensor
from heliform.sensor_profiles import SensorProfile, load_sensor_profile

__all__ = ["STATE_SOURCES", "PlantEstimator", "attach_estimator", "gnss_frame", "sensor_frame"]

#: What a follower's controller flies on: ODOMETRY (the plant's exact state) or the onboard estimate.
STATE_SOURCES = ("truth", "ekf")
_MAG_BITS = 0x1C0
_ALT_BIT = 0x800


def attach_estimator(plant, fleet, source: str | None, inner_us: int, g: float, log) -> str:
    """Choose a vehicle's state source and, for ``ekf``, put a :class:`PlantEstimator` on its plant link.

    Parameters
    ----------
    plant : fcs.plant_link.PlantLink
        The vehicle's plant link (:attr:`~fcs.plant_link.PlantLink.sensing` is set for ``ekf``).
    fleet : heliform.fleet.Fleet
        The fleet (its scenario's ``[sensors] profile``, its home).
    source : {"truth", "ekf"} or None
        Asked for; None: ``ekf`` when the profile is not ``truth``, else ``truth``.
    inner_us : int
        IMU (inner-loop) period, us.
    g : float
        Gravity, m/s^2.
    log : callable
        ``log(text)``: the vehicle's log, told which source it flies on.

    Returns
    -------
    str
        The state source. ``ValueError`` for an unknown one, or ``ekf`` on a scenario without sensors
        (the world sends exact ``HIL_SENSOR`` values then, not a sensor model).
    """
    profile = load_sensor_profile(fleet.scenario.sensor_profile)
    source = source or ("truth" if profile.exact else "ekf")
    if source not in STATE_SOURCES:
        raise ValueError(f"state source {source!r}: expected one of {', '.join(STATE_SOURCES)}")
    if source == "ekf":
        if profile.exact:
            raise ValueError(f"state source ekf: scenario {fleet.scenario.name!r} has no sensors "
                             "([sensors] profile = 'truth'); the world sends exact HIL_SENSOR values only")
        plant.sensing = PlantEstimator(profile, inner_us, (fleet.home_lat_deg, fleet.home_lon_deg, fleet.home_alt_m), g)
        warm_up_estimator()  # compile (or load) the filter's kernels now, not at the first HIL_SENSOR
        log(f"state source ekf: flying on the onboard estimator ({profile.name} sensors)")
    elif not profile.exact:
        log(f"state source truth: flying on ODOMETRY, not on the {profile.name} sensors")
    return source


class PlantEstimator:
    """The onboard estimator of one vehicle, fed from its plant link's frames.

    Parameters
    ----------
    profile : SensorProfile
        The vehicle's sensor profile (the estimator's noise model, GNSS latency and speed accuracy).
    inner_us : int
        IMU period, us.
    home : (float, float, float)
        ``(lat deg, lon deg, alt m MSL)`` of NED's origin (the fleet's home).
    g : float
        Gravity, m/s^2.

    Attributes
    ----------
    vehicle : VehicleEstimate
    sensors, fixes, rejected : int
        HIL_SENSOR fed, HIL_GPS fixes taken, frames dropped.
    error : EstimationError
        The estimate against ``ODOMETRY`` (SITL's truth) at every state flown (:meth:`note_truth`).
    """

    def __init__(self, profile: SensorProfile, inner_us: int, home: tuple[float, float, float],
                 g: float = 9.81) -> None:
        self.profile = profile
        self.vehicle = vehicle_estimate(profile, inner_us, g=g)
        #: the sensors' clock at the lockstep's t = 0: innovations are recorded from there on, as in process
        self.preroll_us = preroll_us(inner_us)
        self.home = tuple(float(h) for h in home)
        self.latency_s = profile.gnss.latency_s
        self.sacc_mps = profile.gnss.velocity_sigma
        self.sensors = 0
        self.fixes = 0
        self.rejected = 0
        self._fix: GnssSample | None = None
        self._last_us = -1
        self.error = EstimationError()

    @property
    def aligned(self) -> bool:
        return self.vehicle.aligned

    @property
    def x_hat(self) -> np.ndarray:
        """The latest estimate ``[p, v, euler, omega_b]`` (12,)."""
        return self.vehicle.x_hat

    def note_truth(self, t_us: int, truth: np.ndarray) -> None:
        """The ``ODOMETRY`` state of ``t_us`` (lockstep clock), flown on the current estimate: into :attr:`error`."""
        self.error.add(t_us * 1e-6, self.vehicle.x_hat, truth)

    def summary(self) -> dict:
        """The estimator's counts, innovation gates and its error against ODOMETRY, JSON-ready."""
        v = self.vehicle
        return {"profile": self.profile.name, "sensors": self.sensors, "fixes": self.fixes, "rejected": self.rejected,
                "aligned": v.aligned, "test_ratio_max": dict(v.ratio_max), "innovations_rejected": dict(v.rejected),
                "error": self.error.summary()}

    def on_frame(self, msgid: int, payload: bytes) -> bool:
        """Take a ``HIL_SENSOR`` or ``HIL_GPS`` payload; False for any other id (not handled)."""
        if msgid == MSG_HIL_SENSOR:
            self._sensor(payload)
        elif msgid == MSG_HIL_GPS:
            self._gps(payload)
        else:
            return False
        return True

    def _sensor(self, payload: bytes) -> None:
        t_us, accel, gyro, mag, baro = sensor_frame(payload, self.home[2])
        values = accel.tolist() + gyro.tolist() + ([] if mag is None else mag.tolist())
        values += [] if baro is None else [baro]
        if t_us <= self._last_us or not all(map(math.isfinite, values)):  # scalar checks: a hot path
            self.rejected += 1
            return
        self._last_us = t_us
        fix, self._fix = self._fix, None
        self.vehicle.feed(t_us, accel, gyro, fix, baro, mag, record=t_us >= self.preroll_us)
        self.sensors += 1

    def _gps(self, payload: bytes) -> None:
        t_us, fix = gnss_frame(payload, self.home, self.latency_s, self.sacc_mps)
        if fix is None:
            return
        if t_us < self._last_us:
            self.rejected += 1
            return
        self._fix = fix
        self.fixes += 1


def sensor_frame(payload: bytes, home_alt_m: float) -> tuple[int, np.ndarray, np.ndarray, np.ndarray | None,
                                                               float | None]:
    """A ``HIL_SENSOR`` payload as the estimator takes it (module docstring).

    Returns
    -------
    t_us : int
        ``time_usec``, the sensors' clock, us.
    accel, gyro : (3,) ndarray
        Specific force m/s^2 and rate rad/s, body FRD.
    mag : (3,) ndarray or None
        Field, gauss, FRD; None unless ``fields_updated`` has bits 6-8.
    baro_m : float or None
        ``pressure_alt - home_alt_m``, m above home; None unless bit 11.
    """
    (t_us, ax, ay, az, gx, gy, gz, mx, my, mz, _p, _dp, alt, _temp, fields, _id) = decode_hil_sensor(payload)
    mag = np.array([mx, my, mz]) if fields & _MAG_BITS == _MAG_BITS else None
    baro = alt - home_alt_m if fields & _ALT_BIT else None
    return t_us, np.array([ax, ay, az]), np.array([gx, gy, gz]), mag, baro


def gnss_frame(payload: bytes, home: tuple[float, float, float], latency_s: float,
               sacc_mps: float) -> tuple[int, GnssSample | None]:
    """A ``HIL_GPS`` payload as the estimator takes it (module docstring): ``(time_usec, fix)``, the fix
    None when ``fix_type`` < 3; NED m around ``home`` ``(lat deg, lon deg, alt m MSL)``, valid
    ``latency_s`` before its stamp, speed accuracy ``sacc_mps``."""
    (t_us, lat, lon, alt, eph, epv, _vel, vn, ve, vd, _cog, fix_type, _sats, _id, _yaw) = decode_hil_gps(payload)
    if fix_type < 3:
        return t_us, None
    n, e, d = geodetic_to_ned(lat * 1e-7, lon * 1e-7, alt * 1e-3, *home)
    return t_us, GnssSample(t_us * 1e-6 - latency_s, np.array([n, e, d]), np.array([vn, ve, vd]) * 0.01,
                            eph * 0.01, epv * 0.01, sacc_mps)
