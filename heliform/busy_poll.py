"""Waiting for sockets with a busy-poll phase: poll without sleeping for a while, then sleep.

In lockstep the world and a heli-fcs take turns: each sends, then waits for the other's
answer, hundreds of microseconds later. A process asleep in ``select`` must be woken by the
kernel when the answer arrives, which on this project's machine (a VM) costs the *sender*
tens of microseconds per write (the wake-up of the other core), and the sleeper as much
again before it runs. A process that polls instead sees the bytes as soon as they land and
costs the sender nothing extra. That is worth a core only when each busy process has one:
``[fleet] spin_wait_us`` (docs/performance.md), 0 by default.
"""

from __future__ import annotations

import select
import time
from collections.abc import Sequence

__all__ = ["wait_readable"]


def wait_readable(sockets: Sequence, timeout_s: float, spin_s: float = 0.0) -> list:
    """The sockets of ``sockets`` that are readable, waiting up to ``timeout_s`` wall seconds.

    Parameters
    ----------
    sockets : sequence of socket (or objects with ``fileno()``)
    timeout_s : float
        Longest wait, s (>= 0).
    spin_s : float
        First poll without sleeping for up to this long, s (at most ``timeout_s``); then
        sleep in ``select`` for the rest.

    Returns
    -------
    list
        What ``select.select`` returned as readable (empty: timed out).
    """
    if spin_s > 0.0:
        start = time.perf_counter()
        end = start + min(spin_s, timeout_s)
        while True:
            ready = select.select(sockets, [], [], 0.0)[0]
            now = time.perf_counter()
            if ready or now >= end:
                break
        if ready:
            return ready
        timeout_s = max(0.0, timeout_s - (now - start))
    return select.select(sockets, [], [], timeout_s)[0]
