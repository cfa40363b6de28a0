"""The ``previous`` neighbour rule: prediction over one outer period, its config, its cost."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.prediction import predict_shared, velocity_difference
from heliform.config import ConfigError, Table
from heliform.controller_config import load_controller_config
from tests.support import scenario_run


def constant_acceleration_row(t: float, fields: int) -> np.ndarray:
    p0, v0, a = np.array([1.0, -2.0, -10.0]), np.array([0.5, 0.25, -1.0]), np.array([0.2, -0.4, 0.1])
    row = np.concatenate([p0 + v0 * t + 0.5 * a * t * t, v0 + a * t, a])
    return np.append(row, 0.7) if fields == 10 else row


@pytest.mark.parametrize("fields", [9, 10])
def test_prediction_is_exact_for_constant_acceleration_and_keeps_the_heading(fields):
    before = constant_acceleration_row(2.0, fields)
    predicted = predict_shared(before, 0.005, before[6:9])
    np.testing.assert_allclose(predicted, constant_acceleration_row(2.005, fields), rtol=0, atol=1e-12)
    assert predicted is not before


def test_prediction_works_in_place_on_neighbour_rows():
    rows = np.stack([constant_acceleration_row(t, 9) for t in (0.0, 1.0, 3.0)])
    want = np.stack([constant_acceleration_row(t + 0.01, 9) for t in (0.0, 1.0, 3.0)])
    assert predict_shared(rows, 0.01, rows[:, 6:9], rows) is rows
    np.testing.assert_allclose(rows, want, atol=1e-12)


def test_the_prediction_acceleration_is_the_velocity_backward_difference_and_zero_at_the_first_tick():
    out = np.full(3, np.nan)
    np.testing.assert_array_equal(velocity_difference(np.array([1.0, 2.0, 3.0]), None, 0.005, out), 0.0)
    velocity_difference(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.99, 3.005]), 0.005, out)
    np.testing.assert_allclose(out, [0.0, 2.0, -1.0])


def test_an_unknown_neighbour_rule_is_refused_naming_the_field_and_line():
    override = Table.from_text('[controller]\n\n[controller.neighbours]\ntick = "sometimes"\n',
                               source="s.toml").table("controller")
    with pytest.raises(ConfigError) as info:
        load_controller_config(override)
    assert "neighbours.tick" in str(info.value) and "s.toml:4" in str(info.value)


@pytest.mark.slow
def test_a_one_tick_communication_delay_costs_accuracy_but_the_paper_formation_still_converges():
    _, same = scenario_run("paper")
    _, delayed = scenario_run("paper", overrides=(("neighbour_tick", "previous"),))
    assert delayed["time_to_0p1m_s"] == pytest.approx(same["time_to_0p1m_s"], abs=0.1)
    # measured 7.6e-4 m against 2.6e-4 m
    assert 1.5 * same["formation_error_max_after_15s_m"] < delayed["formation_error_max_after_15s_m"] < 1.5e-3
