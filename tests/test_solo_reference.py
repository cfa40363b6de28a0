"""Solo modes (TAKEOFF, HOLD, LAND) fly the vehicle's own reference, whatever its formation slot."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.gains import load_controller_config
from fcs.control.graph import CommGraph
from fcs.control.offsets import FormationSlots
from fcs.control.vehicle import LEADER_FIELDS, FollowerController
from heliform.scenario import load_scenario


@pytest.mark.parametrize("index", [0, 3])
def test_in_solo_mode_the_position_error_is_own_position_minus_own_reference(index: int) -> None:
    scenario = load_scenario("paper")
    slots = FormationSlots([[0.0, -6.0, 0.0], [0.0, -2.0, 0.0], [0.0, 2.0, 0.0], [3.0, 6.0, -1.0]])
    graph = CommGraph(np.zeros((4, 4)), np.ones(4))
    controller = FollowerController(load_controller_config(), scenario.nominal, index, graph, slots)
    controller.set_solo(True)
    x = np.zeros(12)
    x[0:3] = [1.0, 2.0, -10.0]
    ref = np.zeros(LEADER_FIELDS)
    ref[0:3] = [1.5, 1.0, -9.0]
    controller.step(0, x, None, ref)
    np.testing.assert_allclose(controller.outer.errors[0:3], x[0:3] - ref[0:3], atol=1e-12)
