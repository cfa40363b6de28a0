"""The loop of a heli-fcs process: one node, or several flight controllers in one process.

``heli-fcs --id 3`` runs one follower (one process per vehicle, as PX4 SITL does: the
default, and what a vehicle on its own computer runs). ``heli-fcs --id 1,2,3,4`` runs
several followers in one process (``--leader`` adds the leader), each still a whole vehicle:
its own plant link, MAVLink system id and GCS socket, parameters, Zenoh keys and log lines;
they share one Zenoh session (:mod:`fcs.shared_session`). It is the scale path of a SITL fleet
on few cores (docs/performance.md): in lockstep every exchange of the world wakes one process
instead of one per vehicle.

The loop (:meth:`NodeHost._iterate`) drives every node through the tick protocol of
:mod:`fcs.tick` (:class:`fcs.tick.TickNode`), in the order documented there:

1. wait (select) for every node's sockets; in lockstep with ``[fleet] spin_wait_us``, poll
   without sleeping first while states flow (:mod:`heliform.busy_poll`);
2. read the states that arrived; in lockstep, with several nodes, also wait (bounded by
   ``GATHER_TIMEOUT_S``) for the state of this tick of every other node the world sends it
   to (connected, and due then: :meth:`fcs.tick.TickNode.expects_state`). The world sends
   a tick's states to all its due nodes before it waits for any answer, so they are in
   flight;
3. begin every node's first state (:meth:`fcs.tick.TickNode.begin_state`: a follower
   publishes its own sample), then run each node's control step, then send all the answers
   (back to back: the world, waiting for all of them, wakes once instead of once per node; on
   a shared plant connection, :func:`fcs.plant_link.share_connection`, in one write), and only
   then each node's ``after_state`` (``after_answer`` and telemetry); a real-time backlog's
   further states then go through the same four steps one by one.
   Under the ``same`` neighbour rule a follower waits for its neighbours' samples of this
   tick: none of them can then be a state this process has not read yet;
4. each node's GCS messages, tick and telemetry.

The control code is the same as in a process of its own; a run gives the same time series
bit for bit either way (tests/test_fleet_up.py).
"""

from __future__ import annotations

import select
import signal
import time
from collections.abc import Sequence

from fcs.plant_link import PlantSample
from fcs.tick import Shutdown, TickNode
from heliform.busy_poll import wait_readable

__all__ = ["GATHER_TIMEOUT_S", "STATES_FLOWING_S", "NodeHost", "parse_ids"]

#: Lockstep, several nodes: wall seconds to wait for the rest of a tick's states once one has
#: arrived (they are sent together; a node the world has dropped is not waited for again).
GATHER_TIMEOUT_S = 0.05
#: With ``[fleet] spin_wait_us``: the loop busy-polls only while states came within this many wall
#: seconds (the lockstep is running); before the world starts and after it ends it sleeps.
STATES_FLOWING_S = 0.5


def parse_ids(text: str) -> list[int]:
    """``"3"``, ``"1,2,4"`` or ``"1-4"`` (or a mix: ``"1-3,6"``) -> sorted distinct system ids.

    Raises
    ------
    ValueError
        Not of that form, or an id given twice.
    """
    ids: list[int] = []
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        if not first.isdigit() or (dash and not last.isdigit()):
            raise ValueError(f"--id {text!r}: expected I, I,J,... or I-J")
        span = range(int(first), int(last) + 1) if dash else [int(first)]
        if not span:
            raise ValueError(f"--id {text!r}: {part} is an empty range")
        ids.extend(span)
    if len(set(ids)) != len(ids):
        raise ValueError(f"--id {text!r}: an id is given twice")
    return sorted(ids)


class NodeHost:
    """Serve ``nodes`` in one single-threaded loop until shut down.

    Parameters
    ----------
    nodes : sequence of TickNode
        One node, or several (followers, and the leader) of one fleet. Several in lockstep:
        a tick's states are gathered (see the module docstring).
    """

    def __init__(self, nodes: Sequence[TickNode]) -> None:
        if not nodes:
            raise ValueError("a host needs at least one node")
        self.nodes = list(nodes)
        fleet = self.nodes[0].fleet
        self.gather = len(self.nodes) > 1 and fleet.clock == "lockstep"
        #: lockstep: poll for the next states this long before sleeping, while states flow (heliform.busy_poll)
        self.spin_s = fleet.spin_wait_us * 1e-6 if fleet.clock == "lockstep" else 0.0
        self._states_wall = 0.0  # time.monotonic() of the last pass with a state
        self._missed: set[TickNode] = set()  # nodes whose state of a tick did not come with the others

    def run(self, duration_s: float | None = None, connect_timeout_s: float = 60.0) -> int:
        """Serve until SIGTERM/SIGINT, every node has stopped, or ``duration_s`` of link time; exit status."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._signal)
        try:
            for node in self.nodes:
                node.start(connect_timeout_s)
            while any(node.running for node in self.nodes):
                self._iterate()
                if duration_s is not None and all(node.clock_us >= duration_s * 1e6 for node in self.nodes):
                    break
            return 0
        except Shutdown:
            for node in self.nodes:
                node.log("shutdown requested")
            return 0
        finally:
            for node in self.nodes:
                node.close()

    def _signal(self, signum, frame) -> None:
        raise Shutdown()

    def _iterate(self) -> None:
        nodes = self.nodes
        now = time.monotonic()
        sockets = [sock for node in nodes if node.running for sock in node.sockets(now)]
        paused = [node.gcs.resume_at - now for node in nodes if node.gcs.resume_at > now]
        spin_s = self.spin_s if now - self._states_wall < STATES_FLOWING_S else 0.0
        readable = wait_readable(sockets, min([0.02, *paused]), spin_s)
        batches = [(node, node.receive_states(readable)) for node in nodes]
        if self.gather:
            self._gather(batches)
        firsts = [(node, states[0]) for node, states in batches if states]
        if firsts:
            self._states_wall = now
        for node, state in firsts:
            node.begin_state(state)
        for node, state in firsts:
            node.control_state(state)
        for node, _ in firsts:  # the answers together: the world wakes once for them, not once each
            node.plant.cork()  # (and on a shared plant connection they leave in one write)
        for node, state in firsts:
            node.answer_state(state)
        for node, _ in firsts:
            node.plant.uncork()
        for node, _ in firsts:  # then what can wait (telemetry, timing): the world is stepping meanwhile
            node.after_state()
        for node, states in batches:  # real time, behind: the rest of a backlog, in order
            for state in states[1:]:
                node.begin_state(state)
                node.control_state(state)
                node.answer_state(state)
                node.after_state()
        for node in nodes:
            node.serve_ground(readable)

    def _gather(self, batches: list[tuple[TickNode, list[PlantSample]]]) -> None:
        """Wait until every node the world sends this tick to (connected, due at this time) has
        its state too. One that did not get it in time is not waited for again until it does."""
        times = [states[0].t_us for _, states in batches if states]
        if not times:
            return
        t_us = times[0]
        for node, states in batches:
            if states:
                self._missed.discard(node)
        waiting = {node: i for i, (node, states) in enumerate(batches)
                   if not states and node.plant.sock is not None and node not in self._missed
                   and node.expects_state(t_us)}
        deadline = time.perf_counter() + GATHER_TIMEOUT_S
        while waiting:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                for node in waiting:
                    self._missed.add(node)
                    node.log(f"no state for t={t_us / 1e6:.6f} s with the rest of this process's nodes")
                return
            read_already = any(node.plant.readable(()) for node in waiting)  # with another node's state
            timeout = 0.0 if read_already else remaining
            readable = select.select([node.plant.sock for node in waiting], [], [], timeout)[0]
            for node in list(waiting):
                if node.plant.readable(readable):
                    states = node.receive_states(readable)
                    if states or node.plant.sock is None:
                        batches[waiting.pop(node)] = (node, states)
