"""Whether a real-time loop keeps up: the share of plant states it skipped over a recent window.

In real time the world steps on the wall clock and never waits for an answer. A heli-fcs that
falls behind flies only the newest of the states that queued up and skips the others
(:meth:`fcs.node.MavlinkNode.receive_states`). Skipped states mean late, coarse inputs, so a
vehicle refuses to arm while the share it skipped over the last window is above
``COM_RT_SKIP_MAX`` (PX4 refuses to arm above ``COM_CPU_MAX`` for the same reason). A lockstep
loop never skips: the world waits for it.

Times are passed in (seconds of any monotonic clock): the class reads no clock itself.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

__all__ = ["GroundLoop", "SkipWindow"]


class SkipWindow:
    """The share of plant states skipped over the last ``window_s`` seconds.

    Parameters
    ----------
    window_s : float
        Length of the window, s.
    every_s : float
        Minimum spacing of the snapshots kept, s (bounds the memory and the cost per state).
    """

    def __init__(self, window_s: float = 2.0, every_s: float = 0.1) -> None:
        self.window_s = float(window_s)
        self.every_s = float(every_s)
        self._snapshots: deque[tuple[float, int, int]] = deque()
        self._next_s = -float("inf")

    def note(self, now_s: float, flown: int, skipped: int) -> None:
        """The cumulative counts at ``now_s``: states flown (answered) and states skipped."""
        if now_s < self._next_s:
            return
        self._next_s = now_s + self.every_s
        self._snapshots.append((now_s, flown, skipped))
        # keep one snapshot at or before the window's start, so the window is always covered
        while len(self._snapshots) > 2 and self._snapshots[1][0] <= now_s - self.window_s:
            self._snapshots.popleft()

    def fraction(self, min_span_s: float = 0.5) -> tuple[float, float] | None:
        """(share of states skipped, span in s) over the window, or None with under ``min_span_s`` s of
        history or no state at all in it."""
        if len(self._snapshots) < 2:
            return None
        t0, flown0, skipped0 = self._snapshots[0]
        t1, flown1, skipped1 = self._snapshots[-1]
        states = (flown1 - flown0) + (skipped1 - skipped0)
        if t1 - t0 < min_span_s or states <= 0:
            return None
        return (skipped1 - skipped0) / states, t1 - t0


class GroundLoop:
    """Real time on the ground: a scratch controller holding the vehicle where it stands, whose output
    is dropped, so the loop costs what it will in flight (PX4 runs its controllers disarmed too) and
    :class:`SkipWindow` measures that. Arming starts a fresh controller, never this one.

    Parameters
    ----------
    new_controller : callable
        Makes a :class:`fcs.control.vehicle.FollowerController` (made on the first step).
    """

    def __init__(self, new_controller: Callable[[], object]) -> None:
        self._new_controller = new_controller
        self._controller = None
        self._ref = np.zeros(10)  # the leader layout of a solo reference: p, v, a (NED), heading

    def step(self, t_us: int, x: np.ndarray) -> None:
        """One dropped control step at ``t_us`` on the state ``x`` ``(12,)`` (p_ned in x[0:3], heading x[8])."""
        if self._controller is None:
            self._controller = self._new_controller()
            self._controller.set_solo(True)
        self._ref[0:3], self._ref[9] = x[0:3], x[8]
        self._controller.step(t_us, x, None, self._ref)
