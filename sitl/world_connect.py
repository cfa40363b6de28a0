"""The world's wait for its participants to connect: a deadline that moves with progress.

Before the first step nothing is simulated yet, so the wait cannot be counted in simulated time;
it is a stall guard instead. :class:`ConnectWait` ends in failure only after ``stall_s`` wall
seconds in which **no new participant connected** (a first HEARTBEAT on its link): every
participant that comes up starts the count again. A slow machine (controllers still importing or
compiling their kernels, ``heli-fleet warmup``) makes the start slower, never makes it fail, as
long as each controller connects within ``stall_s`` of the one before; one that never comes is
named, with how long nothing happened ("no progress for 120 wall s: vehicles 1, 3 stalled (not
connected)"). The rule is pure (an injected clock) so a test can run it without waiting.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["CONNECT_STALL_S", "ConnectWait"]

CONNECT_STALL_S = 120.0
"""Default wall seconds without a new participant connecting before the world gives up."""


class ConnectWait:
    """The deadline of the connect wait: ``stall_s`` wall seconds after the last progress.

    Parameters
    ----------
    stall_s : float
        Wall seconds without a new participant connecting that end the wait (> 0).
    clock : callable, optional
        Wall clock in seconds (default ``time.perf_counter``).

    Attributes
    ----------
    last_progress : float
        Clock time of the start or of the latest participant that came up, s.
    """

    def __init__(self, stall_s: float = CONNECT_STALL_S, clock: Callable[[], float] = time.perf_counter) -> None:
        if not stall_s > 0.0:
            raise ValueError(f"stall_s = {stall_s}: must be > 0")
        self.stall_s = float(stall_s)
        self.clock = clock
        self.last_progress = clock()
        self._connected = 0

    def update(self, connected: int) -> float:
        """Note that ``connected`` participants are up now; return the wall seconds left (<= 0: stalled)."""
        now = self.clock()
        if connected > self._connected:
            self._connected = connected
            self.last_progress = now
        return self.last_progress + self.stall_s - now

    def stalled_text(self, who: str) -> str:
        """The failure's words: ``no progress for 120 wall s: vehicles 1, 3 stalled (not connected)``."""
        return f"no progress for {self.stall_s:g} wall s: {who} stalled (not connected)"
