"""The in-process sensing of a fleet (gcs_tools/sim/sensing.py): one compiled call per IMU sample for every
follower gives what a sensor read and a ``VehicleEstimate.feed`` per vehicle give, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_tools.sim.sensing import FleetSensing
from heliform import jit
from heliform.scenario import load_scenario
from sitl.disturbances import disturbance_from_table
from sitl.fleet import FleetPlant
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
