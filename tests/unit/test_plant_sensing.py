"""heli-fcs's side of flying on sensors (fcs.plant_sensing): the world's HIL_SENSOR/HIL_GPS encoders
(sitl.hil_messages) decoded back into the readings they carry, within the MAVLink fields' quantisation,
and frames the estimator must not take counted in ``rejected`` and dropped."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcs.plant_sensing import PlantEstimator, attach_estimator, gnss_frame, sensor_frame
from heliform.hil import MSG_HIL_GPS, MSG_HIL_SENSOR
from heliform.sensor_profiles import load_sensor_profile
from sitl.hil_messages import Home, encode_hil_gps_fix, encode_hil_sensor_reading

HOME = Home()
HOME_T = (HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
INNER_US = 2000
ACCEL = np.array([0.31, -0.27, -9.93])
GYRO = np.array([0.012, -0.034, 0.251])
MAG = np.array([0.215, 0.018, 0.424])
#: lat/lon are 1e-7 deg (1.1 cm north at most, less east), alt mm, velocities cm/s
NORTH_STEP_M = math.radians(1e-7) * 6371000.0


def _mav() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, 1, 1)


def _payload(frame: bytes) -> bytes:
    """The payload of one unsigned MAVLink 2 frame (header 10 bytes, then ``len`` bytes)."""
    assert frame[0] == 0xFD and len(frame) == 12 + frame[1]
    return frame[10:10 + frame[1]]


def _sensor(t_us: int, accel=ACCEL, gyro=GYRO, mag=MAG, baro_m: float | None = 10.37) -> bytes:
    return encode_hil_sensor_reading(_mav(), t_us, accel, gyro, mag, baro_m, HOME)


def _gps(t_us: int, p=(3.217, -2.481, -10.336), v=(1.234, -0.567, 0.089), fix_type: int = 6) -> bytes:
    return encode_hil_gps_fix(_mav(), t_us, p, v, 0.014, 0.021, fix_type, 28, HOME)


def _estimator() -> PlantEstimator:
    return PlantEstimator(load_sensor_profile("rtk"), INNER_US, HOME_T)


def test_a_hil_sensor_frame_decodes_to_its_reading_within_float32() -> None:
    t_us, accel, gyro, mag, baro = sensor_frame(_payload(_sensor(1_234_000)), HOME.alt_m)
    assert t_us == 1_234_000
    assert np.allclose(accel, ACCEL, rtol=1e-7, atol=0.0)
    assert np.allclose(gyro, GYRO, rtol=1e-7, atol=0.0)
    assert np.allclose(mag, MAG, rtol=1e-7, atol=0.0)
    assert abs(baro - 10.37) < 1e-4  # pressure_alt is float32 of about 498 m MSL: ulp 3e-5 m


def test_a_hil_sensor_frame_without_mag_and_baro_samples_decodes_to_none_for_them() -> None:
    _t, accel, _g, mag, baro = sensor_frame(_payload(_sensor(2000, mag=None, baro_m=None)), HOME.alt_m)
    assert mag is None and baro is None
    assert np.allclose(accel, ACCEL, rtol=1e-7, atol=0.0)


def test_a_hil_gps_frame_decodes_to_its_fix_within_1e7_deg_mm_and_cm_per_s() -> None:
    latency = load_sensor_profile("rtk").gnss.latency_s
    t_us, fix = gnss_frame(_payload(_gps(1_500_000)), HOME_T, latency, 0.02)
    assert t_us == 1_500_000
    assert abs(fix.t_valid_s - (1.5 - latency)) < 1e-12
    dp = np.abs(fix.p_ned - [3.217, -2.481, -10.336])
    assert dp[0] <= 0.5 * NORTH_STEP_M + 1e-9
    assert dp[1] <= 0.5 * NORTH_STEP_M * math.cos(math.radians(HOME.lat_deg)) + 1e-9
    assert dp[2] <= 0.0005 + 1e-9
    assert np.all(np.abs(fix.v_ned - [1.234, -0.567, 0.089]) <= 0.005 + 1e-9)
    assert (round(fix.eph_m, 6), round(fix.epv_m, 6), fix.sacc_mps) == (0.01, 0.02, 0.02)  # cm: 1.4 -> 1, 2.1 -> 2


def test_a_hil_gps_frame_without_a_3d_fix_is_no_fix() -> None:
    assert gnss_frame(_payload(_gps(100_000, fix_type=2)), HOME_T, 0.05, 0.02) == (100_000, None)


def test_the_estimator_takes_every_frame_in_order_and_counts_none_rejected() -> None:
    est = _estimator()
    assert est.on_frame(MSG_HIL_GPS, _payload(_gps(0)))
    for k in range(5):
        assert est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(k * INNER_US)))
    assert not est.on_frame(mavlink.MAVLINK_MSG_ID_ODOMETRY, b"")  # not its message
    assert (est.sensors, est.fixes, est.rejected) == (5, 1, 0)


def test_a_non_finite_hil_sensor_frame_is_counted_rejected_and_not_fed() -> None:
    est = _estimator()
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(0)))
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(INNER_US, accel=[math.nan, 0.0, -9.8])))
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(2 * INNER_US, gyro=[0.0, math.inf, 0.0])))
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(3 * INNER_US, baro_m=math.nan)))
    assert (est.sensors, est.rejected, est.vehicle.samples) == (1, 3, 1)
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(4 * INNER_US)))  # the next good one is taken
    assert (est.sensors, est.rejected, est.vehicle.samples) == (2, 3, 2)


def test_out_of_order_hil_sensor_and_hil_gps_frames_are_counted_rejected_and_dropped() -> None:
    est = _estimator()
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(10 * INNER_US)))
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(10 * INNER_US)))  # a repeat
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(9 * INNER_US)))  # older
    est.on_frame(MSG_HIL_GPS, _payload(_gps(9 * INNER_US)))  # a fix stamped before the last sample
    assert (est.sensors, est.fixes, est.rejected, est.vehicle.samples) == (1, 0, 3, 1)
    est.on_frame(MSG_HIL_GPS, _payload(_gps(11 * INNER_US)))
    est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(11 * INNER_US)))
    assert (est.sensors, est.fixes, est.rejected) == (2, 1, 3)


def test_the_estimator_aligns_on_a_half_second_at_rest_and_then_flies_within_mm_of_the_fix() -> None:
    est = _estimator()
    p = (1.0, -2.0, -10.0)
    for k in range(300):  # 0.6 s at rest, level: the specific force is -g along z
        if k % 50 == 0:
            est.on_frame(MSG_HIL_GPS, _payload(_gps(k * INNER_US, p=p, v=(0.0, 0.0, 0.0))))
        # the field of a level vehicle heading north (the filter fuses the whole vector, so it must fit the tilt)
        est.on_frame(MSG_HIL_SENSOR, _payload(_sensor(k * INNER_US, accel=[0.0, 0.0, -9.81], gyro=[0.0, 0.0, 0.0],
                                                      mag=np.array(load_sensor_profile("rtk").mag.earth_field),
                                                      baro_m=10.0)))
    assert est.aligned and est.rejected == 0
    assert np.all(np.abs(est.x_hat[0:3] - p) < 0.02), est.x_hat
    assert np.all(np.abs(est.x_hat[6:8]) < 1e-3), est.x_hat  # level


def _link_and_fleet(tmp_path, scenario: str):
    from fcs.plant_link import plant_link_from_endpoint
    from gcs_tools.fleet.launcher import write_fleet_file
    from heliform.fleet import load_fleet

    fleet = load_fleet(write_fleet_file(tmp_path / "fleet.toml", scenario))
    return plant_link_from_endpoint("tcp:127.0.0.1:4561", 1, fleet.scenario.nominal), fleet  # never connected


@pytest.mark.parametrize(("scenario", "asked", "source"), [
    ("paper-rtk", None, "ekf"), ("paper-rtk", "ekf", "ekf"), ("paper-rtk", "truth", "truth"),
    ("paper", None, "truth"), ("paper", "truth", "truth")])
def test_the_state_source_defaults_to_ekf_on_a_sensor_scenario_and_only_ekf_puts_an_estimator_on_the_link(
        tmp_path, scenario: str, asked: str | None, source: str) -> None:
    link, fleet = _link_and_fleet(tmp_path, scenario)
    said: list[str] = []
    assert attach_estimator(link, fleet, asked, INNER_US, 9.81, said.append) == source
    assert (link.sensing is not None) == (source == "ekf")
    if source == "ekf":
        assert link.sensing.profile.name == "rtk" and link.sensing.home == (fleet.home_lat_deg, fleet.home_lon_deg,
                                                                             fleet.home_alt_m)
    assert len(said) == (scenario != "paper")  # a sensor scenario says what it flies on


@pytest.mark.parametrize(("scenario", "asked", "why"), [("paper", "ekf", "has no sensors"),
                                                         ("paper-rtk", "odometry", "expected one of truth, ekf")])
def test_ekf_on_a_scenario_without_sensors_and_an_unknown_source_are_refused(tmp_path, scenario, asked, why) -> None:
    link, fleet = _link_and_fleet(tmp_path, scenario)
    with pytest.raises(ValueError, match=why):
        attach_estimator(link, fleet, asked, INNER_US, 9.81, print)
    assert link.sensing is None


def test_the_rate_notch_removes_the_rotor_tone_and_passes_a_two_hertz_rate_within_one_percent() -> None:
    from fcs.control.sensing import RateNotch

    t = np.arange(0.0, 4.0, 0.002)
    for f_hz, low, high in ((25.0, 0.0, 1e-6), (2.0, 0.99, 1.0), (0.0, 1.0 - 1e-12, 1.0 + 1e-12)):
        notch = RateNotch(25.0, 10.0, 500.0)
        y = np.array([notch(np.full(3, 1.0 + math.sin(2.0 * math.pi * f_hz * s)))[0] for s in t])
        amplitude = np.ptp(y[1000:]) / 2.0 if f_hz > 0.0 else float(np.mean(y))
        assert low <= amplitude <= high, (f_hz, amplitude)


def test_three_seconds_of_lost_imu_samples_at_rest_leave_the_estimate_within_5_cm_and_no_update_rejected() -> None:
    """A cut line: the filter coasts across the gap (``Estimator._coast``) instead of integrating one span of 3 s."""
    from fcs.control.sensing import vehicle_estimate
    from gcs_tools.sim.sensing import gnss_sample
    from sitl.sensors import FleetSensors

    profile = load_sensor_profile("rtk")
    sensors, estimate = FleetSensors(profile, [0], 1, INNER_US), vehicle_estimate(profile, INNER_US)
    x = np.zeros(12)
    x[8] = 0.3
    worst = 0.0
    for tau_us in range(0, 14_000_000, INNER_US):
        r = sensors.read(0, tau_us, x, np.zeros(3))
        if 6_000_000 <= tau_us < 9_000_000:
            continue
        estimate.feed(tau_us, r.accel, r.gyro, gnss_sample(r.fix), r.baro_m, r.mag)
        if tau_us >= 10_000_000:
            worst = max(worst, float(np.linalg.norm(estimate.x_hat[0:3])))
    assert estimate.rejected == {"baro": 0, "gnss_pos": 0, "gnss_vel": 0, "mag": 0}
    assert worst < 0.05, worst
