"""Two pseudo-terminal pairs joined by a relay that moves bytes no faster than a UART would.

Stands in for a USB-serial cable in the HIL tests: the world opens one slave, heli-fcs the
other, and the relay copies between the masters at ``baud / 10`` bytes per second in each
direction (8N1), in bursts of at most 1 ms of line time, so a configuration over the link
budget shows up as queued (late) bytes, as it would on the wire. ``pause()`` cuts the line
(what is sent meanwhile is lost, as on an unplugged cable; ``dropped`` counts it) and
``resume()`` restores it. With ``rt_priority`` the relay thread asks for SCHED_FIFO at that
priority, so it is not starved by real-time processes on the line's two ends.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty


class PtyRelay:
    """``a`` and ``b`` are the slave device paths; bytes written at one come out at the other."""

    def __init__(self, baud: int, rt_priority: int = 0) -> None:
        self.bytes_per_s = baud / 10.0
        self.rt_priority = rt_priority
        self._masters: list[int] = []
        self._slaves: list[int] = []  # kept open, so the masters never read EOF between users
        self.paths: list[str] = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave)
            self.paths.append(os.ttyname(slave))
            self._slaves.append(slave)
            os.set_blocking(master, False)
            self._masters.append(master)
        self.a, self.b = self.paths
        self.moved = [0, 0]  # bytes a->b, b->a
        self.dropped = [0, 0]  # bytes lost while the line was cut
        self.max_queue = [0, 0]
        self._paused = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty-relay", daemon=True)
        self._thread.start()

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for fd in [*self._masters, *self._slaves]:
            os.close(fd)

    def _run(self) -> None:
        if self.rt_priority:  # a UART is hardware: it must not starve behind real-time processes
            with contextlib.suppress(PermissionError, OSError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))  # this thread
        queues = [bytearray(), bytearray()]  # waiting to go a->b, b->a
        free_at = [0.0, 0.0]  # when the line of each direction is free again
        burst = max(64, int(self.bytes_per_s * 1e-3))
        while not self._stop.is_set():
            readable, _, _ = select.select(self._masters, [], [], 0.001)
            for k, master in enumerate(self._masters):
                if master in readable:
                    with contextlib.suppress(OSError):  # nothing there (BlockingIOError) or closed
                        queues[k] += os.read(master, 65536)
                self.max_queue[k] = max(self.max_queue[k], len(queues[k]))
            if self._paused.is_set():
                for k in range(2):
                    self.dropped[k] += len(queues[k])
                    queues[k].clear()
                continue
            now = time.perf_counter()
            for k in range(2):
                if queues[k] and free_at[k] <= now:
                    chunk = bytes(queues[k][:burst])
                    try:
                        sent = os.write(self._masters[1 - k], chunk)
                    except BlockingIOError:
                        continue
                    del queues[k][:sent]
                    self.moved[k] += sent
                    free_at[k] = max(free_at[k], now) + sent / self.bytes_per_s
