"""Theory section 10 items 4, 5 and 9: power functions, thrust extraction, graph, gain guards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.control.fmnndo import ObserverGains
from fcs.control.graph import CommGraph, GraphError, chain_graph, paper_graph, star_graph, tree_graph
from fcs.control.nftsm import NftsmGains
from fcs.control.sig import sig
from fcs.control.thrust import saturate_specific_force, thrust_attitude
from heliform.kinematics import rotation

G = 9.81


@pytest.mark.parametrize(
    ("x", "gamma", "expected"),
    [
        (2.0, 0.5, math.sqrt(2.0)),
        (-2.0, 0.5, -math.sqrt(2.0)),
        (-3.0, 0.0, -1.0),
        (0.0, 0.0, 0.0),
        (0.0, 1.5, 0.0),
        (-0.5, 2.0, -0.25),
    ],
)
def test_sig_is_signed_power(x: float, gamma: float, expected: float) -> None:
    assert sig(x, gamma) == pytest.approx(expected, abs=1e-15)


def test_thrust_attitude_round_trip_reproduces_the_specific_force() -> None:
    rng = np.random.default_rng(4)
    R = np.zeros((3, 3))
    out = np.zeros(3)
    m_hat = 4.9
    worst = 0.0
    for _ in range(1000):
        u = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-20, -2)])
        psi = rng.uniform(-math.pi, math.pi)
        thrust_attitude(u, psi, m_hat, 1.5, out)
        rotation(out[1], out[2], psi, R)
        back = -(out[0] / m_hat) * R[:, 2]
        worst = max(worst, float(np.abs(back - u).max()))
    assert worst < 1e-12


def test_specific_force_is_clipped_to_the_theory_limits() -> None:
    u = np.array([10.0, -10.0, 5.0])
    saturate_specific_force(u, G, 0.5, -2.0, -0.3)
    np.testing.assert_allclose(u, [0.5 * G, -0.5 * G, -0.3 * G])
    u = np.array([0.0, 0.0, -50.0])
    saturate_specific_force(u, G, 0.5, -2.0, -0.3)
    assert u[2] == pytest.approx(-2.0 * G)


def test_paper_graph_has_the_theory_spectrum() -> None:
    graph = paper_graph()
    np.testing.assert_allclose(sorted(np.linalg.eigvals(graph.H).real), [1, 1, 2, 2], atol=1e-12)
    assert graph.sigma_min() == pytest.approx(0.481, abs=5e-4)
    assert [graph.weight(i) for i in range(4)] == [1.0, 1.0, 2.0, 2.0]
    assert list(graph.in_neighbours(2)) == [0, 1]


def test_graph_with_a_follower_unreachable_from_the_leader_is_rejected_naming_it() -> None:
    A = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0]], dtype=float)  # follower 3 hears nobody
    with pytest.raises(GraphError, match=r"follower\(s\) 3 cannot be reached"):
        CommGraph(A, np.array([1.0, 0.0, 0.0]))


def test_graph_cycle_without_the_leader_is_rejected() -> None:
    A = np.array([[0, 1], [1, 0]], dtype=float)
    with pytest.raises(GraphError, match="1, 2 cannot be reached"):
        CommGraph(A, np.zeros(2))


@pytest.mark.parametrize(
    ("adjacency", "leader", "message"),
    [
        ([[0, 1], [0, 0]], [1, 1, 0], "shape"),
        ([[1, 0], [0, 0]], [1, 1], "self-loop"),
        ([[0, -1], [0, 0]], [1, 1], ">= 0"),
        ([[0, np.nan], [0, 0]], [1, 1], "finite"),
    ],
)
def test_malformed_graph_is_rejected(adjacency, leader, message: str) -> None:
    with pytest.raises(GraphError, match=message):
        CommGraph(np.array(adjacency, dtype=float), np.array(leader, dtype=float))


def test_removing_an_edge_that_breaks_reachability_is_refused() -> None:
    graph = paper_graph()
    smaller = graph.without(2, 0)  # F3 still hears F2
    assert smaller.weight(2) == 1.0
    with pytest.raises(GraphError):
        graph.without(1, 0)  # F2 would hear nobody


@pytest.mark.parametrize("builder", [chain_graph, star_graph, tree_graph])
def test_standard_graphs_are_valid_for_sixteen_followers(builder) -> None:
    graph = builder(16)
    assert graph.n == 16
    assert graph.sigma_min() > 0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"gamma2": 1.0}, "gamma2"),
        ({"gamma2": 2.0}, "gamma2"),
        ({"gamma1": 1.4}, "gamma1"),
        ({"rho": 1.0}, "rho"),
        ({"rho": 0.0}, "rho"),
        ({"c1": 0.0}, "c1"),
        ({"c2": -1.0}, "c2"),
        ({"k1": 0.0}, "k1"),
        ({"k2": math.nan}, "k2"),
    ],
)
def test_nftsm_gain_guards_reject_singular_or_unstable_exponents(changes: dict, field: str) -> None:
    gains = {"c1": 0.5, "c2": 1.0, "gamma1": 2.0, "gamma2": 1.5, "k1": 1.5, "k2": 0.8, "rho": 0.5}
    gains.update(changes)
    with pytest.raises(ValueError, match=field):
        NftsmGains(**gains)


@pytest.mark.parametrize(("changes", "field"), [({"k1": 0.0}, "k1"), ({"k2": -1.0}, "k2"), ({"Gamma": -1.0}, "Gamma")])
def test_observer_gain_guards_reject_non_positive_gains(changes: dict, field: str) -> None:
    gains = {"k1": 3.0, "k2": 6.0, "k3": 3.0}
    gains.update(changes)
    with pytest.raises(ValueError, match=field):
        ObserverGains(**gains)


@pytest.mark.parametrize(("lost", "unreachable"), [({2}, None), ({0}, "2, 3"), ({1}, None), ({0, 3}, "2, 3")])
def test_a_lost_follower_leaves_a_graph_the_survivors_fly_or_names_who_cannot_be_reached(lost, unreachable):
    from fcs.control.graph import GraphError, paper_graph, without_lost

    graph = paper_graph()  # L -> 1, L -> 4, 1 -> 2, 1 -> 3, 2 -> 3, 3 -> 4
    if unreachable is not None:
        with pytest.raises(GraphError, match=f"follower\\(s\\) {unreachable} cannot be reached"):
            without_lost(graph, lost)
        return
    degraded = without_lost(graph, lost)
    for j in lost:
        assert not degraded.adjacency[:, j].any()
    for i in set(range(4)) - lost:
        kept = [j for j in graph.in_neighbours(i) if j not in lost]
        assert list(degraded.in_neighbours(i)) == kept
        assert degraded.weight(i) == len(kept) + graph.leader[i]  # degree term recomputed
