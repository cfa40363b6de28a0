"""The mission gate: a lockstep world that runs only as far as a ground station lets it.

Started with ``heli-sitl serve --gate`` (what the mission launcher, :mod:`gcs_tools.missions.flight`,
does in lockstep), the world holds before the states of t = 0, and then at every simulated time
``until`` a ground station sets, on the world's own MAVLink face (system 250, the socket its
announcements leave from, :mod:`sitl.world_gcs`):

- ground station -> world: ``COMMAND_LONG`` :data:`heliform.protocol.WORLD_CMD_RUN_UNTIL`,
  ``param1`` whole seconds and ``param2`` microseconds of the simulated time to run to (whole
  milliseconds). The gate only opens: a time at or before the gate changes nothing, so a resent
  command is harmless.
- world -> every GCS endpoint: ``COMMAND_ACK`` (``WORLD_CMD_RUN_UNTIL``, ACCEPTED,
  ``result_param2`` = the time it holds at, ms) when it reaches the gate, and again every wall
  second while it holds, so a ground station that starts later finds the world and its time.

While held the world sends no states and the plant does not step; it serves its links, and the
controllers, idle, still answer their ground station (commands, heartbeats). Whatever a ground
station does while the world holds at ``t`` therefore reaches the controllers before the states
of ``t``: a mission's commands take effect at the simulated time of its gate, whatever the wall
clock did meanwhile (docs/missions.md, "Simulated times").

A world held for ``stall_s`` wall seconds without the gate opening ends the run: the ground
station that held it is gone (a true stall, named as such).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from heliform.link.datagrams import DatagramParsers
from heliform.protocol import WORLD_CMD_RUN_UNTIL, WORLD_SYSTEM_ID
from sitl.world_gcs import GcsStream

__all__ = ["GATE_STALL_S", "WorldGate", "run_until_us"]

GATE_STALL_S = 120.0
"""Wall seconds a world may hold at one gate before it counts as stalled (its ground station gone)."""


def run_until_us(param1: float, param2: float) -> int | None:
    """The time a RUN_UNTIL command asks for, us (whole ms), or None when its parameters are not
    whole non-negative seconds and microseconds."""
    if not (param1 >= 0.0 and param1 == int(param1) and 0.0 <= param2 < 1e6 and param2 == int(param2)):
        return None  # (NaN fails every comparison)
    return int(param1) * 1_000_000 + int(param2) // 1000 * 1000


class WorldGate:
    """The simulated time a ground station lets the world run to.

    Parameters
    ----------
    gcs : GcsStream
        The world's GCS face: commands are read from its socket, the held time sent to its endpoints.
    stall_s : float
        Wall seconds held at one gate that end the run.

    Attributes
    ----------
    until_us : int
        The world steps while its time is before this, us (0: held before the first states).
    holds : int
        Times the world reached the gate and held.
    hold_s : float
        Wall seconds spent held.
    malformed, ignored : int
        Datagrams that did not parse; RUN_UNTIL commands with bad parameters.
    """

    def __init__(self, gcs: GcsStream, stall_s: float = GATE_STALL_S) -> None:
        self.gcs = gcs
        self.stall_s = float(stall_s)
        self.until_us = 0
        self.holds = 0
        self.hold_s = 0.0
        self.ignored = 0
        self._parsers = DatagramParsers()

    @property
    def malformed(self) -> int:
        """Datagrams and frames that did not parse (``heliform.link.datagrams``)."""
        return self._parsers.malformed

    def blocks(self, t_us: int) -> bool:
        """True while the world may not send the states of ``t_us``."""
        return t_us >= self.until_us

    def handle(self, msg) -> None:
        """One MAVLink message from a ground station: a RUN_UNTIL for the world opens the gate."""
        if msg.get_type() != "COMMAND_LONG" or msg.command != WORLD_CMD_RUN_UNTIL \
                or msg.target_system not in (0, WORLD_SYSTEM_ID):
            return
        until = run_until_us(msg.param1, msg.param2)
        if until is None:
            self.ignored += 1
            return
        self.until_us = max(self.until_us, until)

    def serve(self) -> None:
        """Handle every datagram waiting on the GCS face's socket (never blocks)."""
        for data, address in self.gcs.receive():
            for msg in self._parsers.parse(data, address):
                self.handle(msg)

    def announce(self, t_us: int) -> None:
        """Tell every GCS endpoint the world holds at ``t_us`` (COMMAND_ACK, result_param2 in ms)."""
        mav = self.gcs.mav
        self.gcs.send(mav.command_ack_encode(WORLD_CMD_RUN_UNTIL, mavlink.MAV_RESULT_ACCEPTED, 0, int(t_us // 1000),
                                             0, 0).pack(mav))

    def hold(self, t_us: int, poll: Callable[[float], None], stopping: Callable[[], bool],
             clock: Callable[[], float] = time.perf_counter) -> str | None:
        """Hold at ``t_us`` until the gate opens past it: announce it (every wall second), and
        serve the gate and, through ``poll(timeout_s)``, the links meanwhile.

        Returns
        -------
        str or None
            None when the world may step on (or ``stopping()`` became true); else why the run ends
            (held ``stall_s`` wall seconds).
        """
        started = clock()
        self.holds += 1
        next_note = started
        try:
            while not stopping():
                self.serve()
                if not self.blocks(t_us):
                    return None
                now = clock()
                if now >= next_note:
                    self.announce(t_us)
                    next_note = now + 1.0
                if now - started >= self.stall_s:
                    return (f"mission gate: held at t={t_us / 1e6:.3f} s for {self.stall_s:g} wall s "
                            "without a ground station letting it run (stalled)")
                poll(0.001)
            return None
        finally:
            self.hold_s += clock() - started

