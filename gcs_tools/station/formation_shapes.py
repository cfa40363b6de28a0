"""Formation shapes and graphs a ground station can ask for, as data.

Shapes give every follower's slot (offset from the virtual leader, m, NED) for ``n`` followers and
a spacing ``s`` (m): neighbouring slots are ``s`` apart along the line, the square's sides and the
circle; the wedge's ranks step ``s`` back and ``s`` out.

=========  =================================================================================
line       abreast along east, centred on the leader: ``(0, s (k - (n - 1) / 2), 0)``
wedge      a V opening behind the leader: pair r (r = 1, 2, ...) at ``(-s r, -/+ s r, 0)``
square     a centred grid of ceil(sqrt(n)) columns, rows behind each other
circle     a ring around the leader, radius ``s / (2 sin(pi / n))``, the first slot north
=========  =================================================================================

A shape file (TOML) gives the slots itself::

    [formation]
    slots_ned_m = [[0, -4, 0], [0, 4, 0], [-4, 0, 0], [4, 0, 0]]

Graphs: ``chain`` (leader -> 1 -> 2 ...), ``star`` (everyone hears the leader), ``tree`` (the
leader feeds followers 1 and 2, follower k feeds k + 2), or a graph file in the scenario format::

    [graph]
    adjacency = [[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0]]   # a_ij = 1: i hears j
    leader = [1, 0, 0, 1]

Files are validated on load; errors name the file, line and field.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fcs.control.graph import CommGraph, GraphError, chain_graph, star_graph, tree_graph
from heliform.config import ConfigError, Table

__all__ = ["GRAPHS", "SHAPES", "graph_masks", "graph_rows", "load_graph", "load_path", "load_shape", "shape_slots"]

SHAPES = ("line", "wedge", "square", "circle")
GRAPHS = ("chain", "star", "tree")


def shape_slots(shape: str, n: int, spacing_m: float) -> np.ndarray:
    """Slots ``(n, 3)`` (m, NED, from the leader) of a named shape.

    Raises
    ------
    ValueError
        Unknown shape, ``n < 1`` or a spacing that is not a positive finite number.
    """
    if n < 1:
        raise ValueError(f"{n} followers: need at least one")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"spacing {spacing_m}: must be a positive number of metres")
    s = spacing_m
    slots = np.zeros((n, 3))
    if shape == "line":
        slots[:, 1] = s * (np.arange(n) - (n - 1) / 2)
    elif shape == "wedge":
        for k in range(n):
            rank = k // 2 + 1
            slots[k, 0:2] = -s * rank, (-1 if k % 2 == 0 else 1) * s * rank
    elif shape == "square":
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        for k in range(n):
            r, c = divmod(k, cols)
            slots[k, 0:2] = s * ((rows - 1) / 2 - r), s * (c - (cols - 1) / 2)
    elif shape == "circle":
        if n > 1:
            radius = s / (2 * math.sin(math.pi / n))
            angle = 2 * math.pi * np.arange(n) / n
            slots[:, 0], slots[:, 1] = radius * np.cos(angle), radius * np.sin(angle)
    else:
        raise ValueError(f"shape {shape!r}: one of {', '.join(SHAPES)} or a .toml file")
    return slots


def load_shape(path: str | Path, n: int) -> np.ndarray:
    """Slots ``(n, 3)`` from a shape file's ``[formation] slots_ned_m``.

    Raises
    ------
    heliform.config.ConfigError
        Unreadable file, wrong shape, non-finite numbers (with file:line:field).
    """
    root = Table.from_file(path)
    root.reject_unknown({"formation"})
    table = root.table("formation")
    table.reject_unknown({"slots_ned_m"})
    slots = np.array(table.matrix("slots_ned_m"), dtype=float)
    if slots.shape != (n, 3):
        raise table.error("slots_ned_m", f"has shape {slots.shape}, the fleet needs ({n}, 3)")
    if not np.all(np.isfinite(slots)):
        raise table.error("slots_ned_m", "must be finite numbers")
    return slots


def graph_rows(spec: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Adjacency ``(n, n)`` and leader links ``(n,)`` of a named graph or a graph file, *not* checked
    for a spanning tree (see :func:`load_graph`).

    Raises
    ------
    ValueError
        Unknown name.
    heliform.config.ConfigError
        A bad file: wrong shapes, entries other than 0 and 1 (with file:line:field).
    """
    if spec in GRAPHS:
        graph = {"chain": chain_graph, "star": star_graph, "tree": lambda k: tree_graph(k, min(k, 2))}[spec](n)
        return np.array(graph.adjacency), np.array(graph.leader)
    if not spec.endswith(".toml"):
        raise ValueError(f"graph {spec!r}: one of {', '.join(GRAPHS)} or a .toml file")
    root = Table.from_file(spec)
    root.reject_unknown({"graph"})
    table = root.table("graph")
    table.reject_unknown({"adjacency", "leader"})
    adjacency = np.array(table.matrix("adjacency"), dtype=float)
    leader = np.array(table.vector("leader", n), dtype=float)
    if adjacency.shape != (n, n):
        raise table.error("adjacency", f"has shape {adjacency.shape}, the fleet needs ({n}, {n})")
    if not np.all(np.isin(adjacency, (0.0, 1.0))) or not np.all(np.isin(leader, (0.0, 1.0))):
        raise table.error("adjacency", "entries must be 0 or 1 (the protocol carries unit weights)")
    return adjacency, leader


def load_graph(spec: str, n: int) -> CommGraph:
    """A named graph or a graph file, checked for a spanning tree rooted at the leader.

    Raises
    ------
    ValueError
        Unknown name.
    heliform.config.ConfigError
        A bad file (with file:line:field), also when some follower is unreachable from the leader.
    """
    adjacency, leader = graph_rows(spec, n)
    try:
        return CommGraph(adjacency, leader)
    except GraphError as exc:
        raise ConfigError(spec, None, "graph", str(exc)) from None


def graph_masks(adjacency: np.ndarray, leader: np.ndarray, followers: list[int]) -> tuple[list[int], list[bool]]:
    """Per row, the in-neighbour bitmask (bit j - 1 = system id j) and the leader link."""
    masks = []
    for i in range(len(followers)):
        mask = 0
        for j in np.flatnonzero(adjacency[i]):
            mask |= 1 << (followers[int(j)] - 1)
        masks.append(mask)
    return masks, [bool(b > 0) for b in leader]


def load_path(path: str | Path) -> tuple[np.ndarray, float]:
    """Waypoints ``(k, 3)`` (m, NED from home) and the speed (m/s) of a leader path file::

        [path]
        speed_mps = 1.0
        waypoints_ned_m = [[0, 0, -10], [10, 0, -10], [10, 10, -12]]

    Raises
    ------
    heliform.config.ConfigError
        Missing or malformed fields (with file:line:field).
    """
    root = Table.from_file(path)
    root.reject_unknown({"path"})
    table = root.table("path")
    table.reject_unknown({"speed_mps", "waypoints_ned_m"})
    speed = table.number("speed_mps", 1.0, gt=0.0, le=20.0)
    points = np.array(table.matrix("waypoints_ned_m"), dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise table.error("waypoints_ned_m", f"has shape {points.shape}, expected (k, 3) with k >= 1")
    if not np.all(np.isfinite(points)):
        raise table.error("waypoints_ned_m", "must be finite numbers")
    return points, speed
