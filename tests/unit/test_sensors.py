"""Sensor profiles (heliform/data/sensors.toml) and the seeded sensor models of sitl/sensors.py."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from heliform import jit
from heliform.config import ConfigError, Table
from heliform.kinematics import rotation
from heliform.sensor_profiles import available_sensor_profiles, load_sensor_profile, parse_sensor_profiles
from sitl import sensors
from sitl.sensors import SensorSuite

DT = 0.002
# a tilted, turning, accelerating state: p, v, euler, omega
X = np.array([3.0, -2.0, -10.0, 4.0, 1.0, -0.5, 0.2, -0.1, 1.3, 0.05, -0.02, 0.25])
A_NED = np.array([0.5, -1.0, 0.3])


def _quiet(name: str, **imu: float):
    """A profile with the turn-on errors and the vibration off, and ``imu`` fields replaced."""
    p = load_sensor_profile(name)
    fields = dict(gyro_bias_sigma=0.0, accel_bias_sigma=0.0, gyro_scale_sigma=0.0, accel_scale_sigma=0.0,
                  gyro_bias_walk=0.0, accel_bias_walk=0.0, vibration_accel=0.0, vibration_gyro=0.0)
    fields.update(imu)
    return dataclasses.replace(p, imu=dataclasses.replace(p.imu, **fields))


def _truth_imu(x: np.ndarray, a_ned: np.ndarray, g: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    R = np.zeros((3, 3))
    rotation(x[6], x[7], x[8], R)
    return R.T @ (a_ned - np.array([0.0, 0.0, g])), x[9:12].copy()


def test_shipped_profiles_load():
    assert {"truth", "rtk", "standard"} <= set(available_sensor_profiles())
    rtk = load_sensor_profile("rtk")
    assert rtk.gnss.fix_type == 6 and 5.0 <= rtk.gnss.rate_hz <= 10.0
    assert 5.0 <= load_sensor_profile("standard").gnss.rate_hz <= 10.0
    assert load_sensor_profile("truth").exact


@pytest.mark.parametrize(
    ("text", "field", "line"),
    [
        ("[a.imu]\ngyro_noise_density = -1.0\n", "a.imu.gyro_noise_density", 2),
        ("[a]\nexact = true\n[a.gnss]\nrate_hz = 0\n", "a.gnss.rate_hz", 4),
        ("[a.gnss]\nrate_hz = 5\nlatencys = 0.1\n", "a.gnss.latencys", 3),
        ("[a.gnss]\nhorizontal_markov_sigma = 1.0\n", "a.gnss.markov_tau_s", 1),
        ("[a.gnss]\noutages = [[5.0, 2.0]]\n", "a.gnss.outages", 2),
        ("[a.mag]\nearth_field = [0.2, 0.0]\n", "a.mag.earth_field", 2),
        ("[a]\nimus = 1\n", "a.imus", 2),
    ],
)
def test_profile_errors_name_field_and_line(text, field, line):
    with pytest.raises(ConfigError) as info:
        parse_sensor_profiles(Table.from_text(text, source="s.toml"))
    assert info.value.field == field and info.value.line == line


def test_unknown_profile_is_an_error():
    with pytest.raises(ConfigError, match="unknown sensor profile"):
        load_sensor_profile("nope")


def test_truth_is_exact():
    s = SensorSuite(load_sensor_profile("truth"), seed=3, dt_s=DT)
    f, w = _truth_imu(X, A_NED)
    for k in range(50):
        accel, gyro = s.imu(k * DT, X, A_NED)
        np.testing.assert_array_equal(accel, f)
        np.testing.assert_array_equal(gyro, w)
    assert s.baro(0.1, X) == 10.0
    R = np.zeros((3, 3))
    rotation(X[6], X[7], X[8], R)
    np.testing.assert_allclose(s.mag(0.1, X), R.T @ s.earth_field, rtol=0, atol=1e-15)
    fixes = [fix for k in range(200) if (fix := s.gnss(k * DT, X)) is not None]
    assert len(fixes) == 4  # 10 Hz over 0.4 s
    for fix in fixes:
        np.testing.assert_array_equal(fix.p_ned, X[0:3])
        np.testing.assert_array_equal(fix.v_ned, X[3:6])
        assert fix.t_arrival_s == fix.t_valid_s


def _samples(seed: int, n: int = 400):
    s = SensorSuite(load_sensor_profile("rtk"), seed=seed, dt_s=DT)
    out = []
    for k in range(n):
        t = k * DT
        accel, gyro = s.imu(t, X, A_NED)
        fix = s.gnss(t, X)
        out.append((accel, gyro, s.baro(t, X), s.mag(t, X), None if fix is None else fix.p_ned))
    return out


def test_same_seed_same_samples_and_seeds_differ():
    a, b, c = _samples(7), _samples(7), _samples(8)
    for sa, sb in zip(a, b, strict=True):
        for fa, fb in zip(sa, sb, strict=True):
            np.testing.assert_array_equal(fa, fb) if fa is not None else None
    assert not np.array_equal(a[10][0], c[10][0])


def test_streams_are_independent_of_which_sensors_are_sampled():
    s1 = SensorSuite(load_sensor_profile("rtk"), seed=5, dt_s=DT)
    s2 = SensorSuite(load_sensor_profile("rtk"), seed=5, dt_s=DT)
    for k in range(100):
        s1.mag(k * DT, X)  # s2 never samples its magnetometer
        np.testing.assert_array_equal(s1.imu(k * DT, X, A_NED)[0], s2.imu(k * DT, X, A_NED)[0])


def test_imu_white_noise_matches_the_density():
    profile = _quiet("rtk")
    s = SensorSuite(profile, seed=11, dt_s=DT)
    f, w = _truth_imu(X, A_NED)
    n = 20000
    accel = np.empty((n, 3))
    gyro = np.empty((n, 3))
    for k in range(n):
        accel[k], gyro[k] = s.imu(k * DT, X, A_NED)
    # N / sqrt(dt) per sample; 20000 samples: the RMS is within ~1 % (3 sigma 1.5 %)
    rms_a = np.sqrt(np.mean((accel - f) ** 2, axis=0))
    rms_g = np.sqrt(np.mean((gyro - w) ** 2, axis=0))
    np.testing.assert_allclose(rms_a, profile.imu.accel_noise_density / math.sqrt(DT), rtol=0.03)
    np.testing.assert_allclose(rms_g, profile.imu.gyro_noise_density / math.sqrt(DT), rtol=0.03)


def test_imu_vibration_tone_at_the_rotor_frequency():
    profile = _quiet("rtk", accel_noise_density=0.0, gyro_noise_density=0.0, vibration_accel=2.0)
    s = SensorSuite(profile, seed=1, dt_s=DT, rotor_hz=40.0)
    f, _ = _truth_imu(X, A_NED)
    n = 2500  # 5 s, 200 periods
    ax = np.array([s.imu(k * DT, X, A_NED)[0][0] - f[0] for k in range(n)])
    spectrum = np.abs(np.fft.rfft(ax)) * 2.0 / n
    freqs = np.fft.rfftfreq(n, DT)
    assert freqs[np.argmax(spectrum)] == pytest.approx(40.0)
    assert spectrum.max() == pytest.approx(2.0, rel=1e-6)


def test_imu_bias_walk_scale_and_saturation():
    profile = _quiet("rtk", accel_noise_density=0.0, gyro_noise_density=0.0, gyro_bias_walk=1e-3)
    runs = []
    for seed in range(200):
        s = SensorSuite(profile, seed=seed, dt_s=DT)
        for k in range(250):
            s.imu(k * DT, X, A_NED)
        runs.append(s.gyro_bias.copy())
    # random walk: after 0.5 s the bias has sigma 1e-3 * sqrt(0.5)
    assert np.std(np.array(runs)) == pytest.approx(1e-3 * math.sqrt(0.5), rel=0.1)
    scaled = _quiet("rtk", accel_noise_density=0.0, gyro_noise_density=0.0, gyro_scale_sigma=0.01)
    s = SensorSuite(scaled, seed=2, dt_s=DT)
    np.testing.assert_allclose(s.imu(0.0, X, A_NED)[1], (1.0 + s.gyro_scale) * X[9:12], rtol=1e-12)
    fast = X.copy()
    fast[11] = 50.0  # beyond the +-2000 dps range
    assert s.imu(0.0, fast, A_NED)[1][2] == profile.imu.gyro_range


def test_gnss_rate_latency_and_noise():
    profile = load_sensor_profile("rtk")
    gnss = dataclasses.replace(profile.gnss, horizontal_markov_sigma=0.0, vertical_markov_sigma=0.0)
    s = SensorSuite(dataclasses.replace(profile, gnss=gnss), seed=4, dt_s=DT)
    fixes = [fix for k in range(int(200.0 / DT)) if (fix := s.gnss(k * DT, X)) is not None]
    assert len(fixes) == pytest.approx(200.0 * gnss.rate_hz, abs=1)
    for fix in fixes[:20]:
        assert fix.t_arrival_s - fix.t_valid_s == pytest.approx(gnss.latency_s)
        assert fix.fix_type == 6
    err = np.array([fix.p_ned - X[0:3] for fix in fixes])
    verr = np.array([fix.v_ned - X[3:6] for fix in fixes])
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    np.testing.assert_allclose(rms, [gnss.horizontal_sigma] * 2 + [gnss.vertical_sigma], rtol=0.06)
    np.testing.assert_allclose(np.sqrt(np.mean(verr ** 2, axis=0)), gnss.velocity_sigma, rtol=0.06)


def test_gnss_markov_error_is_correlated_with_its_sigma():
    profile = load_sensor_profile("standard")
    gnss = dataclasses.replace(profile.gnss, horizontal_sigma=0.0, vertical_sigma=0.0, markov_tau_s=2.0)
    s = SensorSuite(dataclasses.replace(profile, gnss=gnss), seed=9, dt_s=0.01)
    err = np.array([fix.p_ned[0] - X[0] for k in range(60000) if (fix := s.gnss(k * 0.01, X)) is not None])
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(gnss.horizontal_markov_sigma, rel=0.15)
    lag1 = np.corrcoef(err[:-1], err[1:])[0, 1]  # exp(-0.2 s / 2 s) at 5 Hz
    assert lag1 == pytest.approx(math.exp(-1.0 / (gnss.rate_hz * gnss.markov_tau_s)), abs=0.03)


def test_gnss_scheduled_and_random_outages():
    s = SensorSuite(load_sensor_profile("rtk"), seed=1, dt_s=DT, outages=[(1.0, 3.0)])
    times = [fix.t_valid_s for k in range(int(5.0 / DT)) if (fix := s.gnss(k * DT, X)) is not None]
    assert not any(1.0 <= t < 3.0 for t in times)
    assert any(t < 1.0 for t in times) and any(t >= 3.0 for t in times)
    profile = load_sensor_profile("rtk")
    noisy = dataclasses.replace(profile, gnss=dataclasses.replace(profile.gnss, dropout_rate_hz=0.2))
    s = SensorSuite(noisy, seed=1, dt_s=0.01)
    count = sum(s.gnss(k * 0.01, X) is not None for k in range(30000))  # 300 s
    # expected availability 1 / (1 + rate * mean) = 1 / 1.4
    assert count / 3000 == pytest.approx(1.0 / 1.4, abs=0.08)


def test_baro_lag_noise_and_mag_offset():
    profile = load_sensor_profile("rtk")
    quiet = dataclasses.replace(profile.baro, noise_sigma=0.0, drift_walk=0.0, tau_s=0.5)
    s = SensorSuite(dataclasses.replace(profile, baro=quiet), seed=1, dt_s=DT)
    s.baro(0.0, X)
    step = X.copy()
    step[2] -= 1.0  # climb 1 m at once
    alt = [s.baro(k * 0.01, step) for k in range(1, 51)]
    assert alt[-1] - 10.0 == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)  # after tau
    s = SensorSuite(profile, seed=2, dt_s=DT)
    values = np.array([s.baro(k * 0.02, X) for k in range(5000)])
    assert np.std(np.diff(values)) == pytest.approx(math.sqrt(2.0) * profile.baro.noise_sigma, rel=0.05)
    mags = np.array([s.mag(k * 0.02, X) for k in range(5000)])
    R = np.zeros((3, 3))
    rotation(X[6], X[7], X[8], R)
    np.testing.assert_allclose(mags.mean(axis=0), R.T @ s.earth_field + s.hard_iron, atol=1e-5)
    np.testing.assert_allclose(mags.std(axis=0), profile.mag.noise_sigma, rtol=0.05)
    assert np.linalg.norm(s.hard_iron) > 0.0


def test_the_imu_kernel_reads_what_the_imu_model_written_in_numpy_reads_from_the_same_stream() -> None:
    """600 samples (past two of the kernel's blocks of draws): the model of ``docs/plant.md`` section 8
    written out in NumPy, one draw per sample from the vehicle's IMU stream, against the suite."""
    prof, dt, seed = load_sensor_profile("rtk"), 0.002, 7
    imu = prof.imu
    suite = SensorSuite(prof, seed, dt)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(5)[0])  # the IMU's stream
    gb, ab = suite.gyro_bias.copy(), suite.accel_bias.copy()
    rng_x = np.random.default_rng(3)
    worst = 0.0
    for k in range(2 * 256 + 88):
        t = k * dt
        x = np.concatenate([rng_x.normal(0.0, 5.0, 6), rng_x.normal(0.0, 0.3, 3), rng_x.normal(0.0, 0.5, 3)])
        a = rng_x.normal(0.0, 2.0, 3)
        R = np.zeros((3, 3))
        rotation(x[6], x[7], x[8], R)
        f = R.T @ (a - [0.0, 0.0, 9.81])
        gb += imu.gyro_bias_walk * math.sqrt(dt) * rng.standard_normal(3)
        ab += imu.accel_bias_walk * math.sqrt(dt) * rng.standard_normal(3)
        noise = rng.standard_normal(6) / math.sqrt(dt)
        tone = np.sin(2.0 * math.pi * suite.rotor_hz * t + suite._phase)
        want_a = ((1.0 + suite.accel_scale) * f + ab + imu.accel_noise_density * noise[0:3]
                  + imu.vibration_accel * tone[0:3])
        want_g = ((1.0 + suite.gyro_scale) * x[9:12] + gb + imu.gyro_noise_density * noise[3:6]
                  + imu.vibration_gyro * tone[3:6])
        accel, gyro = suite.imu(t, x, a)
        worst = max(worst, float(np.max(np.abs(accel - want_a))), float(np.max(np.abs(gyro - want_g))))
    assert worst < 1e-12, worst
    assert np.array_equal(suite.gyro_bias, gb) and np.array_equal(suite.accel_bias, ab)


def test_the_baro_and_magnetometer_kernels_read_what_their_models_in_numpy_read_one_draw_at_a_time() -> None:
    """400 samples of each (past the baro's 256-draw block with one draw left over, and three of the
    magnetometer's 128-sample blocks): the models of ``docs/plant.md`` section 8 written out in NumPy, one
    draw at a time from the vehicle's baro and magnetometer streams, against the suite's kernels."""
    prof, seed, dt = load_sensor_profile("standard"), 11, 0.02
    baro, mag = prof.baro, prof.mag
    suite = SensorSuite(prof, seed, 0.002)
    streams = np.random.SeedSequence(seed).spawn(5)
    rng_baro, rng_mag = np.random.default_rng(streams[2]), np.random.default_rng(streams[3])
    rng_x = np.random.default_rng(5)
    lagged, drift, worst_baro, worst_mag = None, 0.0, 0.0, 0.0
    for k in range(400):
        t = k * dt
        x = np.concatenate([rng_x.normal(0.0, 5.0, 6), rng_x.normal(0.0, 0.3, 3), np.zeros(3)])
        h = -x[2]
        if lagged is None:
            lagged = h
        else:
            a = math.exp(-dt / baro.tau_s)
            lagged = a * lagged + (1.0 - a) * h
            drift += baro.drift_walk * math.sqrt(dt) * rng_baro.standard_normal()
        want_baro = lagged + drift + baro.noise_sigma * rng_baro.standard_normal()
        R = np.zeros((3, 3))
        rotation(x[6], x[7], x[8], R)
        want_mag = R.T @ suite.earth_field + suite.hard_iron + mag.noise_sigma * rng_mag.standard_normal(3)
        worst_baro = max(worst_baro, abs(suite.baro(t, x) - want_baro))
        worst_mag = max(worst_mag, float(np.max(np.abs(suite.mag(t, x) - want_mag))))
    assert worst_baro < 1e-12 and worst_mag < 1e-15, (worst_baro, worst_mag)
    assert abs(drift) > 0.0 and np.linalg.norm(suite.hard_iron) > 0.0  # both the drift and the offset are in it


@pytest.mark.skipif(not jit.ENABLED, reason="numba is not in use: one path only")
def test_the_compiled_imu_kernel_matches_its_python_source_to_1e_12() -> None:
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(200):
        args = [rng.uniform(0.0, 30.0), rng.normal(0.0, 1.0, 12), rng.normal(0.0, 3.0, 3),
                np.abs(rng.normal(0.0, 0.1, 12)),
                rng.standard_normal(12), rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.05, 3), rng.normal(0.0, 1e-3, 3),
                rng.normal(0.0, 1e-3, 3), rng.uniform(0.0, 6.3, 6)]
        args[3][sensors.I_DT] = 0.002
        args[3][sensors.I_ACCEL_RANGE] = 1.0  # some samples saturate
        outs = []
        for fn in (sensors.imu_sample, sensors.imu_sample.py_func):
            copies = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
            out = np.empty(6)
            fn(*copies, np.zeros((3, 3)), out)
            outs.append(np.concatenate([out, copies[5], copies[6]]))
        worst = max(worst, float(np.max(np.abs(outs[0] - outs[1]))))
    assert worst < 1e-12, worst


def _gnss_fixes_in_numpy(prof, seed: int, times: list[float], outages: tuple) -> list[tuple]:
    """The GNSS model of ``sitl.gnss_model`` written out in NumPy, one call to the GNSS stream per fix (its 9 or 6
    normals, in the order Markov, white position, white velocity): ``(t_valid, t_arrival, p, v)`` per fix."""
    g = prof.gnss
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(6)[1])  # the GNSS's stream
    sm = np.array([g.horizontal_markov_sigma] * 2 + [g.vertical_markov_sigma])
    sw = np.array([g.horizontal_sigma] * 2 + [g.vertical_sigma])
    k, last, e, fixes = 0, None, np.zeros(3), []
    for t in times:
        if t < k / g.rate_hz - 1e-9:
            continue
        k = max(k + 1, math.floor(t * g.rate_hz + 1e-9) + 1)
        if any(a <= t < b for a, b in outages):
            continue
        markov = last is None or g.markov_tau_s > 0.0
        n = rng.standard_normal(9 if markov else 6)
        if last is None:
            e = sm * n[0:3]
        elif markov:
            a = math.exp(-(t - last) / g.markov_tau_s)
            e = e * a + sm * math.sqrt(1.0 - a * a) * n[0:3]
        last = t
        w = 3 if markov else 0
        fixes.append((t, t + g.latency_s, X[0:3] + e + sw * n[w:w + 3], X[3:6] + g.velocity_sigma * n[w + 3:w + 6]))
    return fixes


@pytest.mark.parametrize(("profile", "markov_tau_s"), [("rtk", None), ("standard", None), ("standard", 0.0)])
def test_the_gnss_kernel_takes_the_fixes_its_model_in_numpy_takes_from_the_same_stream(profile, markov_tau_s) -> None:
    """200 s of fixes at 10 or 5 Hz (past several of the kernel's blocks of draws), with a scheduled outage,
    through ``SensorSuite.take_fix``, against the model drawn one fix at a time (bit for bit)."""
    prof = load_sensor_profile(profile)
    if markov_tau_s is not None:
        prof = dataclasses.replace(prof, gnss=dataclasses.replace(prof.gnss, markov_tau_s=markov_tau_s))
    outages = ((20.0, 25.5),)
    suite = SensorSuite(prof, 11, DT, outages=outages)
    times = [k * 0.01 for k in range(20000)]
    got = [(f.t_valid_s, f.t_arrival_s, f.p_ned, f.v_ned) for t in times if (f := suite.take_fix(t, X)) is not None]
    want = _gnss_fixes_in_numpy(prof, 11, times, outages)
    assert len(got) == len(want) > 900
    for (t, ta, p, v), (t_ref, ta_ref, p_ref, v_ref) in zip(got, want, strict=True):
        assert (t, ta) == (t_ref, ta_ref)
        np.testing.assert_array_equal(p, p_ref)
        np.testing.assert_array_equal(v, v_ref)
