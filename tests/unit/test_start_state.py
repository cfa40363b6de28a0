"""The one start state of both runners (:mod:`sitl.start_state`)."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.trajectory import trajectory_from_spec
from heliform.scenario import available_scenarios, load_scenario
from heliform.trajectory_spec import parse_trajectory
from sitl.start_state import initial_states


@pytest.mark.parametrize("name", available_scenarios())
def test_initial_states_start_at_the_leaders_trajectory_and_the_ground_start_only_zeroes_z(name):
    scenario = load_scenario(name)
    leader = trajectory_from_spec(parse_trajectory(scenario.table("leader")))
    p0 = leader.sample(0.0)[0:3]  # the controllers' leader at t = 0
    expected = np.zeros((scenario.n, 12))
    expected[:, 0:3] = p0 + scenario.slots_ned_m + scenario.initial_offsets_ned_m
    np.testing.assert_array_equal(initial_states(scenario), expected)
    ground = initial_states(scenario, "ground")
    expected[:, 2] = 0.0
    np.testing.assert_array_equal(ground, expected)


def test_an_unknown_start_is_refused():
    with pytest.raises(ValueError, match="expected one of"):
        initial_states(load_scenario("paper"), "orbit")
