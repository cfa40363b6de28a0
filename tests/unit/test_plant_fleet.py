"""The fleet plant (sitl.fleet.FleetPlant): clock, disturbance hold, derivative, fleet = singles."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from heliform.airframe import load_airframe
from sitl.disturbances import FilteredNoise, PaperGust, PaperTorque, SteadyWind, Sum
from sitl.fleet import FleetPlant
from sitl.model import derivative_reference
from sitl.trim import hover_trim

AIRFRAME = load_airframe()
TRIM = hover_trim(AIRFRAME)
N = 4


def hover_fleet(n: int = N, **kwargs) -> FleetPlant:
    x0 = np.stack([TRIM.state(p_ned=(2.0 * i, -1.0 * i, -10.0)) for i in range(n)])
    return FleetPlant([AIRFRAME] * n, x0, **kwargs)


def trim_inputs(n: int = N) -> np.ndarray:
    return np.tile(TRIM.inputs(), (n, 1))


def test_time_advances_by_whole_steps_from_t0():
    plant = hover_fleet(dt=2e-3, t0=5.0)
    for _ in range(1500):
        plant.step(trim_inputs())
    assert plant.steps == 1500
    assert plant.t == 5.0 + 1500 * 2e-3  # computed as t0 + k dt, no accumulated round-off


def test_state_array_is_updated_in_place_so_a_reader_can_keep_it():
    plant = hover_fleet(disturbance=PaperGust())
    x = plant.x
    plant.step(trim_inputs())
    assert plant.x is x
    assert np.abs(x[:, 3:6]).max() > 0.0


def test_step_holds_the_disturbance_sampled_at_the_start_of_the_step():
    plant = hover_fleet(disturbance=Sum([PaperGust(), PaperTorque()]))
    for _ in range(10):
        plant.step(trim_inputs())
    t_start = plant.t
    expected = Sum([PaperGust(), PaperTorque()]).sample(t_start, plant.x[:, 0:3], plant.x[:, 3:6]).copy()
    plant.step(trim_inputs())
    np.testing.assert_array_equal(plant.last_disturbance.acc_ned, expected.acc_ned)
    np.testing.assert_array_equal(plant.last_disturbance.tau_b, expected.tau_b)


def test_a_step_handed_the_plants_own_disturbance_now_holds_it_and_the_next_sample_leaves_it_intact():
    plant = hover_fleet(disturbance=Sum([PaperGust(), PaperTorque()]))
    for _ in range(10):
        plant.step(trim_inputs())
    now = plant.disturbance_now()
    expected = now.copy()
    plant.step(trim_inputs(), now)
    np.testing.assert_array_equal(plant.last_disturbance.acc_ned, expected.acc_ned)
    np.testing.assert_array_equal(plant.last_disturbance.tau_b, expected.tau_b)
    later = plant.disturbance_now()  # a new sample must not overwrite what the last step held
    assert later is not plant.last_disturbance
    np.testing.assert_array_equal(plant.last_disturbance.acc_ned, expected.acc_ned)
    assert not np.array_equal(later.acc_ned, expected.acc_ned)


def test_derivative_now_matches_the_reference_with_the_current_disturbance():
    airframe = dataclasses.replace(AIRFRAME, drag_kg_per_m=0.8)
    d = Sum([PaperGust(), PaperTorque(), SteadyWind([3.0, -2.0, 0.0])])
    x0 = np.stack([TRIM.state()] * N)
    x0[:, 3:6] = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, -1.0], [1.0, 1.0, 1.0]]
    plant = FleetPlant([airframe] * N, x0, disturbance=d)
    u = trim_inputs() + np.array([2.0, 0.1, 0.01, -0.02])
    for _ in range(25):
        plant.step(u)
    xdot = plant.derivative_now()
    sample = Sum([PaperGust(), PaperTorque(), SteadyWind([3.0, -2.0, 0.0])]).sample(
        plant.t, plant.x[:, 0:3], plant.x[:, 3:6]
    )
    for i in range(N):
        ref = derivative_reference(
            plant.x[i],
            plant.u_applied[i],
            airframe.vector(),
            sample.acc_ned[i],
            sample.tau_b[i],
            sample.wind_ned[i],
        )
        np.testing.assert_allclose(xdot[i], ref, rtol=1e-12, atol=1e-12)
    # explicit inputs are used instead: 1 N more main thrust along the thrust direction R [-sa, sb, -ca cb]
    bigger = plant.derivative_now(plant.u_applied + np.array([1.0, 0.0, 0.0, 0.0]))
    phi, theta = plant.x[:, 6], plant.x[:, 7]
    a, b = plant.u_applied[:, 2], plant.u_applied[:, 3]
    down = np.sin(theta) * np.sin(a) + np.sin(phi) * np.cos(theta) * np.sin(b)
    down -= np.cos(phi) * np.cos(theta) * np.cos(a) * np.cos(b)
    np.testing.assert_allclose((bigger - xdot)[:, 5], down / airframe.mass_kg, rtol=1e-9)


def test_derivative_now_does_not_disturb_the_stochastic_sequence():
    def run(probe: bool) -> np.ndarray:
        plant = hover_fleet(disturbance=FilteredNoise([1.0, 1.0, 0.5], 1.5, N, seed=4))
        for _ in range(200):
            if probe:
                plant.derivative_now()
            plant.step(trim_inputs())
        return plant.x.copy()

    np.testing.assert_array_equal(run(False), run(True))


def test_a_fleet_of_n_flies_exactly_like_n_single_vehicle_plants():
    airframes = [dataclasses.replace(AIRFRAME.perturbed(mass=0.02 * i), drag_kg_per_m=0.5) for i in range(N)]
    wind = SteadyWind([4.0, 1.0, 0.0])
    x0 = np.stack([TRIM.state(p_ned=(i, 0.0, -10.0)) for i in range(N)])
    rng = np.random.default_rng(3)
    commands = trim_inputs() + rng.normal(0.0, 1.0, (300, N, 4)) * [1.0, 0.2, 0.01, 0.01]
    fleet = FleetPlant(airframes, x0, disturbance=wind)
    singles = [FleetPlant([airframes[i]], x0[i : i + 1], disturbance=wind) for i in range(N)]
    for u in commands:
        fleet.step(u)
        for i, single in enumerate(singles):
            single.step(u[i : i + 1])
    assert np.array_equal(fleet.x, np.concatenate([s.x for s in singles]))
    assert np.abs(fleet.x[:, 3:6]).max() > 0.1


def test_default_initial_inputs_are_the_hover_trim_through_the_servo_delay():
    delayed = dataclasses.replace(AIRFRAME, servo_delay_s=0.04)
    plant = FleetPlant([delayed], TRIM.state()[None, :])
    for _ in range(40):
        plant.step(np.zeros((1, 4)))  # rotor off, but not before the delay has passed
        np.testing.assert_allclose(plant.u_applied[0], TRIM.inputs(), rtol=0, atol=1e-12)
    assert np.linalg.norm(plant.x[0, 3:6]) < 1e-9
    plant.step(np.zeros((1, 4)))
    np.testing.assert_array_equal(plant.u_applied[0], 0.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"x0": np.zeros((3, 12))}, r"x0 has shape \(3, 12\)"),
        ({"x0": np.full((N, 12), np.nan)}, "finite"),
        ({"dt": 0.0}, "dt"),
        ({"disturbance": FilteredNoise([1.0, 1.0, 0.5], 1.5, N, dt=2e-3)}, "step of 0.002 s"),
    ],
)
def test_bad_construction_is_rejected_with_a_reason(kwargs, message):
    args = {"airframes": [AIRFRAME] * N, "x0": np.stack([TRIM.state()] * N)} | kwargs
    with pytest.raises(ValueError, match=message):
        FleetPlant(**args)


def test_wind_on_airframes_without_drag_warns_that_it_has_no_effect():
    x0 = np.stack([TRIM.state()] * N)
    with pytest.warns(UserWarning, match="no effect"):
        FleetPlant([AIRFRAME] * N, x0, disturbance=SteadyWind([5.0, 0.0, 0.0]))
    draggy = dataclasses.replace(AIRFRAME, drag_kg_per_m=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        FleetPlant([draggy] * N, x0, disturbance=SteadyWind([5.0, 0.0, 0.0]))
        FleetPlant([AIRFRAME] * N, x0, disturbance=PaperGust())
