"""The onboard ESKF (fcs/control/estimator.py) on sensors from sitl/sensors.py, truth generated analytically.

The synthetic trajectory is a climbing circle flown banked and pitching (radius 20 m, 5 m/s, climb
0.5 m/s), with roll and pitch oscillating on top, so that the attitude and both biases are
observable. Each simulated test runs a few seconds of python.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from fcs.control import imu_rate as ir
from fcs.control.eskf_book import history_capacity
from fcs.control.eskf_math import N_ERR, process_noise, transition_matrix
from fcs.control.estimator import Estimator, EstimatorConfig, align_attitude
from fcs.control.sensing import estimator_config
from heliform import jit
from heliform.kinematics import rotation
from heliform.sensor_profiles import SensorProfile, load_sensor_profile
from sitl.sensors import SensorSuite

RADIUS, OMEGA, CLIMB, Z0 = 20.0, 0.25, -0.5, -10.0


def truth(t: float) -> tuple[np.ndarray, np.ndarray]:
    """State ``x`` (12) and acceleration ``a_ned`` (3) of the trajectory at ``t``."""
    c, s = math.cos(OMEGA * t), math.sin(OMEGA * t)
    phi0 = math.atan(RADIUS * OMEGA * OMEGA / 9.81)  # coordinated bank
    phi, theta, psi = phi0 + 0.1 * math.sin(0.8 * t), 0.05 * math.sin(0.6 * t) - 0.03, OMEGA * t + 0.5 * math.pi
    dphi, dtheta, dpsi = 0.08 * math.cos(0.8 * t), 0.03 * math.cos(0.6 * t), OMEGA
    omega = [dphi - dpsi * math.sin(theta),
             dtheta * math.cos(phi) + dpsi * math.sin(phi) * math.cos(theta),
             -dtheta * math.sin(phi) + dpsi * math.cos(phi) * math.cos(theta)]
    x = [RADIUS * c, RADIUS * s, Z0 + CLIMB * t, -RADIUS * OMEGA * s, RADIUS * OMEGA * c, CLIMB, phi, theta, psi]
    a = np.array([-RADIUS * OMEGA ** 2 * c, -RADIUS * OMEGA ** 2 * s, 0.0])
    return np.array(x + omega), a


def clean(profile: SensorProfile) -> SensorProfile:
    """The profile without the errors the filter does not model (scale, vibration, Markov); hard iron is a state."""
    imu = dataclasses.replace(profile.imu, gyro_scale_sigma=0.0, accel_scale_sigma=0.0, vibration_accel=0.0,
                              vibration_gyro=0.0)
    gnss = dataclasses.replace(profile.gnss, horizontal_markov_sigma=0.0, vertical_markov_sigma=0.0)
    return dataclasses.replace(profile, imu=imu, gnss=gnss)


def attitude_error(x: np.ndarray, est: Estimator) -> np.ndarray:
    """Local attitude error ``dtheta`` with ``R_true = R_est Exp(dtheta)``, rad."""
    Rt, Re = np.zeros((3, 3)), np.zeros((3, 3))
    rotation(x[6], x[7], x[8], Rt)
    e = est.state()
    rotation(e[6], e[7], e[8], Re)
    d = Re.T @ Rt
    return 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])


def run(profile: SensorProfile, seed: int, duration_s: float, dt: float = 0.004, outages=(),
        on_step=None, use_t_valid: bool = True, log_every: int = 25, **config):
    """Fly the trajectory; return the log ``[(t, error(18), P)]``, the estimator and the sensors.

    ``config`` overrides fields of the estimator's configuration.
    """
    sensors = SensorSuite(profile, seed, dt, outages=outages)
    est = Estimator(estimator_config(profile, **config))
    c = est.config
    sigmas = np.array([c.init_pos_sigma] * 3 + [c.init_vel_sigma] * 3 + [c.init_tilt_sigma] * 2 + [c.init_yaw_sigma])
    x0, _ = truth(0.0)
    e0 = np.random.default_rng(seed + 1000).standard_normal(9) * sigmas  # initial error drawn from P0
    est.reset(0.0, x0[0:3] + e0[0:3], x0[3:6] + e0[3:6], x0[6:9] + e0[6:9])
    baro_every = round(1.0 / (profile.baro.rate_hz * dt))
    mag_every = round(1.0 / (profile.mag.rate_hz * dt))
    log = []
    for k in range(1, round(duration_s / dt) + 1):
        t = k * dt
        x, a = truth(t)
        if on_step is not None:
            on_step(t, sensors, est)
        est.predict(t, *sensors.imu(t, x, a))
        fix = sensors.gnss(t, x)
        if fix is not None:
            est.fuse_gnss(fix.t_valid_s if use_t_valid else t, fix.p_ned, fix.v_ned, fix.eph_m, fix.epv_m,
                          fix.sacc_mps)
        if k % baro_every == 0:
            est.fuse_baro(t, sensors.baro(t, x))
        if k % mag_every == 0:
            est.fuse_mag(t, sensors.mag(t, x))
        if k % log_every == 0:
            bg, ba = est.biases()
            err = np.concatenate([x[0:6] - est.nominal[0:6], attitude_error(x, est),
                                  sensors.gyro_bias - bg, sensors.accel_bias - ba, sensors.hard_iron - est.hard_iron()])
            log.append((t, err, est.P.copy()))
    return log, est, sensors


def rms_after(log, t0: float) -> tuple[float, float]:
    """3-D position RMS (m) and attitude RMS (deg) after ``t0``."""
    errs = np.array([e for t, e, _ in log if t >= t0])
    return (math.sqrt(np.mean(np.sum(errs[:, 0:3] ** 2, axis=1))),
            math.degrees(math.sqrt(np.mean(np.sum(errs[:, 6:9] ** 2, axis=1)))))


def chi2_quantile(p: float, dof: int) -> float:
    """Wilson-Hilferty approximation of the chi-square quantile (no scipy)."""
    z = {0.005: -2.5758, 0.025: -1.9600, 0.975: 1.9600, 0.995: 2.5758}[p]
    h = 2.0 / (9.0 * dof)
    return dof * (1.0 - h + z * math.sqrt(h)) ** 3


@cache
def rtk_run():
    """The full RTK profile (every unmodelled error on), 30 s at 250 Hz, seed 1."""
    return run(load_sensor_profile("rtk"), seed=1, duration_s=30.0)


# -- the linear algebra against filterpy ----------------------------------------------------------
def test_one_predict_and_update_match_filterpy():
    filterpy = pytest.importorskip("filterpy.kalman")
    est = Estimator(estimator_config(load_sensor_profile("rtk")))
    est.reset(0.0, np.array([1.0, 2.0, -3.0]), np.array([0.5, -0.2, 0.1]), np.array([0.1, -0.05, 0.7]))
    rng = np.random.default_rng(0)
    A = rng.standard_normal((N_ERR, N_ERR)) * 0.05
    est.P = A @ A.T + np.diag(np.full(N_ERR, 1e-3))
    accel, gyro = np.array([0.3, -0.2, -9.7]), np.array([0.02, -0.01, 0.3])
    est.predict(0.0, accel, gyro)  # first sample: the time base (the trapezoid then integrates accel, gyro)
    kf = filterpy.KalmanFilter(dim_x=N_ERR, dim_z=6)
    kf.x, kf.P = np.zeros(N_ERR), est.P.copy()
    R_before = np.zeros((3, 3))
    s = est.state()
    rotation(s[6], s[7], s[8], R_before)
    prior = est.nominal.copy()
    est.predict(0.01, accel, gyro)  # one sample over a whole filter period (filter_period_s): one filter step
    # the step's mean samples: the specific force read in the span's start frame (biases zero)
    step = est.history()[-1]
    assert step.dt_s == 0.01 and np.allclose(step.gyro, gyro, atol=1e-15) and np.allclose(step.accel, accel, atol=0.02)
    kf.F, kf.Q = transition_matrix(0.01, R_before, step.accel, step.gyro), np.diag(process_noise(
        0.01, est.config.accel_noise_density, est.config.gyro_noise_density, est.config.gyro_bias_walk,
        est.config.accel_bias_walk))
    kf.predict()
    np.testing.assert_allclose(est.P, kf.P, rtol=0, atol=1e-12)
    # GNSS: the position group, then the velocity group, each followed by its injection and the
    # ESKF reset G = blockdiag(I, I, I - [dtheta / 2]x, I, I, I) (Sola eq. 287)
    z = est.nominal[0:6] + np.array([0.03, -0.02, 0.01, 0.02, 0.01, -0.03])
    predicted = est.nominal.copy()
    est.fuse_gnss(0.002, z[0:3], z[3:6], 0.1, 0.1, 0.2)
    injected = np.zeros(N_ERR)
    for rows, variance in ((slice(0, 3), 0.01), (slice(3, 6), 0.04)):
        H = np.zeros((3, N_ERR))
        H[:, rows] = np.eye(3)
        kf.x = np.zeros(N_ERR)
        kf.update(z[rows] - (predicted[rows] + injected[rows]), R=np.eye(3) * variance, H=H)
        injected[0:6] += kf.x[0:6]
        injected[9:18] += kf.x[9:18]
        half = 0.5 * kf.x[6:9]
        G = np.eye(N_ERR)
        G[6:9, 6:9] -= np.array([[0.0, -half[2], half[1]], [half[2], 0.0, -half[0]], [-half[1], half[0], 0.0]])
        kf.P = G @ kf.P @ G.T
    np.testing.assert_allclose(est.nominal[0:6], predicted[0:6] + injected[0:6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.nominal[10:19], predicted[10:19] + injected[9:18], rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.P, kf.P, rtol=0, atol=1e-12)
    assert not np.array_equal(prior, est.nominal)


# -- alignment ------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_alignment_from_rest(seed):
    """Averaging 1 s at rest: tilt within 1 deg (accel bias / g), yaw within 2 deg (hard iron, tilt)."""
    profile = load_sensor_profile("rtk")
    x = np.zeros(12)
    x[6:9] = [0.04, -0.03, 2.0]
    sensors = SensorSuite(profile, seed, 0.004)
    accel = np.mean([sensors.imu(k * 0.004, x, np.zeros(3))[0] for k in range(250)], axis=0)
    mag = np.mean([sensors.mag(k * 0.02, x) for k in range(50)], axis=0)
    est = Estimator(estimator_config(profile))
    est.align(1.0, accel, mag, np.zeros(3))
    err = np.degrees(attitude_error(x, est))
    assert np.all(np.abs(err[0:2]) < 1.0), err
    assert abs(err[2]) < 2.0, err
    assert est.aligned and np.allclose(est.biases()[0], 0.0) and np.allclose(est.biases()[1], 0.0)
    assert np.all(np.sqrt(est.covariance_diagonal()[6:9]) >= [est.config.init_tilt_sigma] * 2 + [0.05])


def test_exact_alignment_inverts_the_sensor_model():
    truth_profile = load_sensor_profile("truth")
    for euler in ([0.3, -0.2, -2.5], [-0.1, 0.4, 0.3], [0.0, 0.0, math.pi - 1e-3]):
        x = np.zeros(12)
        x[6:9] = euler
        sensors = SensorSuite(truth_profile, 0, 0.01)
        phi, theta, psi = align_attitude(sensors.imu(0.0, x, np.zeros(3))[0], sensors.mag(0.0, x),
                                         tuple(sensors.earth_field))
        np.testing.assert_allclose([phi, theta, psi], euler, atol=1e-12)


# -- consistency and accuracy ---------------------------------------------------------------------
def test_nees_inside_chi_square_bounds():
    """Clean RTK profile at the inner rate (500 Hz), 3 seeds x 14 s, NEES sampled every 0.1 s after 5 s.

    The runs are independent, the samples within one run are not: the bound on the mean uses the
    runs only, ``chi2(18 M) / M`` at 95 %; and 95 % of the single samples must lie below the 99.5 %
    quantile of chi2(18).
    """
    seeds = (1, 2, 3)
    nees = []
    for seed in seeds:
        log, _, _ = run(clean(load_sensor_profile("rtk")), seed, 14.0, dt=0.002, log_every=50)
        nees += [float(e @ np.linalg.solve(P, e)) for t, e, P in log if t >= 5.0]
    m = len(seeds)
    mean = float(np.mean(nees))
    print(f"NEES mean {mean:.2f} (18 states, bounds {chi2_quantile(0.025, 18 * m) / m:.2f}"
          f"-{chi2_quantile(0.975, 18 * m) / m:.2f})")
    assert chi2_quantile(0.025, 18 * m) / m < mean < chi2_quantile(0.975, 18 * m) / m, mean
    assert np.mean(np.array(nees) < chi2_quantile(0.995, 18)) > 0.95


def test_rtk_accuracy_targets():
    """The full RTK profile: position RMS below 2 cm and attitude RMS below 0.5 deg after 10 s."""
    log, est, _ = rtk_run()
    position_rms, attitude_rms = rms_after(log, 10.0)
    print(f"rtk: position RMS {100 * position_rms:.2f} cm, attitude RMS {attitude_rms:.3f} deg")
    assert position_rms < 0.02
    assert attitude_rms < 0.5
    ratios = est.test_ratios()
    assert set(ratios) == {"pos_horiz", "pos_vert", "vel", "hgt", "mag"}
    assert ratios["pos_horiz"] < 1.0 and ratios["vel"] < 1.0


def test_state_vector_is_the_controllers():
    _, est, _ = rtk_run()
    x, _ = truth(30.0)
    s = est.state()
    assert s.shape == (12,)
    np.testing.assert_allclose(s[0:3], x[0:3], atol=0.05)
    np.testing.assert_allclose(s[3:6], x[3:6], atol=0.05)
    np.testing.assert_allclose(np.angle(np.exp(1j * (s[6:9] - x[6:9]))), 0.0, atol=math.radians(1.0))
    np.testing.assert_allclose(s[9:12], x[9:12], atol=0.02)  # bias-corrected rate (raw: noise, vibration)
    assert est.covariance_diagonal().shape == (18,) and np.all(est.covariance_diagonal() > 0.0)


def test_delay_compensation():
    """Fused at the time of validity the 0.11 s latency costs nothing; fused on arrival it does."""
    profile = load_sensor_profile("rtk")
    slow = dataclasses.replace(profile, gnss=dataclasses.replace(profile.gnss, latency_s=0.11))
    compensated, _, _ = run(slow, 2, 10.0)
    naive, _, _ = run(slow, 2, 10.0, use_t_valid=False)
    good, bad = rms_after(compensated, 5.0)[0], rms_after(naive, 5.0)[0]
    print(f"GNSS latency 0.11 s: position RMS {100 * good:.2f} cm compensated, {100 * bad:.2f} cm on arrival")
    assert good < 0.02 and bad > 5.0 * good, (good, bad)


# -- robustness -----------------------------------------------------------------------------------
def test_gnss_dropout_bounded_growth():
    """5 s without GNSS (10-15 s): error below 0.5 m and inside 3 sigma; back to 3 cm 2 s later.

    The clean profile, so that the 3-sigma check is fair (the baro, drifting, is still in).
    """
    log, _, _ = run(clean(load_sensor_profile("rtk")), 4, 18.0, outages=[(10.0, 15.0)])
    sigma = {round(t, 2): np.sqrt(np.diag(P)[0:3]) for t, e, P in log}
    error = {round(t, 2): e[0:3] for t, e, P in log}
    before, end = sigma[10.0], sigma[15.0]
    assert np.all(end > before)  # the covariance grew
    outage = [t for t in error if 10.0 < t <= 15.0]
    worst = max(float(np.linalg.norm(error[t])) for t in outage)
    assert worst < 0.5, worst
    assert all(np.all(np.abs(error[t]) < 3.0 * sigma[t] + 0.01) for t in outage)
    assert np.all(end < 1.0)
    assert float(np.linalg.norm(error[17.0])) < 0.03
    assert np.all(sigma[17.0] < 2.0 * before)


def test_gyro_bias_step_is_tracked():
    """A 0.01 rad/s step of all three gyro biases at 8 s: tracked to 20 % within 5 s (roll, pitch), 10 s (yaw).

    A step is no random walk: the filter tuned to the profile's walk (4e-5 rad/s/sqrt(s)) adapts
    slowly, so this one takes EKF2's default gyro bias process noise (EKF2_GYR_B_NOISE, 1e-3).
    """
    step_s, size = 8.0, 0.01

    def step(t, sensors, est):
        if abs(t - step_s) < 1e-9:
            sensors.gyro_bias += size

    log, _, _ = run(load_sensor_profile("rtk"), 4, 20.0, on_step=step, gyro_bias_walk=1.0e-3)
    settled = {}
    for axis in (0, 1, 2):
        late = [t for t, e, _ in log if t > step_s and abs(e[9 + axis]) > 0.2 * size]
        settled[axis] = (max(late) if late else step_s) - step_s
    print("gyro bias step tracked to 20 % after " + ", ".join(f"{v:.2f} s" for v in settled.values()))
    assert settled[0] < 5.0 and settled[1] < 5.0 and settled[2] < 10.0, settled


def test_outlier_fix_is_rejected_by_the_gate():
    _, est, _ = run(load_sensor_profile("rtk"), 5, 8.0)
    before = est.nominal.copy()
    t = est.t_s
    x, _ = truth(t)
    est.fuse_gnss(t, x[0:3] + np.array([3.0, 0.0, 0.0]), x[3:6], 0.01, 0.015, 0.05)
    gate = est.innovations["gnss_pos"]
    assert not gate.accepted and gate.test_ratio[0] > 1.0
    assert est.test_ratios()["pos_horiz"] > 1.0
    # the position group was not fused (the velocity group was, moving p by its correlation only)
    assert np.max(np.abs(est.nominal[0:3] - before[0:3])) < 1e-3
    est.fuse_gnss(t, x[0:3] + np.array([0.01, 0.0, 0.0]), x[3:6], 0.01, 0.015, 0.05)
    assert est.innovations["gnss_pos"].accepted


# -- the compiled kernels against the numpy reference ----------------------------------------------
@pytest.mark.skipif(not jit.ENABLED, reason="numba not installed or HELIFORM_JIT=0")
@pytest.mark.parametrize(("name", "latency_s"), [("rtk", 0.11), ("standard", 0.0)])
def test_compiled_and_numpy_paths_give_the_same_estimates_to_1e9(name, latency_s):
    """10 s at 250 Hz, seed 3: every logged error, the final state and covariance agree to 1e-9 relative.

    RTK with a 0.11 s GNSS latency exercises the rewind (re-propagation with re-fused baro/mag) and
    the GNSS height; the standard profile the baro height and two-row position updates.
    """
    profile = load_sensor_profile(name)
    profile = dataclasses.replace(profile, gnss=dataclasses.replace(profile.gnss, latency_s=latency_s))

    def numpy_path(t, sensors, est):
        est.compiled = False

    compiled_log, compiled, _ = run(profile, 3, 10.0)
    plain_log, plain, _ = run(profile, 3, 10.0, on_step=numpy_path)
    assert compiled.compiled and not plain.compiled
    errors_c = np.array([e for _, e, _ in compiled_log])
    errors_p = np.array([e for _, e, _ in plain_log])
    assert errors_c.shape == errors_p.shape == (100, 18)
    # errors are differences of states: compare against the state's scale, not the error's
    np.testing.assert_allclose(compiled.nominal, plain.nominal, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(compiled.P, plain.P, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(errors_c, errors_p, rtol=0, atol=1e-9)
    for key, innovation in plain.innovations.items():
        assert compiled.innovations[key].accepted == innovation.accepted
        np.testing.assert_allclose(compiled.innovations[key].value, innovation.value, rtol=1e-9, atol=1e-15)


def test_a_position_off_by_five_metres_is_reset_to_the_fix_after_one_second_of_rejections():
    """EKF2's reset of a timed-out aiding source: every fix rejected by the 5-sigma gate, then after
    ``gnss_reset_s`` = 1 s the position is set to the fix, and the run is back within 3 cm."""
    jump = {"done": False}

    def shift(t, sensors, est):
        if t >= 6.0 and not jump["done"]:
            est.nominal[0] += 5.0
            jump["done"] = True

    log, est, _ = run(load_sensor_profile("rtk"), 6, 10.0, on_step=shift)
    assert est.resets.get("gnss_pos", 0) == 1
    error = {round(t, 2): float(np.linalg.norm(e[0:3])) for t, e, _ in log}
    assert error[6.9] > 4.0  # still rejected within the second
    assert max(error[t] for t in error if t >= 7.5) < 0.03


# -- the two rates (EKF2's down-sampler and output predictor) ---------------------------------------
def test_a_filter_period_outside_zero_to_the_history_span_is_refused():
    for period in (-0.001, 0.3, 1.0):
        with pytest.raises(ValueError, match="filter_period_s"):
            EstimatorConfig(filter_period_s=period, buffer_s=0.3)
    assert EstimatorConfig(filter_period_s=0.0).filter_period_s == 0.0
    assert EstimatorConfig().filter_period_s == 0.01  # EKF2_PREDICT_US


def test_at_500_hz_the_filter_steps_every_fifth_sample_and_the_output_moves_at_every_one():
    """Accelerating at 1 m/s^2 north: the state read after each sample moves, the history gains one entry per
    10 ms, and at each filter step the output predictor's position is the filter's to 1e-12 m."""
    est = Estimator(EstimatorConfig())
    est.reset(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
    accel, gyro = np.array([1.0, 0.0, -9.81]), np.array([0.0, 0.0, 0.1])
    north, steps = [], []
    for k in range(1, 21):
        est.predict(k * 0.002, accel, gyro)
        north.append(est.state()[0])
        steps.append(len(est.history()))
    assert np.all(np.diff(north) > 0.0)
    assert steps == [k // 5 for k in range(1, 21)]
    np.testing.assert_allclose(est.state()[0:3], est.nominal[0:3], rtol=0, atol=1e-12)
    # the kinematics over 40 ms: 0.5 a t^2 north
    assert abs(north[-1] - 0.5 * 0.04 ** 2) < 1e-6


def touchdown_recovery(clip_mps2: float, seed: int = 3) -> tuple[float, float]:
    """A level vehicle descending at 0.37 m/s stops within one 2 ms sample (the world's rigid ground) and
    rests: the stop needs -195 m/s^2 of specific force and the accelerometer clips at -156.9 (ICM-20689,
    +-16 g), losing 0.07 m/s. Returns how long after the stop the vertical velocity error stays above
    1 cm/s (s) and the worst tilt error after it (deg), for a filter told the full scale ``clip_mps2``
    (0: not told)."""
    profile = load_sensor_profile("rtk")
    g, dt, stop_s, v0, clip = 9.81, 0.002, 4.0, 0.37, 156.9
    est = Estimator(estimator_config(profile, accel_clip_mps2=clip_mps2, gravity=g))
    est.reset(0.0, np.array([0.0, 0.0, -v0 * stop_s]), np.array([0.0, 0.0, v0]), np.zeros(3),
              sigmas=np.array([0.01] * 3 + [0.02] * 3 + [0.005] * 3 + [1e-3] * 3 + [0.02] * 3 + [1e-4] * 3))
    rng = np.random.default_rng(seed)
    earth = np.array(est.config.earth_field)
    last_off, worst_tilt = stop_s, 0.0
    for k in range(1, round((stop_s + 3.0) / dt) + 1):
        t = k * dt
        moving = t < stop_s - 1e-9
        z, vz = (-v0 * (stop_s - t), v0) if moving else (0.0, 0.0)
        f_z = -g - v0 / dt if abs(t - stop_s) < 1e-9 else -g  # the stop, in the sample that ends at it
        accel = np.array([0.0, 0.0, max(-clip, f_z)]) + 0.003 * rng.standard_normal(3)
        est.predict(t, accel, 3e-4 * rng.standard_normal(3))
        if k % 50 == 0:  # 10 Hz RTK fixes, valid when taken
            est.fuse_gnss(t, np.array([0.0, 0.0, z]) + 0.005 * rng.standard_normal(3),
                          np.array([0.0, 0.0, vz]) + 0.02 * rng.standard_normal(3), 0.01, 0.015, 0.05)
        if k % 10 == 0:
            est.fuse_mag(t, earth + 1e-3 * rng.standard_normal(3))
        if t >= stop_s:
            e = est.state()
            worst_tilt = max(worst_tilt, math.degrees(math.hypot(e[6], e[7])))
            if abs(e[5]) > 0.01:
                last_off = t
    return last_off - stop_s, worst_tilt


def test_a_clipped_touchdown_is_taken_out_of_the_velocity_at_the_next_fix_when_the_filter_knows_the_full_scale():
    """Told its accelerometer's full scale, the filter raises the velocity noise of the clipped step (EKF2's
    clipping noise) and the next fix takes the 0.07 m/s the clip lost; not told, the fixes take seconds."""
    told, tilt_told = touchdown_recovery(156.9)
    blind, tilt_blind = touchdown_recovery(0.0)
    print(f"after a clipped touchdown: vz error over 1 cm/s for {told:.3f} s (not told: {blind:.3f} s); "
          f"tilt {tilt_told:.3f} deg (not told: {tilt_blind:.3f})")
    assert told < 0.6 and blind > 4.0 * told  # measured 0.40 s and over the whole 3 s
    assert tilt_told < 0.1


@pytest.mark.parametrize("path", ["imu_rate_step", "imu_rate_reference"])
@pytest.mark.parametrize(("accel_z", "clipped"), [(-156.9, True), (156.9, True), (-150.0, False), (-9.81, False)])
def test_a_sample_at_the_accelerometers_full_scale_marks_its_span_clipped(path, accel_z, clipped) -> None:
    est = Estimator(EstimatorConfig(accel_clip_mps2=156.9))
    row = est._row
    getattr(ir, path)(row, np.array([0.0, 0.0, np.float32(accel_z)], dtype=float), np.zeros(3), 0.002)
    assert bool(row[ir.R_CLIPPED] == 1.0) is clipped


@pytest.mark.skipif(not jit.ENABLED, reason="the ring is the compiled path's")
def test_the_compiled_history_keeps_its_capacity_of_steps_when_an_update_at_every_sample_steps_the_filter():
    """A baro sample at every 500 Hz IMU sample forces a filter step at each: the reference path's deque keeps the
    0.3 s of them (151), the compiled ring its 68 slots (``history_capacity``: twice the 10 ms steps of 0.3 s plus 8),
    the newest, contiguous up to now."""
    logs = {}
    for compiled in (True, False):
        est = Estimator(EstimatorConfig(height_source="baro"))
        est.compiled = compiled
        est.reset(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
        for k in range(1, 501):
            est.predict(k * 0.002, np.array([0.0, 0.0, -9.81]), np.zeros(3))
            est.fuse_baro(k * 0.002, 0.0)
        logs[compiled] = [s.t_s for s in est.history()]
    assert history_capacity(0.3, 0.01) == 68
    assert len(logs[False]) == 151 and len(logs[True]) == 68
    np.testing.assert_allclose(logs[True], logs[False][-68:], rtol=0, atol=1e-12)
