"""Seeded sensor models of one vehicle: IMU, GNSS, barometer, magnetometer.

The world samples what a vehicle's sensors read from the plant's exact state
``x = [p_ned(3), v_ned(3), euler_rad(3), omega_b(3)]`` (``sitl.model``) and the true acceleration
``a_ned``. The figures come from a :class:`heliform.sensor_profiles.SensorProfile`; the profile
``truth`` reads exact values (today's ODOMETRY). Every sensor draws from its own random stream
spawned from the vehicle's seed, so the same seed gives the same samples whichever sensors are
sampled, and in what order.

Conventions: NED world, FRD body, SI units, magnetic field in gauss; the specific force is
``f_b = R^T (a_ned - g e3)`` as ``sitl.hil_link.specific_force_body`` derives it.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from heliform.geodesy import ned_to_geodetic
from heliform.jit import kernel
from heliform.kinematics import rotation
from heliform.sensor_profiles import PREROLL_S, SENSOR_STREAM, SensorProfile
from sitl.gnss_model import (
    DROP_BLOCK,
    G_K,
    GNSS_BLOCK,
    fill_block,
    fix_due,
    gnss_draws_short,
    gnss_row,
    gnss_take,
    gnss_width,
    in_scheduled_outage,
)

__all__ = ["FleetSensors", "GnssFix", "SensorReading", "SensorSuite", "sensor_seed"]


@dataclass(frozen=True)
class GnssFix:
    """One GNSS solution.

    Attributes
    ----------
    t_valid_s : float
        Time of validity (when the position was true), s.
    t_arrival_s : float
        When the fix is delivered (``t_valid_s + latency``), s.
    p_ned : (3,) ndarray
        Position, m, NED from home.
    v_ned : (3,) ndarray
        Velocity, m/s, NED.
    fix_type : int
        MAVLink GPS_FIX_TYPE (3 = 3D, 6 = RTK fixed).
    eph_m, epv_m : float
        Horizontal and vertical position accuracy (1 sigma), m.
    sacc_mps : float
        Speed accuracy (1 sigma), m/s.
    satellites : int
        Satellites used.
    """

    t_valid_s: float
    t_arrival_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    fix_type: int
    eph_m: float
    epv_m: float
    sacc_mps: float
    satellites: int

    def geodetic(self, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> tuple[float, float, float]:
        """``(lat deg, lon deg, alt m MSL)`` of the position, flat earth around the home (heliform.geodesy)."""
        return ned_to_geodetic(self.p_ned, home_lat_deg, home_lon_deg, home_alt_m)


#: Standard normals one IMU sample draws from its stream, in this order: gyro bias walk (3),
#: accel bias walk (3), white noise of the accelerometer (3) and of the gyro (3).
IMU_DRAWS = 12
#: IMU samples whose draws are taken from the stream at once (the same numbers, in the same
#: order, as one draw per sample: numpy's Generator fills an array element by element).
IMU_BLOCK = 256

#: Baro and magnetometer samples whose draws are taken from their streams at once (the same numbers, in the
#: same order, as one draw at a time; a baro sample takes one or two, a magnetometer sample three).
AUX_BLOCK = 128
# The baro's and magnetometer's row (:func:`baro_sample`, :func:`mag_sample`): the baro's lag time constant (s),
# drift walk (m/sqrt(s)) and noise (m), its lagged altitude (m, nan: none yet), drift (m) and last sample time
# (s, nan: none); the hard iron (3, gauss), the earth field (3, gauss NED) and the magnetometer's noise (gauss).
(A_BARO_TAU, A_BARO_WALK, A_BARO_NOISE, A_BARO_H, A_BARO_DRIFT, A_BARO_LAST, A_HARD_IRON, A_EARTH, A_MAG_NOISE,
 N_AUX) = 0, 1, 2, 3, 4, 5, 6, 9, 12, 13

# Packed IMU figures of :func:`imu_sample` (from :class:`heliform.sensor_profiles.ImuProfile`).
(I_GYRO_NOISE, I_GYRO_WALK, I_GYRO_RANGE, I_ACCEL_NOISE, I_ACCEL_WALK, I_ACCEL_RANGE, I_VIB_ACCEL, I_VIB_GYRO,
 I_ROTOR_HZ, I_G, I_DT, N_IMU) = range(12)
# One IMU's state in a row: the packed figures (N_IMU), true gyro and accel biases, scale errors, tone phases.
S_GYRO_BIAS, S_ACCEL_BIAS, S_GYRO_SCALE, S_ACCEL_SCALE, S_PHASE, N_IMU_STATE = N_IMU, 15, 18, 21, 24, 30
# A vehicle's row of FleetSensors.world: its IMU state, GNSS watch, baro and magnetometer row, the baro's, GNSS's
# and dropout's blocks of draws, and the GNSS receiver's row (its width varies with the outages: last).
W_IMU, W_WATCH = 0, N_IMU_STATE
W_AUX = W_WATCH + 2
W_BARO_DRAWS = W_AUX + N_AUX
W_GNSS_DRAWS = W_BARO_DRAWS + 2 * AUX_BLOCK
W_DROP = W_GNSS_DRAWS + GNSS_BLOCK
W_GNSS = W_DROP + DROP_BLOCK


@kernel
def imu_sample(t_s, x, a_ned, prm, normals, gyro_bias, accel_bias, gyro_scale, accel_scale, phase, R, out) -> None:
    """One IMU sample, body FRD: accelerometer and gyro with noise, bias walk, scale, tone, range.

    Parameters
    ----------
    t_s : float
        Sample time, s.
    x : (12,) float
        True state.
    a_ned : (3,) float
        True acceleration, m/s^2, NED.
    prm : (N_IMU,) float
        Packed figures (``I_*``); ``I_DT`` the sample period, s.
    normals : (IMU_DRAWS,) float
        This sample's standard normals, in the order of :data:`IMU_DRAWS`.
    gyro_bias, accel_bias : (3,) float
        True biases, rad/s and m/s^2; advanced by one walk step in place (before the sample,
        so sample k carries the bias of step k).
    gyro_scale, accel_scale : (3,) float
        Scale-factor errors, 1.
    phase : (6,) float
        Tone phases of accel x, y, z and gyro x, y, z, rad.
    R : (3, 3) float
        Scratch for the body -> NED rotation.
    out : (6,) float
        Receives ``accel_frd`` (m/s^2) then ``gyro_frd`` (rad/s).
    """
    rotation(x[6], x[7], x[8], R)
    f0 = a_ned[0]
    f1 = a_ned[1]
    f2 = a_ned[2] - prm[I_G]
    sqrt_dt = math.sqrt(prm[I_DT])
    arg = 2.0 * math.pi * prm[I_ROTOR_HZ] * t_s
    tone = prm[I_ROTOR_HZ] > 0.0
    for i in range(3):
        gyro_bias[i] += prm[I_GYRO_WALK] * sqrt_dt * normals[i]
        accel_bias[i] += prm[I_ACCEL_WALK] * sqrt_dt * normals[3 + i]
    for i in range(3):
        f = R[0, i] * f0 + R[1, i] * f1 + R[2, i] * f2  # R^T (a - g e3)
        accel = (1.0 + accel_scale[i]) * f + accel_bias[i] + prm[I_ACCEL_NOISE] * (normals[6 + i] / sqrt_dt)
        gyro = (1.0 + gyro_scale[i]) * x[9 + i] + gyro_bias[i] + prm[I_GYRO_NOISE] * (normals[9 + i] / sqrt_dt)
        if tone:
            accel += prm[I_VIB_ACCEL] * math.sin(arg + phase[i])
            gyro += prm[I_VIB_GYRO] * math.sin(arg + phase[3 + i])
        r = prm[I_ACCEL_RANGE]
        if r > 0.0:
            accel = -r if accel < -r else (r if accel > r else accel)
        r = prm[I_GYRO_RANGE]
        if r > 0.0:
            gyro = -r if gyro < -r else (r if gyro > r else gyro)
        out[i] = accel
        out[3 + i] = gyro


@kernel
def baro_sample(t_s, x, aux, normals, nxt):
    """The barometric altitude above home at ``t_s`` (s), m: ``-z`` of the true state ``x`` (12,) through a
    first-order lag, plus a random-walk drift and white noise (``SensorSuite.baro``).

    ``aux`` is the row of :data:`N_AUX` figures and state (updated); the draws are ``normals[nxt[0]:]``, one for
    the first sample and two (drift, noise) for each after it, and ``nxt[0]`` advances past them.
    """
    h = -x[2]
    k = nxt[0]
    if math.isnan(aux[A_BARO_H]) or math.isnan(aux[A_BARO_LAST]):
        aux[A_BARO_H] = h
    else:
        dt = max(0.0, t_s - aux[A_BARO_LAST])
        a = math.exp(-dt / aux[A_BARO_TAU]) if aux[A_BARO_TAU] > 0.0 else 0.0
        aux[A_BARO_H] = a * aux[A_BARO_H] + (1.0 - a) * h
        aux[A_BARO_DRIFT] += aux[A_BARO_WALK] * math.sqrt(dt) * normals[k]
        k += 1
    aux[A_BARO_LAST] = t_s
    value = aux[A_BARO_H] + aux[A_BARO_DRIFT] + aux[A_BARO_NOISE] * normals[k]
    nxt[0] = k + 1
    return value


@kernel
def mag_sample(x, aux, normals, nxt, out):
    """The magnetic field, gauss, body FRD, into ``out`` (3,): ``R^T m_ned`` of the true state ``x`` (12,) plus the
    hard iron and white noise (``SensorSuite.mag``); the draws are ``normals[nxt[1]]`` (3,), and ``nxt[1]``
    advances."""
    R = np.empty((3, 3))
    rotation(x[6], x[7], x[8], R)
    k = nxt[1]
    e0, e1, e2 = aux[A_EARTH], aux[A_EARTH + 1], aux[A_EARTH + 2]
    for i in range(3):
        m = R[0, i] * e0 + R[1, i] * e1 + R[2, i] * e2
        out[i] = m + aux[A_HARD_IRON + i] + aux[A_MAG_NOISE] * normals[k, i]
    nxt[1] = k + 1


class SensorSuite:
    """The sensors of one vehicle.

    Parameters
    ----------
    profile : SensorProfile
        Figures (``heliform.sensor_profiles.load_sensor_profile``).
    seed : int
        Vehicle seed; same seed, same samples.
    dt_s : float
        IMU sample period, s (the period of :meth:`imu` calls).
    rotor_hz : float, optional
        Rotor frequency of the vibration tone, Hz; the profile's ``imu.rotor_hz`` when None.
    outages : sequence of (float, float), optional
        Extra scheduled GNSS outages ``(start_s, end_s)`` added to the profile's.
    g : float
        Gravity, m/s^2.
    storage : tuple of ndarray, optional
        Where the IMU's and the GNSS's state live (:class:`FleetSensors` passes rows of its arrays):
        the IMU state ``(N_IMU_STATE,)`` (``S_*``: the packed figures, biases, scale errors, tone phases),
        the block of draws ``(IMU_BLOCK, IMU_DRAWS)``, the index of the next draw ``(1,)`` int64, the
        GNSS watch ``(2,)`` (:meth:`gnss`), the baro's and magnetometer's row ``(N_AUX,)`` (``A_*``), their
        blocks of draws ``(AUX_BLOCK * 2,)`` and ``(AUX_BLOCK, 3)``, the indices of the next draws of those
        and of the GNSS's two blocks ``(4,)`` int64, the GNSS receiver's row ``(gnss_width(outages),)`` and
        its blocks ``(GNSS_BLOCK,)`` and ``(DROP_BLOCK,)`` (``sitl.gnss_model``); arrays of its own when None.

    Attributes
    ----------
    gyro_bias, accel_bias : (3,) ndarray
        The current true IMU biases (rad/s, m/s^2), for tests and logs.
    hard_iron : (3,) ndarray
        The vehicle's magnetometer offset, gauss.
    """

    def __init__(self, profile: SensorProfile, seed: int, dt_s: float, rotor_hz: float | None = None,
                 outages: tuple[tuple[float, float], ...] | list[tuple[float, float]] = (), g: float = 9.81,
                 storage: tuple[np.ndarray, ...] | None = None) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s = {dt_s}: must be > 0")
        self.profile = profile
        self.dt_s = float(dt_s)
        self.g = float(g)
        streams = np.random.SeedSequence(seed).spawn(6)
        self._rng_imu, self._rng_gnss, self._rng_baro, self._rng_mag, self._rng_turn_on, self._rng_dropout = (
            np.random.default_rng(s) for s in streams
        )
        imu, mag = profile.imu, profile.mag
        exact = profile.exact
        turn_on = self._rng_turn_on.standard_normal(15) * (0.0 if exact else 1.0)
        # the IMU's state in one row (S_*), which a fleet's kernel reads as a row of FleetSensors' arrays
        all_outages = tuple(profile.gnss.outages) + tuple((float(a), float(b)) for a, b in outages)
        (state, self._imu_normals, self._imu_next, self._gnss_watch, self._aux, self._baro_normals,
         self._mag_normals, self._aux_next, self._gnss, self._gnss_normals, self._drop_uniforms) = storage or (
            np.zeros(N_IMU_STATE), np.zeros((IMU_BLOCK, IMU_DRAWS)), np.zeros(1, dtype=np.int64), np.zeros(2),
            np.zeros(N_AUX), np.zeros(2 * AUX_BLOCK), np.zeros((AUX_BLOCK, 3)), np.zeros(4, dtype=np.int64),
            np.zeros(gnss_width(len(all_outages))), np.zeros(GNSS_BLOCK), np.zeros(DROP_BLOCK))
        self._imu_state = state
        self._imu_prm = state[0:N_IMU]
        self.gyro_bias, self.accel_bias = state[S_GYRO_BIAS:S_GYRO_BIAS + 3], state[S_ACCEL_BIAS:S_ACCEL_BIAS + 3]
        self.gyro_scale, self.accel_scale = state[S_GYRO_SCALE:S_GYRO_SCALE + 3], state[S_ACCEL_SCALE:S_ACCEL_SCALE + 3]
        self._phase = state[S_PHASE:S_PHASE + 6]
        self.gyro_bias[:] = imu.gyro_bias_sigma * turn_on[0:3]
        self.accel_bias[:] = imu.accel_bias_sigma * turn_on[3:6]
        self.gyro_scale[:] = imu.gyro_scale_sigma * turn_on[6:9]
        self.accel_scale[:] = imu.accel_scale_sigma * turn_on[9:12]
        self.hard_iron = self._aux[A_HARD_IRON:A_HARD_IRON + 3]
        self.hard_iron[:] = mag.hard_iron_sigma * turn_on[12:15]
        self.rotor_hz = imu.rotor_hz if rotor_hz is None else float(rotor_hz)
        self._phase[:] = self._rng_turn_on.uniform(0.0, 2.0 * math.pi, 6)
        self._imu_prm[[I_GYRO_NOISE, I_GYRO_WALK, I_GYRO_RANGE, I_ACCEL_NOISE, I_ACCEL_WALK, I_ACCEL_RANGE,
                       I_VIB_ACCEL, I_VIB_GYRO, I_ROTOR_HZ, I_G, I_DT]] = (
            imu.gyro_noise_density, imu.gyro_bias_walk, imu.gyro_range, imu.accel_noise_density,
            imu.accel_bias_walk, imu.accel_range, imu.vibration_accel, imu.vibration_gyro, self.rotor_hz,
            self.g, self.dt_s)
        self._imu_next[0] = IMU_BLOCK  # no draws yet
        self.earth_field = np.array(mag.earth_field, dtype=float)
        baro = profile.baro
        self._aux[[A_BARO_TAU, A_BARO_WALK, A_BARO_NOISE, A_BARO_H, A_BARO_DRIFT, A_BARO_LAST, A_MAG_NOISE]] = (
            baro.tau_s, baro.drift_walk, baro.noise_sigma, math.nan, 0.0, math.nan, mag.noise_sigma)
        self._aux[A_EARTH:A_EARTH + 3] = self.earth_field
        self._aux_next[:] = (2 * AUX_BLOCK, AUX_BLOCK, GNSS_BLOCK, DROP_BLOCK)  # no draws yet
        self._R = np.zeros((3, 3))
        self.outages = all_outages
        gnss_row(profile.gnss, all_outages, self._gnss)
        self._gnss_watch[:] = (-1e-9, math.inf)  # as gnss() leaves it (the fix 0 is due at once)
        self._fix_out = np.zeros(11)
        self._gnss_pending: deque[GnssFix] = deque()

    # -- IMU -------------------------------------------------------------------------------------
    def imu(self, t_s: float, x: np.ndarray, a_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Accelerometer and gyro, body FRD; call once per ``dt_s``.

        Parameters
        ----------
        t_s : float
            Sample time, s.
        x : (12,) float
            True state.
        a_ned : (3,) float
            True acceleration, m/s^2, NED.

        Returns
        -------
        accel_frd : (3,) ndarray
            Specific force, m/s^2.
        gyro_frd : (3,) ndarray
            Angular rate, rad/s.
        """
        if self.profile.exact:
            R = self._R
            rotation(float(x[6]), float(x[7]), float(x[8]), R)
            return R.T @ np.array([a_ned[0], a_ned[1], a_ned[2] - self.g]), np.array(x[9:12], dtype=float)
        self.draw_imu_normals()
        out = np.empty(6)
        k = int(self._imu_next[0])
        imu_sample(float(t_s), x, a_ned, self._imu_prm, self._imu_normals[k], self.gyro_bias,
                   self.accel_bias, self.gyro_scale, self.accel_scale, self._phase, self._R, out)
        self._imu_next[0] = k + 1
        return out[0:3], out[3:6]

    def draw_imu_normals(self) -> None:
        """The next :data:`IMU_BLOCK` samples' draws from the IMU's stream, when the last block is used up."""
        if self._imu_next[0] == IMU_BLOCK:
            self._rng_imu.standard_normal((IMU_BLOCK, IMU_DRAWS), out=self._imu_normals)
            self._imu_next[0] = 0

    # -- GNSS ------------------------------------------------------------------------------------
    def gnss(self, t_s: float, x: np.ndarray) -> GnssFix | None:
        """The GNSS fix delivered at ``t_s``, or None when none is due (or in an outage).

        Call every step with the true state at ``t_s``: a fix is sampled from it when one is
        valid (every ``1 / rate_hz``, :meth:`take_fix`) and delivered ``latency_s`` later.
        """
        taken = self.take_fix(t_s, x)
        if taken is not None:
            self._gnss_pending.append(taken)
        fix = None
        if self._gnss_pending and self._gnss_pending[0].t_arrival_s <= t_s + 1e-9:
            fix = self._gnss_pending.popleft()
        self._gnss_watch[1] = self._gnss_pending[0].t_arrival_s if self._gnss_pending else math.inf
        return fix

    def take_fix(self, t_s: float, x: np.ndarray) -> GnssFix | None:
        """The fix valid at ``t_s`` when one is due (every ``1 / rate_hz``; None otherwise, or in an outage), of the
        true state ``x`` at ``t_s`` (:func:`sitl.gnss_model.gnss_take`; the profile ``truth``: exact); its delivery
        at ``t_arrival_s`` is the caller's (:meth:`gnss` queues it). ``gnss_watch[0]`` holds the time of the next
        (less 1e-9 s): nothing is due before it."""
        gnss, g = self.profile.gnss, self._gnss
        fix = None
        if t_s >= self._gnss_watch[0]:
            if self.profile.exact:
                if fix_due(float(t_s), g) and not in_scheduled_outage(float(t_s), g):
                    p, v = np.array(x[0:3], dtype=float), np.array(x[3:6], dtype=float)
                    fix = GnssFix(t_s, t_s, p, v, gnss.fix_type, 0.0, 0.0, 0.0, gnss.satellites)
            else:
                self.draw_gnss_draws()
                o = self._fix_out
                if gnss_take(float(t_s), np.ascontiguousarray(x, dtype=float), g, self._gnss_normals,
                             self._drop_uniforms, self._aux_next, o):
                    fix = GnssFix(float(o[0]), float(o[1]), o[2:5].copy(), o[5:8].copy(), gnss.fix_type,
                                  float(o[8]), float(o[9]), float(o[10]), gnss.satellites)
        self._gnss_watch[0] = g[G_K] / gnss.rate_hz - 1e-9
        return fix

    def draw_gnss_draws(self) -> None:
        """The GNSS's blocks refilled (the unused draws first) where fewer than a fix may take are left."""
        nxt = self._aux_next
        if gnss_draws_short(self._gnss, self._gnss_normals, self._drop_uniforms, nxt):
            fill_block(self._gnss_normals, int(nxt[2]), self._rng_gnss.standard_normal)
            fill_block(self._drop_uniforms, int(nxt[3]), self._rng_dropout.random)
            nxt[2:4] = 0

    # -- barometer and magnetometer --------------------------------------------------------------
    def baro(self, t_s: float, x: np.ndarray) -> float:
        """Barometric altitude above home, m (``-z`` with lag, drift and noise; :func:`baro_sample`)."""
        if self.profile.exact:
            return -float(x[2])
        self.draw_aux_normals()
        return baro_sample(float(t_s), x, self._aux, self._baro_normals, self._aux_next)

    def mag(self, t_s: float, x: np.ndarray) -> np.ndarray:
        """Magnetic field, gauss, body FRD (``R^T m_ned`` plus hard iron and noise; :func:`mag_sample`)."""
        if self.profile.exact:
            R = self._R
            rotation(float(x[6]), float(x[7]), float(x[8]), R)
            return R.T @ self.earth_field
        self.draw_aux_normals()
        out = np.empty(3)
        mag_sample(x, self._aux, self._mag_normals, self._aux_next, out)
        return out

    def draw_aux_normals(self) -> None:
        """The baro's and magnetometer's next draws from their streams where fewer than a sample's are left: the
        baro's unused draws move to the front of its block and the rest is filled, so the stream's order holds."""
        baro_next, mag_next = int(self._aux_next[0]), int(self._aux_next[1])
        if baro_next > self._baro_normals.shape[0] - 2:
            fill_block(self._baro_normals, baro_next, self._rng_baro.standard_normal)
            self._aux_next[0] = 0
        if mag_next == self._mag_normals.shape[0]:
            self._rng_mag.standard_normal(self._mag_normals.shape, out=self._mag_normals)
            self._aux_next[1] = 0


def sensor_seed(seed: int, index: int) -> int:
    """The sensor seed of follower ``index`` (0-based) in a run of seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), SENSOR_STREAM, int(index)]).generate_state(1)[0])


@dataclass(frozen=True)
class SensorReading:
    """What one vehicle's sensors deliver at one IMU sample.

    Attributes
    ----------
    accel, gyro : (3,) ndarray
        Specific force m/s^2 and rate rad/s, body FRD.
    fix : GnssFix or None
        The GNSS fix delivered at this sample.
    baro_m : float or None
        Barometric altitude above home, m, on the baro's own period.
    mag : (3,) ndarray or None
        Magnetic field, gauss, FRD, on the magnetometer's own period.
    """

    accel: np.ndarray
    gyro: np.ndarray
    fix: GnssFix | None
    baro_m: float | None
    mag: np.ndarray | None


def _period_us(rate_hz: float, inner_us: int, what: str) -> int:
    """A sensor period rounded to whole IMU periods (at least one), us."""
    if rate_hz <= 0.0:
        raise ValueError(f"{what} rate {rate_hz} Hz: must be > 0")
    return max(1, round(1e6 / rate_hz / inner_us)) * inner_us


class FleetSensors:
    """The sensors of a fleet's followers on the sensors' clock (it starts ``PREROLL_S`` before t = 0).

    The in-process runner and the world (``sitl.world_hil``) read them the same way: one
    :meth:`read` per vehicle and IMU sample, in the pre-roll with the vehicle held at its start
    state and zero acceleration. Scheduled GNSS outages are given in scenario time and shifted by
    the pre-roll.

    Parameters
    ----------
    profile : SensorProfile
        Not ``exact``.
    indices : sequence of int
        The followers' indices (0-based; system id - 1), in row order: a world that simulates
        some of a fleet's vehicles gives each the seed it has in any other split.
    seed : int
        The run's seed.
    inner_us : int
        IMU period (the followers' inner loop), us.
    g : float
        Gravity, m/s^2.

    Attributes
    ----------
    suites : list of SensorSuite
    preroll_us, baro_us, mag_us : int
        Pre-roll, baro and magnetometer periods, us (whole IMU periods).
    world, imu_normals, mag_normals, counts : ndarray
        The suites' state (:class:`SensorSuite`'s ``storage``), a row each, for a kernel that samples every
        vehicle at once: ``world (N, W_GNSS + gnss_width(outages))`` holds a vehicle's IMU state, GNSS watch, baro
        and magnetometer row, the baro's, GNSS's and dropout's blocks of draws and the GNSS receiver's row side by
        side (``W_*``); ``(N, IMU_BLOCK, IMU_DRAWS)`` and ``(N, AUX_BLOCK, 3)`` the IMU's and magnetometer's
        blocks; ``counts (N, 5)`` int64 the next draw of the IMU, baro, magnetometer, GNSS and dropout blocks.
    imu_state, gnss_watch, aux, baro_normals, gnss_normals, drop_uniforms, gnss, imu_next, aux_next : ndarray
        Views of those, per part: ``(N, N_IMU_STATE)``, ``(N, 2)``, ``(N, N_AUX)``, ``(N, 2 AUX_BLOCK)``,
        ``(N, GNSS_BLOCK)``, ``(N, DROP_BLOCK)``, ``(N, gnss_width(outages))``, ``(N,)`` and ``(N, 4)``.
    """

    def __init__(self, profile: SensorProfile, indices, seed: int, inner_us: int, g: float = 9.81) -> None:
        self.inner_us = int(inner_us)
        self.preroll_us = round(PREROLL_S * 1e6 / inner_us) * inner_us
        shift = self.preroll_us * 1e-6
        gnss = dataclasses.replace(profile.gnss, outages=tuple((a + shift, b + shift) for a, b in profile.gnss.outages))
        self.profile = dataclasses.replace(profile, gnss=gnss)
        self.baro_us = _period_us(profile.baro.rate_hz, inner_us, "baro")
        self.mag_us = _period_us(profile.mag.rate_hz, inner_us, "mag")
        n = len(indices)
        self.world = np.zeros((n, W_GNSS + gnss_width(len(gnss.outages))))
        self.imu_normals, self.mag_normals = np.zeros((n, IMU_BLOCK, IMU_DRAWS)), np.zeros((n, AUX_BLOCK, 3))
        self.counts = np.zeros((n, 5), dtype=np.int64)
        w = self.world
        self.imu_state, self.gnss_watch = w[:, W_IMU:W_IMU + N_IMU_STATE], w[:, W_WATCH:W_WATCH + 2]
        self.aux, self.baro_normals = w[:, W_AUX:W_AUX + N_AUX], w[:, W_BARO_DRAWS:W_BARO_DRAWS + 2 * AUX_BLOCK]
        self.gnss_normals, self.drop_uniforms = w[:, W_GNSS_DRAWS:W_GNSS_DRAWS + GNSS_BLOCK], w[:, W_DROP:W_GNSS]
        self.gnss, self.imu_next, self.aux_next = w[:, W_GNSS:], self.counts[:, 0], self.counts[:, 1:5]
        self.suites = [SensorSuite(self.profile, sensor_seed(seed, i), inner_us * 1e-6, g=g, storage=(
            self.imu_state[r], self.imu_normals[r], self.counts[r, 0:1], self.gnss_watch[r], self.aux[r],
            self.baro_normals[r], self.mag_normals[r], self.aux_next[r], self.gnss[r], self.gnss_normals[r],
            self.drop_uniforms[r])) for r, i in enumerate(indices)]

    def draw_imu_normals(self) -> None:
        """Every suite's next block of IMU draws where its last is used up (:meth:`SensorSuite.draw_imu_normals`),
        and of baro, magnetometer and GNSS draws where fewer than a sample's are left (``draw_aux_normals``,
        ``draw_gnss_draws``)."""
        for suite in self.suites:
            suite.draw_imu_normals()
            suite.draw_aux_normals()
            suite.draw_gnss_draws()

    def read(self, row: int, tau_us: int, x: np.ndarray, a_ned: np.ndarray) -> SensorReading:
        """The sensors of vehicle ``row`` at the IMU sample ``tau_us`` (sensors' clock) of true state ``x (12,)``
        and true acceleration ``a_ned (3,)``."""
        suite = self.suites[row]
        tau = tau_us * 1e-6
        accel, gyro = suite.imu(tau, x, a_ned)
        fix = suite.gnss(tau, x)
        baro = suite.baro(tau, x) if tau_us % self.baro_us == 0 else None
        mag = suite.mag(tau, x) if tau_us % self.mag_us == 0 else None
        return SensorReading(accel, gyro, fix, baro, mag)
