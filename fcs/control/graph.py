"""The directed communication graph of the fleet (theory 4).

Convention (theory 4.1): ``a_ij = 1`` iff follower i *receives* information from node j;
``b_i = a_i0 = 1`` iff follower i receives the leader. Followers are indexed 0..n-1 here
(the theory's 1..n). The grounded Laplacian ``H = L + diag(B)`` is nonsingular exactly when
every follower is reachable from the leader along received edges (theory 4.2).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CommGraph", "GraphError", "chain_graph", "hub_graph", "paper_graph", "star_graph", "tree_graph", "without_lost",
]


class GraphError(ValueError):
    """A graph that the distributed law cannot fly on (malformed, or a follower unreachable)."""


@dataclass(frozen=True)
class CommGraph:
    """A directed communication graph over n followers plus the leader.

    Parameters
    ----------
    adjacency : (n, n) array_like of float
        ``a_ij >= 0`` weight of the edge j -> i (i receives from j); zero diagonal.
    leader : (n,) array_like of float
        ``a_i0 >= 0`` weight of the edge leader -> i.

    Raises
    ------
    GraphError
        Shapes disagree, weights are negative or non-finite, a self-loop exists, or some
        follower cannot be reached from the leader (H singular); the message names them.
    """

    adjacency: np.ndarray
    leader: np.ndarray
    H: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        A = np.array(self.adjacency, dtype=float)
        B = np.array(self.leader, dtype=float).reshape(-1)
        n = B.shape[0]
        if A.shape != (n, n):
            raise GraphError(f"adjacency has shape {A.shape}, expected ({n}, {n}) for {n} followers")
        if n == 0:
            raise GraphError("a formation needs at least one follower")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise GraphError("graph weights must be finite")
        if np.any(A < 0) or np.any(B < 0):
            raise GraphError("graph weights must be >= 0")
        if np.any(np.diag(A) != 0):
            i = int(np.flatnonzero(np.diag(A))[0])
            raise GraphError(f"follower {i + 1} has a self-loop")
        unreachable = _unreachable(A, B)
        if unreachable:
            names = ", ".join(str(i + 1) for i in unreachable)
            raise GraphError(
                f"follower(s) {names} cannot be reached from the leader: the graph has no spanning "
                "tree rooted at the leader (H = L + diag(B) is singular)"
            )
        A.setflags(write=False)
        B.setflags(write=False)
        object.__setattr__(self, "adjacency", A)
        object.__setattr__(self, "leader", B)
        L = np.diag(A.sum(axis=1)) - A
        H = L + np.diag(B)
        H.setflags(write=False)
        object.__setattr__(self, "H", H)

    @property
    def n(self) -> int:
        """Number of followers."""
        return int(self.leader.shape[0])

    def in_neighbours(self, i: int) -> np.ndarray:
        """Indices j (0-based) of the followers that follower i receives from."""
        return np.flatnonzero(self.adjacency[i])

    def weight(self, i: int) -> float:
        """``c_i = d_i + a_i0``: in-degree plus leader weight of follower i (theory 4.3)."""
        return float(self.adjacency[i].sum() + self.leader[i])

    def laplacian(self) -> np.ndarray:
        """``(n, n)`` Laplacian L of the follower graph."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    def sigma_min(self) -> float:
        """Smallest singular value of H: bounds ``|p - delta - 1 p_0| <= |e_p| / sigma_min``."""
        return float(np.linalg.svd(self.H, compute_uv=False)[-1])

    def without(self, i: int, j: int | None) -> CommGraph:
        """The graph with edge j -> i removed (``j=None``: the leader edge). Raises if it breaks reachability."""
        A = self.adjacency.copy()
        B = self.leader.copy()
        if j is None:
            B[i] = 0.0
        else:
            A[i, j] = 0.0
        return CommGraph(A, B)

    def edges(self) -> list[tuple[int | None, int]]:
        """Edges as ``(sender, receiver)``, 0-based, sender None for the leader."""
        out: list[tuple[int | None, int]] = [(None, i) for i in np.flatnonzero(self.leader)]
        out += [(int(j), int(i)) for i, j in zip(*np.nonzero(self.adjacency), strict=True)]
        return out


def without_lost(graph: CommGraph, lost: set[int]) -> CommGraph:
    """The graph the survivors fly when followers ``lost`` (0-based) are gone.

    Every edge out of a lost follower is dropped, so each survivor's degree term
    ``c_i = d_i + a_i0`` is recomputed from the edges it still has. A lost follower's own row
    is flown by nobody; it is given the leader as its only sender so the graph stays
    well-formed.

    Raises
    ------
    GraphError
        Some survivor can no longer be reached from the leader (the message names it): the
        survivors must hold instead.
    """
    A = graph.adjacency.copy()
    B = graph.leader.copy()
    survivors = [i for i in range(graph.n) if i not in lost]
    for j in lost:
        A[:, j] = 0.0
        A[j, :] = 0.0
        B[j] = 1.0
    unreachable = [survivors[k] for k in _unreachable(A[np.ix_(survivors, survivors)], B[survivors])]
    if unreachable:
        names = ", ".join(str(i + 1) for i in unreachable)
        gone = ", ".join(str(j + 1) for j in sorted(lost))
        raise GraphError(f"without follower(s) {gone}, follower(s) {names} cannot be reached from the leader")
    return CommGraph(A, B)


def _unreachable(A: np.ndarray, B: np.ndarray) -> list[int]:
    """Followers that no directed path from the leader reaches (breadth-first search)."""
    n = B.shape[0]
    seen = [bool(B[i] > 0) for i in range(n)]
    queue = deque(i for i in range(n) if seen[i])
    while queue:
        j = queue.popleft()
        for i in range(n):
            if A[i, j] > 0 and not seen[i]:
                seen[i] = True
                queue.append(i)
    return [i for i in range(n) if not seen[i]]


def paper_graph() -> CommGraph:
    """The example graph of theory 4.4 and 9.2 (4 followers)."""
    A = [[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0]]
    return CommGraph(np.array(A, dtype=float), np.array([1, 0, 0, 1], dtype=float))


def chain_graph(n: int) -> CommGraph:
    """Leader -> 1 -> 2 -> ... -> n. Errors amplify along long chains (theory 13.5)."""
    A = np.zeros((n, n))
    for i in range(1, n):
        A[i, i - 1] = 1.0
    B = np.zeros(n)
    B[0] = 1.0
    return CommGraph(A, B)


def star_graph(n: int) -> CommGraph:
    """Every follower receives the leader directly; no follower-to-follower edges."""
    return CommGraph(np.zeros((n, n)), np.ones(n))


def tree_graph(n: int, leader_links: int = 4) -> CommGraph:
    """A spanning tree: the leader feeds the first ``leader_links`` followers, each of which
    feeds the followers below it round-robin (follower k receives from k - leader_links).

    Shallow trees keep the error amplification of long chains away (theory 13.5).
    """
    A = np.zeros((n, n))
    B = np.zeros(n)
    for i in range(n):
        if i < leader_links:
            B[i] = 1.0
        else:
            A[i, i - leader_links] = 1.0
    return CommGraph(A, B)


def hub_graph(n: int) -> CommGraph:
    """A spanning tree of depth 2 whatever ``n``: the leader feeds the first
    ``h = ceil(sqrt(n))`` followers (the hubs), and every other follower ``i`` (0-based)
    receives from hub ``i mod h``. No hub feeds more than about ``sqrt(n)`` followers."""
    hubs = math.ceil(math.sqrt(n))
    A = np.zeros((n, n))
    for i in range(hubs, n):
        A[i, i % hubs] = 1.0
    return CommGraph(A, (np.arange(n) < hubs).astype(float))
