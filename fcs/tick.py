"""The tick protocol: what a heli-fcs node implements and the one order the host calls it in.

:class:`fcs.host.NodeHost` serves one node or several in one single-threaded loop and knows
them only by :class:`TickNode` (it imports no node code). One pass of its loop calls, for the
nodes it serves:

1. :meth:`TickNode.sockets`, then waits (select) on all of them;
2. :meth:`TickNode.receive_states` (in lockstep with several nodes, also
   :meth:`TickNode.expects_state` to gather a tick's states of all of them);
3. for the first state of every node that got one, node by node within each step:
   :meth:`TickNode.begin_state` of all, :meth:`TickNode.control_state` of all,
   :meth:`TickNode.answer_state` of all (corked, so the world wakes once for the answers),
   :meth:`TickNode.after_state` of all; then the rest of a real-time backlog, state by state,
   each through the same four steps;
4. :meth:`TickNode.serve_ground` of every node.

Within a node the four per-state steps always come in that order for the same state, each
exactly once. A node's flight code (:class:`StateSteps`, implemented by
:class:`fcs.service.VehicleService` and :class:`fcs.leader.LeaderService`) may therefore
rely on :meth:`StateSteps.control` following :meth:`StateSteps.begin` of the same state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    import numpy as np

    from fcs.gcs_link import GcsLink
    from fcs.plant_link import PlantLink, PlantSample
    from heliform.fleet import Fleet

__all__ = ["Shutdown", "StateSteps", "TickNode"]


class Shutdown(BaseException):
    """Raised inside the loop by SIGTERM/SIGINT so every exit path runs the same cleanup.

    A BaseException (as KeyboardInterrupt): the signal can arrive inside any ``except Exception``
    guard of the loop (a parser's, a message handler's), which must not swallow it."""


class TickNode(Protocol):
    """A node as the host drives it (:class:`fcs.node.MavlinkNode` implements it)."""

    fleet: Fleet
    plant: PlantLink
    gcs: GcsLink
    running: bool
    clock_us: int

    def log(self, text: str) -> None:
        """A line of the node's event log."""

    def start(self, connect_timeout_s: float) -> None:
        """Once, before the loop."""

    def sockets(self, now: float) -> list:
        """Step 1: what to wait on at ``now`` (``time.monotonic()``)."""

    def receive_states(self, readable) -> list[PlantSample]:
        """Step 2: the states that arrived (``readable``: what select returned), in order."""

    def expects_state(self, t_us: int) -> bool:
        """Step 2, lockstep: whether the world sends this node the state of ``t_us``."""

    def begin_state(self, sample: PlantSample) -> None:
        """Step 3a: the link clock moves to the state; the flight code begins it (publishes)."""

    def control_state(self, sample: PlantSample) -> None:
        """Step 3b: the control step on the begun state; its answer is kept for 3c."""

    def answer_state(self, sample: PlantSample) -> None:
        """Step 3c: the answer to the world."""

    def after_state(self) -> None:
        """Step 3d: the work that can wait until the world has the answer; due telemetry."""

    def serve_ground(self, readable) -> None:
        """Step 4: GCS messages, the node's own tick, due telemetry."""

    def close(self) -> None:
        """Once, after the loop."""


class StateSteps(ABC):
    """The per-state flight code of a node, called by its :class:`TickNode` steps 3a, 3b, 3d."""

    @abstractmethod
    def begin(self, sample: PlantSample) -> None:
        """Step 3a: what comes before any node of the process waits for its neighbours.

        A follower publishes its own sample here: a process hosting several vehicles begins all
        their states of a tick before it runs their control steps, so none waits for a
        neighbour whose state is still unread in the same process.
        """

    @abstractmethod
    def control(self, sample: PlantSample) -> tuple[np.ndarray | list[float], bool]:
        """Step 3b on the state :meth:`begin` has begun: (inputs [T_M, T_T, a, b], armed)."""

    def after_answer(self) -> None:  # noqa: B027 - optional step, nothing by default
        """Step 3d: after the state's answer has gone to the world (work off the lockstep's path)."""
