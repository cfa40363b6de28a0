"""Actuators (sitl.actuators): saturation, NaN guard, delay, slew-rate limits, flapping lag."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from heliform.airframe import load_airframe
from sitl.actuators import Actuators

BASE = load_airframe()
DT = 1e-3
HOVER = np.array([[48.0, 2.4, 0.017, 0.008]])


def make(dt: float = DT, **fields: float) -> Actuators:
    act = Actuators([dataclasses.replace(BASE, **fields)], dt)
    act.reset(HOVER)
    return act


@pytest.mark.parametrize(
    ("command", "applied"),
    [
        ([150.0, 2.4, 0.017, 0.008], [120.0, 2.4, 0.017, 0.008]),
        ([-5.0, 2.4, 0.017, 0.008], [0.0, 2.4, 0.017, 0.008]),
        ([48.0, 20.0, 0.017, 0.008], [48.0, 15.0, 0.017, 0.008]),
        ([48.0, -20.0, 0.017, 0.008], [48.0, -15.0, 0.017, 0.008]),
        ([48.0, 2.4, 0.5, -0.5], [48.0, 2.4, 0.35, -0.35]),
        ([math.inf, -math.inf, -math.inf, math.inf], [120.0, -15.0, -0.35, 0.35]),
        ([60.0, -3.0, 0.1, -0.2], [60.0, -3.0, 0.1, -0.2]),
    ],
)
def test_commands_are_saturated_to_the_airframe_limits(command, applied):
    act = make()
    np.testing.assert_array_equal(act.apply(np.array([command])), [applied])


def test_nan_command_repeats_the_previous_valid_command_per_channel():
    act = make()
    out = act.apply(np.array([[math.nan, math.nan, math.nan, math.nan]]))
    np.testing.assert_array_equal(out, HOVER)  # before any valid command: the reset value
    act.apply(np.array([[55.0, 3.0, 0.1, -0.1]]))
    out = act.apply(np.array([[math.nan, 1.0, math.nan, 0.2]]))
    np.testing.assert_array_equal(out, [[55.0, 1.0, 0.1, 0.2]])
    assert np.all(np.isfinite(out))


def test_servo_delay_holds_the_old_command_for_exactly_the_delay():
    act = make(servo_delay_s=0.03)
    assert act.n_delay[0] == 30
    step = np.array([[60.0, 3.0, 0.1, -0.1]])
    outputs = np.array([act.apply(step)[0].copy() for _ in range(40)])
    np.testing.assert_array_equal(outputs[:30], np.repeat(HOVER, 30, axis=0))
    np.testing.assert_array_equal(outputs[30:], np.repeat(step, 10, axis=0))


def test_slew_rate_limit_ramps_at_the_configured_rate():
    act = make(T_M_slew_N_per_s=100.0, T_T_slew_N_per_s=50.0, flap_slew_rad_per_s=1.0)
    cmd = np.array([[60.0, -2.6, 0.117, 0.008]])
    history = np.array([act.apply(cmd)[0].copy() for _ in range(200)])
    # after 50 steps of 1 ms: T_M +5 N, T_T -2.5 N, a +0.05 rad; b already there
    np.testing.assert_allclose(history[49], [53.0, -0.1, 0.067, 0.008], rtol=0, atol=1e-9)
    # each one reaches its target and stays: T_M after 120 steps, T_T after 100, a after 100
    assert history[118, 0] < 60.0
    np.testing.assert_allclose(history[119], cmd[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(history[-1], cmd[0], rtol=0, atol=1e-12)
    assert np.abs(np.diff(history[:, 0])).max() <= 100.0 * DT + 1e-12


@pytest.mark.parametrize("tau", [0.05, 0.07, 0.1])
def test_flapping_lag_reaches_63_percent_of_a_step_at_tau(tau):
    act = make(flap_tau_s=tau)
    target = np.array([[48.0, 2.4, 0.017 + 0.1, 0.008 - 0.2]])
    steps = round(tau / DT)
    for _ in range(steps):
        out = act.apply(target)
    fraction_a = (out[0, 2] - 0.017) / 0.1
    fraction_b = (out[0, 3] - 0.008) / -0.2
    assert abs(fraction_a - (1.0 - math.exp(-1.0))) < 1e-12
    assert abs(fraction_b - (1.0 - math.exp(-1.0))) < 1e-12
    np.testing.assert_array_equal(out[0, :2], target[0, :2])  # thrusts are not lagged


def test_stages_act_in_order_delay_then_slew_then_lag():
    act = make(servo_delay_s=0.01, flap_slew_rad_per_s=2.0, flap_tau_s=0.05)
    cmd = np.array([[48.0, 2.4, 0.217, 0.008]])
    a = np.array([act.apply(cmd)[0, 2] for _ in range(300)])
    assert np.all(a[:10] == 0.017)  # 10 steps of delay: nothing moves
    # then the slewed command ramps by 2 mrad per step for 100 steps, and the lag follows it
    slewed = np.minimum(0.017 + 0.002 * np.arange(1, 291), 0.217)
    lagged = np.empty(290)
    alpha = 1.0 - math.exp(-DT / 0.05)
    prev = 0.017
    for k in range(290):
        prev = prev + alpha * (slewed[k] - prev)
        lagged[k] = prev
    np.testing.assert_allclose(a[10:], lagged, rtol=0, atol=1e-12)


def test_reset_clips_the_initial_inputs_and_fills_every_stage():
    act = Actuators([dataclasses.replace(BASE, servo_delay_s=0.005, flap_tau_s=0.05)], DT)
    act.reset(np.array([[200.0, 0.0, 0.0, 0.0]]))
    np.testing.assert_array_equal(act.applied, [[120.0, 0.0, 0.0, 0.0]])
    out = act.apply(np.array([[50.0, 0.0, 0.0, 0.0]]))
    np.testing.assert_array_equal(out, [[120.0, 0.0, 0.0, 0.0]])  # delayed: still the reset value
    with pytest.raises(ValueError, match="finite"):
        act.reset(np.array([[math.nan, 0.0, 0.0, 0.0]]))


def test_each_vehicle_uses_its_own_airframe_limits_and_delays():
    airframes = [BASE, dataclasses.replace(BASE, T_M_max_N=80.0, servo_delay_s=0.002)]
    act = Actuators(airframes, DT)
    act.reset(np.repeat(HOVER, 2, axis=0))
    cmd = np.array([[100.0, 0.0, 0.0, 0.0], [100.0, 0.0, 0.0, 0.0]])
    first = act.apply(cmd).copy()
    act.apply(cmd)
    third = act.apply(cmd).copy()
    np.testing.assert_array_equal(first[:, 0], [100.0, 48.0])
    np.testing.assert_array_equal(third[:, 0], [100.0, 80.0])


def test_a_command_of_the_wrong_shape_is_rejected():
    act = make()
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        act.apply(np.zeros((2, 4)))
