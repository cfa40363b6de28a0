"""Solo modes (TAKEOFF, HOLD, LAND) fly the vehicle's own reference, whatever its formation slot."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.graph import CommGraph
from fcs.control.offsets import FormationSlots
from fcs.control.vehicle import LEADER_FIELDS, FollowerController
from heliform.controller_config import load_controller_config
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


def test_the_degree_term_kept_with_the_graph_gives_the_law_what_it_would_compute_itself() -> None:
    """FollowerController passes c_i = sum_j a_ij + a_i0, computed when the graph is set, to the
    outer law; a graph change updates it, and the command is the one the law gives without it."""
    scenario = load_scenario("paper")
    slots = FormationSlots(scenario.slots_ned_m)
    x = np.zeros(12)
    x[0:6] = [1.0, 2.0, -10.0, 0.1, 0.0, -0.2]
    nb = np.zeros((2, 9))
    nb[:, 0:3] = [[2.0, 2.0, -10.0], [0.5, -1.0, -9.5]]
    leader = np.zeros(LEADER_FIELDS)
    leader[0:3] = [0.0, 0.0, -10.0]
    weighted = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0.5, 2.0, 0, 0], [0, 0, 1, 0]], dtype=float)
    for adjacency, leader_w in ((scenario.adjacency, scenario.leader_links), (weighted, np.ones(4))):
        graph = CommGraph(adjacency, leader_w)
        kept = FollowerController(load_controller_config(), scenario.nominal, 2, graph, slots)
        assert kept.c_i == pytest.approx(adjacency[2].sum() + leader_w[2])
        kept.step(0, x, nb, leader)
        own = FollowerController(load_controller_config(), scenario.nominal, 2, graph, slots)
        delta, delta_dot, delta_ddot = slots.sample(0.0)
        cmd = own.outer.step(x, 2, delta, delta_dot, delta_ddot, nb, own.neighbours, own.nb_w, own.a_i0, leader,
                             float(leader[9]))
        np.testing.assert_array_equal(kept.outer.work, own.outer.work)
        assert cmd[0] == kept.u[0]
    kept.set_graph(CommGraph(scenario.adjacency, scenario.leader_links))
    assert kept.c_i == pytest.approx(scenario.adjacency[2].sum() + scenario.leader_links[2])
