"""The fleet-level operations of a ground station, as functions of a :class:`GroundStation`.

``heli-gcs formation set`` and ``leader path`` (:mod:`gcs_tools.cli.gcs`) and the steps of a
mission script (:mod:`gcs_tools.missions.script`) are the same operations; they live here once,
over the station's parts (``gs.formation``, ``gs.leader_path``, ``gs.action``; one command to
followers, such as hold or land, is ``gs.action`` itself). Each returns what the vehicles
answered; printing and exit codes are the callers'.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from fcs.control.graph import CommGraph
from gcs_tools.station.formation_shapes import graph_masks, graph_rows, load_shape, shape_slots
from gcs_tools.station.ground_station import Answer, FleetUnreachableError, GroundStation
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["FormationOrder", "PathRun", "fly_leader_path", "formation_order", "send_formation"]

M = mavlink


@dataclass(frozen=True)
class FormationOrder:
    """A formation ready to send.

    Attributes
    ----------
    followers : list of int
        System ids 1..n.
    slots_ned_m : (n, 3) float
        Offsets from the leader, m, NED.
    adjacency : (n, n) float
        a_ij = 1: follower i receives from follower j.
    leader : (n,) float
        1: the follower receives the leader.
    activation_us : int
        Link-clock time it takes effect, us.
    transition_s : float
        Duration of the move from the present slots, s of link time.
    """

    followers: list[int]
    slots_ned_m: np.ndarray
    adjacency: np.ndarray
    leader: np.ndarray
    activation_us: int
    transition_s: float

    def graph(self) -> CommGraph:
        """The graph, checked (raises :class:`fcs.control.graph.GraphError` without a spanning tree)."""
        return CommGraph(self.adjacency, self.leader)


def formation_order(gs: GroundStation, followers: list[int], shape: str, spacing_m: float = 4.0,
                    graph: str = "current", at: str = "+2", transition_s: float = 5.0,
                    down_m: float = 0.0) -> FormationOrder:
    """Slots, graph and activation time of a formation for the heard ``followers``.

    Parameters
    ----------
    shape : str
        ``line``, ``wedge``, ``square``, ``circle`` (:func:`gcs_tools.station.formation_shapes.shape_slots`)
        or a shape file (``.toml``).
    graph : str
        ``chain``, ``star``, ``tree``, a graph file, or ``current`` (the graph every follower
        reports in HELIFORM_FORMATION_STATUS).
    at : str
        ``+S``: S seconds of link time from now; ``S``: at link time S.
    down_m : float
        Added to every slot's down offset, m.

    Raises
    ------
    FleetUnreachableError
        No follower heard, followers not numbered 1..n, or no status to take the current graph from.
    ValueError, heliform.config.ConfigError
        A bad shape, spacing, graph or file.
    """
    n = len(followers)
    if not n:
        raise FleetUnreachableError("no follower heard")
    if followers != list(range(1, n + 1)):
        raise FleetUnreachableError(f"followers heard: {followers}; a formation needs all of 1..{max(followers)}")
    slots = load_shape(shape, n) if shape.endswith(".toml") else shape_slots(shape, n, spacing_m)
    slots[:, 2] += down_m
    gs.action.request(followers, (M.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS,))
    if graph == "current":
        current = gs.formation.current_graph(followers)
        if current is None:
            raise FleetUnreachableError("no HELIFORM_FORMATION_STATUS from every follower: name a graph")
        adjacency, leader = current.adjacency, current.leader
    else:
        adjacency, leader = graph_rows(graph, n)
    now_us = gs.link_time_us()
    at = at.strip()
    activation_us = now_us + int(float(at[1:]) * 1e6) if at.startswith("+") else int(float(at) * 1e6)
    return FormationOrder(list(followers), slots, np.asarray(adjacency, dtype=float), np.asarray(leader, dtype=float),
                          activation_us, float(transition_s))


def send_formation(gs: GroundStation, order: FormationOrder) -> list[Answer]:
    """Send ``order`` to every follower; one answer each (on any refusal none switches)."""
    masks, links = graph_masks(order.adjacency, order.leader, order.followers)
    return gs.formation.set(order.followers, order.slots_ned_m, masks, links, order.activation_us, order.transition_s)


@dataclass
class PathRun:
    """What a leader path run came to.

    Attributes
    ----------
    answers : list of Answer
        The answers to the upload, the speed and the start, in that order (the last one that was
        refused ends the list).
    reached : list of int
        Waypoint indices the leader reported reached (MISSION_ITEM_REACHED), in order.
    completed : bool
        The last waypoint was reached (or, with ``wait`` False, the path started).
    reason : str
        Why not, when not completed.
    """

    answers: list[Answer] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)
    completed: bool = False
    reason: str = ""


def fly_leader_path(gs: GroundStation, points_ned_m: np.ndarray, speed_mps: float, wait: bool = True,
                    on_reached: Callable[[int], None] | None = None,
                    pump: Callable[[float], None] | None = None) -> PathRun:
    """Upload a waypoint path to the virtual leader (mission protocol), set its speed, start it.

    With ``wait``, return once the leader reports the last waypoint, or when it has not within
    1.875 x (path length / speed) + 5 s of link time (the smooth legs' time, with margin), or its
    heartbeat stops for 4.5 s. ``on_reached(k)`` is called for every waypoint k reached;
    ``pump(s)`` (default ``gs.pump``) is what the wait calls to receive.
    """
    pump = pump or gs.pump
    leader = gs.leader().system_id
    run = PathRun()

    def refused(answers: Sequence[Answer]) -> bool:
        run.answers.extend(answers)
        bad = [a for a in answers if not a.accepted]
        if bad:
            run.reason = bad[0].describe()
        return bool(bad)

    if refused([gs.leader_path.upload(points_ned_m)]) or refused(gs.leader_path.set_speed(speed_mps)):
        return run

    def listener(msg) -> None:
        if msg.get_type() == "MISSION_ITEM_REACHED" and msg.get_srcSystem() == leader:
            run.reached.append(int(msg.seq))
            if on_reached is not None:
                on_reached(int(msg.seq))

    gs.listeners.append(listener)
    try:
        if refused(gs.leader_path.start(len(points_ned_m) - 1)):
            return run
        if not wait:
            run.completed = True
            return run
        here = gs.vehicles[leader].position_ned_m or points_ned_m[0].tolist()
        legs = np.linalg.norm(np.diff(np.vstack([here, points_ned_m]), axis=0), axis=1)
        budget_us = int((1.875 * float(legs.sum()) / speed_mps + 5.0) * 1e6)
        start = gs.link_time_us()
        last = len(points_ned_m) - 1
        while last not in run.reached:
            if gs.link_time_us() - start > budget_us or gs.vehicles[leader].heartbeat_age_s() > 4.5:
                run.reason = f"the leader did not report the last waypoint within {budget_us / 1e6:.1f} s"
                return run
            pump(0.1)
        run.completed = True
        return run
    finally:
        gs.listeners.remove(listener)
