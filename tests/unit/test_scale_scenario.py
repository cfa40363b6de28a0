"""Scale scenarios (gcs_tools.sim.scale_scenario): any fleet size on a graph the law is stable on.

The paper's law couples each follower to its in-neighbours only, so its cost per vehicle does
not grow with the fleet; what does limit the size is the graph. A shallow tree (depth 2)
converges at every size, a chain of 16 does not (theory 13.5: errors build up along it).
"""

from __future__ import annotations

import numpy as np
import pytest

from fcs.control.graph import CommGraph
from gcs_tools.sim.inprocess import run_inprocess
from gcs_tools.sim.metrics import formation_errors
from gcs_tools.sim.scale_scenario import scale_graph, write_scale_scenario
from heliform.scenario import load_scenario


def depth(adjacency: list[list[int]], leader: list[int]) -> int:
    """Longest hop count from the leader to a follower (every follower must be reached)."""
    n = len(leader)
    hops = {i: 1 for i in range(n) if leader[i]}
    while len(hops) < n:
        grown = {i: min(hops[j] for j in range(n) if adjacency[i][j] and j in hops) + 1
                 for i in range(n) if i not in hops and any(adjacency[i][j] and j in hops for j in range(n))}
        assert grown, "a follower the leader does not reach"
        hops.update(grown)
    return max(hops.values())


@pytest.mark.parametrize(("n", "hubs", "tree_depth"), [(1, 1, 1), (2, 2, 1), (4, 2, 2), (5, 3, 2), (16, 4, 2),
                                                       (64, 8, 2)])
def test_the_tree_graph_reaches_every_follower_in_at_most_two_hops(n: int, hubs: int, tree_depth: int) -> None:
    adjacency, leader = scale_graph(n)
    assert sum(leader) == hubs
    assert depth(adjacency, leader) == tree_depth
    CommGraph(np.array(adjacency, float), np.array(leader, float))  # raises without a spanning tree


def test_the_chain_graph_is_as_deep_as_the_fleet() -> None:
    adjacency, leader = scale_graph(16, "chain")
    assert depth(adjacency, leader) == 16


@pytest.mark.parametrize(("n", "graph"), [(0, "tree"), (65, "tree"), (4, "ring")])
def test_a_size_or_graph_outside_the_generator_is_refused(n: int, graph: str) -> None:
    with pytest.raises(ValueError):
        scale_graph(n, graph)


@pytest.mark.parametrize("n", [2, 16, 64])
def test_a_scale_scenario_loads_with_n_followers_on_a_grid_4_m_apart(tmp_path, n: int) -> None:
    scenario = load_scenario(write_scale_scenario(tmp_path / f"scale{n}.toml", n))
    assert scenario.n == n and scenario.name == f"scale{n}"
    slots = np.asarray(scenario.slots_ned_m)
    gaps = np.linalg.norm(slots[:, None, :] - slots[None, :, :], axis=2) + np.eye(n) * 1e9
    assert gaps.min() == pytest.approx(4.0)


def test_sixteen_followers_on_the_tree_form_up_and_on_a_chain_they_do_not(tmp_path) -> None:
    after = {}
    for graph in ("tree", "chain"):
        scenario = load_scenario(write_scale_scenario(tmp_path / f"{graph}.toml", 16, graph))
        rec = run_inprocess(scenario, duration_s=12.0)
        errors = formation_errors(rec)
        assert np.isfinite(errors).all()
        after[graph] = errors[rec.t > 10.0].max(axis=0)
    assert after["tree"].max() < 1e-3, after["tree"]
    assert after["chain"].max() > 0.1, after["chain"]
    # the chain's error grows along it: the last four followers are off by more than the first four
    assert after["chain"][-4:].mean() > 3 * after["chain"][:4].mean(), after["chain"]
