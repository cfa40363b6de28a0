"""Deadlines of a mission run on the fleet's link clock, with a wall-clock stall guard.

In lockstep the fleet's clock is simulated time: a loaded machine runs it slower than real time,
so every deadline a ground station keeps (followers ready, a step's timeout, a silent follower)
is counted in simulated seconds of the link clock, and wall seconds only guard against a true
stall: the link clock not advancing at all for ``stall_s`` wall seconds ("no progress for 120
wall s: the fleet's link clock stalled at t=8.0 s"). In real time the two clocks are one, and
the deadline is in wall seconds.

The link clock here is the newest ``time_usec``/``time_boot_ms`` stamp heard from any node
(:func:`raw_link_time_us`), not :meth:`gcs_tools.station.link.MavLink.link_time_us`'s estimate,
which the wall clock advances between stamps. The rules are pure (an injected clock).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

__all__ = ["STALL_S", "LinkDeadline", "raw_link_time_us"]

STALL_S = 120.0
"""Wall seconds without the link clock advancing that count as a stalled fleet."""


def raw_link_time_us(vehicles: Mapping) -> int:
    """The newest link-clock stamp heard from any node but the world, us (0: none yet).

    ``vehicles``: a ground station's :class:`gcs_tools.station.vehicle_state.VehicleState` by id.
    """
    return max((v.link_time_us for v in vehicles.values() if v.link_time_us and not v.is_world), default=0)


class LinkDeadline:
    """``seconds`` of the link clock from the first stamp seen; in lockstep a stall guard in wall s.

    Parameters
    ----------
    seconds : float
        The deadline: simulated seconds (``lockstep``) or wall seconds (real time).
    lockstep : bool
        True: count ``seconds`` on the link clock; False: on the wall clock.
    stall_s : float
        Lockstep only: wall seconds without the link clock advancing that end the wait.
    clock : callable, optional
        Wall clock, s (default ``time.monotonic``).
    """

    def __init__(self, seconds: float, lockstep: bool, stall_s: float = STALL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.seconds, self.lockstep, self.stall_s, self.clock = float(seconds), lockstep, float(stall_s), clock
        self.wall_start = self.last_progress = clock()
        self.start_us: int | None = None
        self.last_us = 0

    def check(self, link_us: int) -> str | None:
        """None while the wait may go on; else why it ended: ``"timeout"`` (the deadline passed)
        or ``"stalled"`` (lockstep: the link clock did not advance for ``stall_s`` wall s)."""
        now = self.clock()
        if not self.lockstep:
            return "timeout" if now - self.wall_start >= self.seconds else None
        if link_us > self.last_us:
            self.last_us, self.last_progress = link_us, now
            if self.start_us is None:
                self.start_us = link_us
        if self.start_us is not None and link_us - self.start_us >= self.seconds * 1e6:
            return "timeout"
        return "stalled" if now - self.last_progress >= self.stall_s else None

    def describe(self, reason: str) -> str:
        """Words for :meth:`check`'s answer, with the clock it counted on."""
        if reason == "stalled":
            at = f" at t={self.last_us / 1e6:.1f} s" if self.last_us else " (no stamp heard)"
            return f"no progress for {self.stall_s:g} wall s: the fleet's link clock stalled{at}"
        return f"within {self.seconds:g} {'simulated' if self.lockstep else 'wall'} s"
