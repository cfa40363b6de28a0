"""What the world's IMUs sense across a ground contact (sitl.contact_motion): the interval's mean motion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from heliform.airframe import load_airframe
from heliform.kinematics import rotation
from sitl.contact_motion import contact_motion, mean_body_rate
from sitl.fleet import FleetPlant
from sitl.trim import hover_trim

pytestmark = pytest.mark.unit
AIRFRAME = load_airframe("xcell60")
IMU_DT = 2e-3  # the world's IMU period (500 Hz) over a 1 kHz plant


def body_to_ned(euler) -> np.ndarray:
    R = np.empty((3, 3))
    rotation(*euler, R)
    return R


@pytest.mark.parametrize(("euler_prev", "rate_b", "dt_s"), [
    ([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], 2e-3),            # still
    ([0.03, -0.02, 0.3], [-15.0, 10.0, 0.0], 2e-3),      # the ground levelling a 2 deg tilt in 2 ms
    ([0.1, 0.2, -2.0], [0.4, -0.3, 1.2], 0.01),          # any turn
    ([0.0, 0.0, 3.1], [0.0, 0.0, 5.0], 0.02),            # across psi = pi
])
def test_the_mean_body_rate_turns_the_previous_attitude_into_the_current_one(euler_prev, rate_b, dt_s) -> None:
    R0 = body_to_ned(euler_prev)
    R1 = R0 @ Rotation.from_rotvec(np.array(rate_b) * dt_s).as_matrix()  # body-frame rate: R' = R [w]x
    euler = Rotation.from_matrix(R1).as_euler("ZYX")[::-1]
    out = np.empty(3)
    mean_body_rate(np.array(euler_prev), euler, dt_s, out)
    assert out == pytest.approx(rate_b, abs=1e-9)


def test_a_fleet_in_free_flight_reads_its_instantaneous_motion_unchanged() -> None:
    x = np.random.default_rng(1).normal(size=(3, 12))
    a = np.ones((3, 3))
    assert contact_motion(x, x + 0.1, IMU_DT, np.zeros(3, dtype=bool), a) is x
    assert np.all(a == 1.0)


def test_a_touchdown_at_0p4_m_s_with_a_2_deg_tilt_is_felt_the_sensed_motion_integrates_to_the_truth() -> None:
    """Integrating the sensed accelerations and rates over every IMU sample of the touchdown gives the true
    velocity and attitude at its end; the dynamics' own acceleration and rates miss the stop and the levelling."""
    x0 = np.zeros((1, 12))
    x0[0, 2], x0[0, 5], x0[0, 6], x0[0, 7], x0[0, 8] = -0.004, 0.4, 0.03, -0.02, 0.5  # 4 mm up, falling
    u = hover_trim(AIRFRAME).inputs() * np.array([0.9, 1.0, 1.0, 1.0])  # below the weight: held once down
    plant = FleetPlant([AIRFRAME], x0, dt=1e-3, u0=u[None, :], ground=True)
    plant.touched[:] = False
    v_sensed, R_sensed = x0[0, 3:6].copy(), body_to_ned(x0[0, 6:9])
    v_dynamics, R_dynamics = v_sensed.copy(), R_sensed.copy()
    prev = plant.x.copy()
    for _ in range(10):  # 20 ms
        for _ in range(2):
            plant.step(u[None, :])
        a = plant.derivative_now()[:, 3:6]
        v_dynamics = v_dynamics + a[0] * IMU_DT
        R_dynamics = R_dynamics @ Rotation.from_rotvec(plant.x[0, 9:12] * IMU_DT).as_matrix()
        sensed = contact_motion(plant.x, prev, IMU_DT, plant.touched, a)
        v_sensed = v_sensed + a[0] * IMU_DT
        R_sensed = R_sensed @ Rotation.from_rotvec(sensed[0, 9:12] * IMU_DT).as_matrix()
        prev[:] = plant.x
        plant.touched[:] = False
    assert plant.on_ground[0] and np.all(plant.x[0, 3:6] == 0.0) and plant.x[0, 6] == plant.x[0, 7] == 0.0
    # exact across the contact; the free fall before it integrates its instantaneous values (Euler, 2 ms)
    assert v_sensed == pytest.approx(np.zeros(3), abs=1e-6)
    assert np.abs(R_sensed - body_to_ned(plant.x[0, 6:9])).max() < 1e-5
    assert v_dynamics[2] > 0.35  # what the IMU read before: still falling at the touchdown speed
    tilt_left = math.degrees(math.acos(min(1.0, R_dynamics[2, 2])))
    assert tilt_left > 1.5  # and still tilted by about the 2 deg the ground took out


def test_a_vehicle_held_on_the_ground_senses_no_motion() -> None:
    u = hover_trim(AIRFRAME).inputs() * np.array([0.9, 1.0, 1.0, 1.0])
    x0 = np.zeros((1, 12))
    x0[0, 8] = 0.3
    plant = FleetPlant([AIRFRAME], x0, dt=1e-3, u0=u[None, :], ground=True)
    prev = plant.x.copy()
    plant.step(u[None, :])
    plant.step(u[None, :])
    a = plant.derivative_now()[:, 3:6]
    sensed = contact_motion(plant.x, prev, IMU_DT, plant.touched, a)
    assert plant.touched[0]
    assert np.all(a == 0.0) and np.all(sensed[0, 9:12] == 0.0)
