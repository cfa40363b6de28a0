"""The ground contact model (sitl.ground) and FleetPlant's optional ground."""

from __future__ import annotations

import numpy as np
import pytest

from heliform.airframe import load_airframe
from sitl.fleet import FleetPlant
from sitl.ground import ground_contact, main_rotor_lift
from sitl.trim import hover_trim

AIRFRAME = load_airframe("xcell60")


def on_ground_plant(u: np.ndarray, psi: float = 0.0) -> FleetPlant:
    x0 = np.zeros((1, 12))
    x0[0, 8] = psi
    return FleetPlant([AIRFRAME], x0, dt=1e-3, u0=u[None, :], ground=True)


def test_a_vehicle_on_the_ground_with_zero_thrust_stays_at_z_0_exactly_for_2_s():
    u = np.zeros(4)
    plant = on_ground_plant(u, psi=0.3)
    for _ in range(2000):
        plant.step(u[None, :])
    assert plant.x[0, 2] == 0.0
    assert np.all(plant.x[0, 3:6] == 0.0)
    assert np.all(plant.x[0, 9:12] == 0.0)
    assert plant.x[0, 6] == 0.0 and plant.x[0, 7] == 0.0
    assert plant.x[0, 8] == 0.3
    assert plant.on_ground[0]


def test_hover_thrust_minus_5_percent_keeps_the_vehicle_on_the_ground_for_1_s():
    u = hover_trim(AIRFRAME).inputs() * np.array([0.95, 1.0, 1.0, 1.0])
    plant = on_ground_plant(u)
    for _ in range(1000):
        plant.step(u[None, :])
    assert plant.x[0, 2] == 0.0
    assert plant.on_ground[0]


def test_hover_thrust_plus_5_percent_lifts_off_and_climbs_2_mm_in_0_1_s():
    # net upward acceleration about 0.05 g = 0.49 m/s^2: z(0.1 s) = -0.5 * 0.49 * 0.01 = -2.4 mm
    u = hover_trim(AIRFRAME).inputs() * np.array([1.05, 1.0, 1.0, 1.0])
    plant = on_ground_plant(u)
    assert plant.on_ground[0]
    for _ in range(100):
        plant.step(u[None, :])
    assert plant.x[0, 2] < -2.0e-3
    assert plant.x[0, 5] < -0.04
    assert not plant.on_ground[0]


def test_a_vehicle_reaching_the_ground_is_held_level_at_rest_with_its_heading_kept():
    x = np.array([[3.0, -2.0, 0.004, 1.0, 0.5, 2.0, 0.1, -0.2, 0.7, 0.3, -0.4, 0.5]])
    on_ground = np.zeros(1, dtype=bool)
    ground_contact(x, x - 0.001, np.zeros((1, 4)), AIRFRAME.vector()[None, :], on_ground)
    np.testing.assert_array_equal(x[0], [3.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0])
    assert on_ground[0]


def test_a_vehicle_already_on_the_ground_keeps_north_east_and_heading_of_the_step_start():
    before = np.array([[3.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0]])
    x = before + np.array([[1e-7, -1e-7, 5e-6, 0.0, 0.0, 0.01, 1e-6, 0.0, 1e-6, 0.0, 0.0, 0.002]])
    on_ground = np.ones(1, dtype=bool)
    ground_contact(x, before, np.zeros((1, 4)), AIRFRAME.vector()[None, :], on_ground)
    np.testing.assert_array_equal(x, before)


def test_a_vehicle_moving_up_below_the_ground_is_left_alone():
    x = np.array([[0.0, 0.0, 0.01, 0.0, 0.0, -1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0]])
    before = x.copy()
    on_ground = np.ones(1, dtype=bool)
    ground_contact(x, x, np.zeros((1, 4)), AIRFRAME.vector()[None, :], on_ground)
    np.testing.assert_array_equal(x, before)
    assert not on_ground[0]


def test_a_lifting_vehicle_pushed_down_gets_only_the_normal_reaction():
    u = np.array([[60.0, 0.0, 0.0, 0.0]])
    assert AIRFRAME.mass_kg * AIRFRAME.g_mps2 < 60.0  # 48.07 N
    x = np.array([[0.0, 0.0, 0.002, 1.0, 0.0, 0.3, 0.05, 0.0, 0.0, 0.1, 0.0, 0.0]])
    on_ground = np.zeros(1, dtype=bool)
    ground_contact(x, x, u, AIRFRAME.vector()[None, :], on_ground)
    np.testing.assert_array_equal(x[0], [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.1, 0.0, 0.0])
    assert on_ground[0]


@pytest.mark.parametrize(
    ("phi", "theta", "a", "b", "expected"),
    [
        (0.0, 0.0, 0.0, 0.0, 50.0),
        (0.0, 0.0, 0.2, 0.1, 50.0 * np.cos(0.2) * np.cos(0.1)),
        (0.3, 0.0, 0.0, 0.0, 50.0 * np.cos(0.3)),
        (0.0, 0.4, 0.0, 0.0, 50.0 * np.cos(0.4)),
    ],
)
def test_main_rotor_lift_is_the_upward_component_of_the_rotor_force(phi, theta, a, b, expected):
    x = np.zeros(12)
    x[6], x[7] = phi, theta
    assert main_rotor_lift(x, np.array([50.0, 3.0, a, b])) == pytest.approx(expected, rel=1e-12)


def test_fleet_plant_without_ground_lets_a_vehicle_fall_through_z_0_as_before():
    plant = FleetPlant([AIRFRAME], np.zeros((1, 12)), dt=1e-3, u0=np.zeros((1, 4)))
    for _ in range(100):
        plant.step(np.zeros((1, 4)))
    assert plant.x[0, 2] == pytest.approx(0.5 * AIRFRAME.g_mps2 * 0.1**2, rel=1e-9)
    assert not plant.on_ground.any()
