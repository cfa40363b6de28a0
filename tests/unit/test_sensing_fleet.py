"""The in-process sensing of a fleet (gcs_tools/sim/sensing.py): one compiled call per IMU sample for every
follower gives what a sensor read and a ``VehicleEstimate.feed`` per vehicle give, bit for bit; and a compiled
``VehicleEstimate.feed`` gives what its numpy reference path gives."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fcs.control.sensing import GnssSample, vehicle_estimate
from gcs_tools.sim.sensing import FleetSensing
from heliform import jit
from heliform.scenario import load_scenario
from heliform.sensor_profiles import load_sensor_profile
from sitl.disturbances import disturbance_from_table
from sitl.fleet import FleetPlant
from sitl.sensors import FleetSensors
from sitl.start_state import initial_states

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="the fleet's call runs only on the compiled kernels")

INNER_US = 2000


def _fly(fused: bool, seconds: float) -> tuple[FleetSensing, np.ndarray]:
    """paper-rtk's 4 followers on the rtk sensors: the pre-roll, then ``seconds`` of the plant on its start inputs
    (falling and tumbling slowly under the gusts), the sensing at every inner sample; the estimates flown on."""
    scenario = load_scenario("paper-rtk")
    x0 = initial_states(scenario)
    plant = FleetPlant([scenario.true_airframe] * 4, x0, dt=1e-3,
                       disturbance=disturbance_from_table(scenario.root, 4, 1, 1e-3))
    sensing = FleetSensing.build("rtk", 4, 1, INNER_US, g=scenario.true_airframe.g_mps2, fused=fused)
    sensing.preroll(plant.x)
    u = plant.u_applied.copy()
    x_hat = []
    for k in range(round(seconds * 1000)):
        if (k * 1000) % INNER_US == 0:
            sensing.step(k * 1000, plant)
            x_hat.append(sensing.x_hat.copy())
        plant.step(u)
    return sensing, np.array(x_hat)


def test_the_fleet_call_gives_the_per_vehicle_feeds_estimates_and_records_bit_for_bit():
    fused, x_fused = _fly(True, 3.0)
    alone, x_alone = _fly(False, 3.0)
    assert x_fused.shape == (1500, 4, 12)
    assert np.array_equal(x_fused, x_alone)
    assert np.abs(x_fused[-1, :, 0:3] - x_fused[0, :, 0:3]).max() > 1.0  # the vehicles moved: a real flight
    for a, b in zip(fused.estimates, alone.estimates, strict=True):
        assert np.array_equal(a.estimator.nominal, b.estimator.nominal)
        assert np.array_equal(a.estimator.P, b.estimator.P)
        assert a.estimator.updates == b.estimator.updates > 200  # 10 Hz fixes, 50 Hz magnetometer
        assert a.samples == b.samples == 1500 + fused.preroll_us // INNER_US
    assert fused.summary() == alone.summary()
    assert np.array_equal(fused.sensors.imu_state, alone.sensors.imu_state)  # the IMUs' bias walks


@pytest.mark.parametrize(("profile", "latency_s"), [("rtk", 0.05), ("standard", 0.11), ("standard", 0.0)])
def test_a_compiled_feed_gives_the_numpy_paths_estimates_record_and_history(profile, latency_s):
    """One follower of paper-rtk's fleet for 3 s (pre-roll, alignment, late fixes rewound, baro and magnetometer
    samples) fed to two ``VehicleEstimate``s, one on the compiled kernels (``fcs.control.eskf_fusion``, the book and
    ring of ``eskf_book``), one on the numpy reference path: the same estimates to 1e-9, the same record of the
    innovations (test ratios to 1e-6, rejections exactly), the same last innovations and the same history."""
    prof = load_sensor_profile(profile)
    prof = dataclasses.replace(prof, gnss=dataclasses.replace(prof.gnss, latency_s=latency_s))
    scenario = load_scenario("paper-rtk")
    plant = FleetPlant([scenario.true_airframe], initial_states(scenario)[0:1], dt=1e-3,
                       disturbance=disturbance_from_table(scenario.root, 1, 1, 1e-3))
    sensors = FleetSensors(prof, [0], 1, INNER_US)
    compiled, plain = vehicle_estimate(prof, INNER_US), vehicle_estimate(prof, INNER_US)
    plain.estimator.compiled = False
    u, x_c, x_p = plant.u_applied.copy(), [], []
    for k in range(round((3.0 + sensors.preroll_us * 1e-6) * 1000)):
        tau_us = k * 1000
        if tau_us % INNER_US == 0:
            held = tau_us < sensors.preroll_us
            x, a = (plant.x[0], np.zeros(3)) if held else (plant.x[0], plant.derivative_now()[0, 3:6])
            r = sensors.read(0, tau_us, x, a)
            fix = None if r.fix is None else GnssSample(r.fix.t_valid_s, r.fix.p_ned, r.fix.v_ned, r.fix.eph_m,
                                                         r.fix.epv_m, r.fix.sacc_mps)
            for est, out in ((compiled, x_c), (plain, x_p)):
                est.feed(tau_us, r.accel, r.gyro, fix, r.baro_m, r.mag, record=not held)
                out.append(est.x_hat.copy())
        if tau_us >= sensors.preroll_us:
            plant.step(u)
    assert compiled.estimator.compiled and not plain.estimator.compiled and compiled.aligned
    np.testing.assert_allclose(np.array(x_c), np.array(x_p), rtol=0, atol=1e-9)
    assert compiled.rejected == plain.rejected
    assert compiled.ratio_max.keys() == plain.ratio_max.keys()
    np.testing.assert_allclose(list(compiled.ratio_max.values()), list(plain.ratio_max.values()), rtol=1e-6)
    assert max(compiled.ratio_max.values()) > 0.0 and compiled.estimator.updates == plain.estimator.updates > 150
    for key, inn in plain.estimator.innovations.items():
        other = compiled.estimator.innovations[key]
        assert (other.t_s, other.accepted) == (inn.t_s, inn.accepted)
        np.testing.assert_allclose(other.value, inn.value, rtol=1e-6, atol=1e-12)
    steps_c, steps_p = compiled.estimator.history(), plain.estimator.history()
    assert len(steps_c) == len(steps_p) > 20
    assert [(s.t_s, s.dt_s, [e[0] for e in s.events]) for s in steps_c] == [
        (s.t_s, s.dt_s, [e[0] for e in s.events]) for s in steps_p]
