"""A ground station's hold on a gated lockstep world: a mission's steps at simulated times.

A lockstep world started with ``heli-sitl serve --gate`` (:mod:`sitl.world_gate`) holds before
t = 0 and then runs only as far as its ground station lets it. :class:`MissionGate` is that
ground station's side, as a lockstep simulator's clock is held while the outside acts (Gazebo
or AirSim with PX4 in lockstep):

1. :meth:`MissionGate.run_until` sends the world ``COMMAND_LONG`` WORLD_CMD_RUN_UNTIL(t) and waits
   for its announcement that it holds at ``t`` (resent every :data:`RESEND_S` wall s meanwhile);
2. then a barrier: every follower and the leader is asked for a HEARTBEAT (MAV_CMD_REQUEST_MESSAGE)
   and the station waits for their acknowledgements. A node answers after the telemetry of the
   states it has flown (it sends that first), so once every node has answered, the station's view
   of the fleet (modes, arming, formation status, waypoints reached) is the fleet at ``t``;
3. the station's link clock is then exactly ``t`` (:attr:`~gcs_tools.station.link.StationLink.held_time_us`).

Whatever the mission does next (commands, their acknowledgements, a formation's activation time
counted from "now") happens while the world holds at ``t``: the vehicles apply it at their first
state of ``t`` or after, the same simulated time on every run, whatever the wall clock did. Waits
advance the world by :data:`QUANTUM_S` simulated seconds at a time and look again, so a condition
("formed", "in HOLD") is judged at the same simulated times on every run.

The only wall-clock limits are stalls, named as such: a world that does not reach the time asked
for within ``stall_s`` wall seconds.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from gcs_tools.missions.deadline import STALL_S
from gcs_tools.station.ground_station import FleetUnreachableError, GroundStation
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import WORLD_CMD_RUN_UNTIL, WORLD_SYSTEM_ID

__all__ = ["QUANTUM_S", "RESEND_S", "GateStoppedError", "MissionGate", "gate_time_us"]

M = mavlink
QUANTUM_S = 0.1
"""Simulated seconds a wait lets the world run before it looks at the fleet again."""
RESEND_S = 0.5
"""Wall seconds after which an unanswered RUN_UNTIL is sent again (a lost datagram)."""
BARRIER_RETRIES = 5
"""Rounds of 1 wall s the barrier asks a node that has not answered (then it is left out)."""


class GateStoppedError(FleetUnreachableError):
    """The run was stopped (Ctrl-C, a process died) while the station waited for the world."""


def gate_time_us(t_us: float) -> int:
    """``t_us`` rounded up to the whole millisecond the world's gate counts in, us."""
    return -(-round(t_us) // 1000) * 1000


class MissionGate:
    """Hold a gated world at the simulated times a mission acts at.

    Parameters
    ----------
    gs : GroundStation
        Connected to the fleet; its link clock is set to the held time.
    stall_s : float
        Wall seconds without the world reaching the time asked for (or, first, being heard)
        that count as a stall (:class:`~gcs_tools.station.vehicle_state.FleetUnreachableError`).
    clock : callable, optional
        Wall clock, s (default ``time.monotonic``).
    should_stop : callable, optional
        True when the run is over (Ctrl-C, a process died): a wait for the world then ends at
        once with :class:`GateStoppedError` ("stopped") instead of a stall after ``stall_s``.

    Attributes
    ----------
    held_us : int or None
        The simulated time the world holds at, us (None before it was heard).
    holds : int
        Times the world was let run and held again.
    unanswered : int
        Barrier requests a node did not answer (a node gone; the mission's silence check decides).
    """

    def __init__(self, gs: GroundStation, stall_s: float = STALL_S,
                 clock: Callable[[], float] = time.monotonic,
                 should_stop: Callable[[], bool] | None = None) -> None:
        self.gs, self.stall_s, self.clock = gs, float(stall_s), clock
        self.should_stop = should_stop or (lambda: False)
        self.held_us: int | None = None
        self.holds = 0
        self.unanswered = 0

    def _heard_at(self, msg) -> int | None:
        """The held time a world's announcement says, us; None for any other message."""
        if (msg.get_srcSystem() == WORLD_SYSTEM_ID and msg.get_type() == "COMMAND_ACK"
                and msg.command == WORLD_CMD_RUN_UNTIL and msg.result == M.MAV_RESULT_ACCEPTED):
            return int(msg.result_param2) * 1000
        return None

    def _await(self, target_us: int | None, what: str) -> int:
        """Pump until the world announces it holds at ``target_us`` or later (None: at any time),
        resending RUN_UNTIL(target) every RESEND_S; the held time, us."""
        gs = self.gs
        heard: list[int] = []

        def listener(msg) -> None:
            t = self._heard_at(msg)
            if t is not None and (target_us is None or t >= target_us):
                heard.append(t)

        gs.listeners.append(listener)
        try:
            started = self.clock()
            resend = started
            look = started
            while not heard:
                now = self.clock()
                if now >= look:  # (a few process polls: ten times a wall second is soon enough)
                    look = now + 0.1
                    if self.should_stop():
                        raise GateStoppedError("stopped")
                if now - started >= self.stall_s:
                    raise FleetUnreachableError(f"no progress for {self.stall_s:g} wall s: {what} (stalled)")
                if target_us is not None and now >= resend:
                    resend = now + RESEND_S
                    self._send_run_until(target_us)
                gs.pump(0.0)  # returns with the first datagram (or after the socket's 20 ms)
        finally:
            gs.listeners.remove(listener)
        return max(heard)

    def _send_run_until(self, t_us: int) -> None:
        world = self.gs.vehicles.get(WORLD_SYSTEM_ID)
        if world is None or world.address is None:
            return
        whole, micro = divmod(t_us, 1_000_000)
        self.gs.send_command(WORLD_SYSTEM_ID, WORLD_CMD_RUN_UNTIL, float(whole), float(micro))

    def attach(self) -> int:
        """Wait for the world's first announcement (it repeats it every wall second while it holds);
        the held time, us. The station's link clock is that time from now on.

        Raises
        ------
        FleetUnreachableError
            Nothing from the world within ``stall_s`` wall seconds.
        """
        self.held_us = self._await(None, "the world never said where it holds (heli-sitl serve --gate)")
        self.gs.held_time_us = self.held_us
        return self.held_us

    def run_until(self, t_us: float) -> int:
        """Let the world run to ``t_us`` (rounded up to a whole ms), hold it there, then the
        barrier; the held time, us (``t_us`` or, when it was already past, where it holds).

        Raises
        ------
        FleetUnreachableError
            The world did not get there within ``stall_s`` wall seconds.
        """
        if self.held_us is None:
            self.attach()
        target = gate_time_us(t_us)
        if target <= self.held_us:
            return self.held_us
        self.held_us = self._await(target, f"the world did not reach t={target / 1e6:.3f} s")
        self.holds += 1
        self.barrier()
        self.gs.held_time_us = self.held_us
        return self.held_us

    def advance(self, seconds: float) -> int:
        """:meth:`run_until` ``seconds`` simulated seconds past the held time; the held time, us."""
        if self.held_us is None:
            self.attach()
        return self.run_until(self.held_us + max(0.0, seconds) * 1e6)

    def barrier(self) -> None:
        """Every follower and the leader heard: a HEARTBEAT asked for, its acknowledgement awaited
        (each answers after the telemetry of every state it has flown)."""
        gs = self.gs
        ids = sorted(s for s, v in gs.vehicles.items() if (v.is_follower or v.is_leader) and v.address is not None)
        if not ids:
            return
        gs.drain()
        acks = gs.exchange(
            ids, lambda msg: msg.get_type() == "COMMAND_ACK" and msg.command == M.MAV_CMD_REQUEST_MESSAGE,
            lambda sysid: gs.send_command(sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT),
            BARRIER_RETRIES, 1.0, poll_s=0.0)
        self.unanswered += len(ids) - len(acks)
