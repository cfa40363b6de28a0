"""Two pseudo-terminal pairs joined by a relay that moves bytes as a UART at a baud rate would.

Stands in for a USB-serial cable in the HIL tests: the world opens one slave, heli-fcs the
other, and the relay copies between the masters at ``baud / 10`` bytes per second in each
direction (8N1). A byte is delivered when a UART that started sending it the moment it was
read (or when the line's previous byte was done, whichever is later) would have finished, so
a configuration over the link budget shows up as queued (late) bytes, as it would on the wire,
and a relay that woke up late does not add a backlog of its own: a UART is hardware and does
not stop sending when a program is descheduled.

The relay runs in its own process (forked, so it shares the pseudo-terminals' descriptors), not
a thread of the test: a thread would wait for the test's interpreter lock while the test
parses telemetry, and the line would stall with it. ``pause()`` cuts the line (what is sent
meanwhile is lost, as on an unplugged cable; ``dropped`` counts it) and ``resume()`` restores
it. With ``rt_priority`` the relay asks for SCHED_FIFO at that priority, so it is not starved by
real-time processes on the line's two ends.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import select
import time
import tty
from collections import deque

_FORK = multiprocessing.get_context("fork")


class PtyRelay:
    """``a`` and ``b`` are the slave device paths; bytes written at one come out at the other.

    Attributes
    ----------
    moved : (2,) int
        Bytes delivered a->b and b->a.
    dropped : (2,) int
        Bytes lost while the line was cut, per direction.
    max_queue : (2,) int
        Most bytes waiting on the line at once, per direction.
    """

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
        self.moved = _FORK.Array("q", 2, lock=False)
        self.dropped = _FORK.Array("q", 2, lock=False)
        self.max_queue = _FORK.Array("q", 2, lock=False)
        self._paused = _FORK.Event()
        self._stop = _FORK.Event()
        self._process = _FORK.Process(target=self._run, name="pty-relay", daemon=True)
        self._process.start()

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def close(self) -> None:
        self._stop.set()
        self._process.join(2.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(2.0)
        for fd in [*self._masters, *self._slaves]:
            os.close(fd)

    def _run(self) -> None:
        if self.rt_priority:  # a UART is hardware: it must not starve behind real-time processes
            with contextlib.suppress(PermissionError, OSError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        rate = self.bytes_per_s
        # per direction (a->b, b->a): chunks (time the line has sent the chunk's last byte, data)
        lines: list[deque[tuple[float, bytearray]]] = [deque(), deque()]
        busy_until = [0.0, 0.0]  # when the line has sent everything read so far
        queued = [0, 0]
        while not self._stop.is_set():
            wait = 0.0005 if queued[0] or queued[1] else 0.01  # idle: sleep until a byte comes
            readable, _, _ = select.select(self._masters, [], [], wait)
            now = time.perf_counter()
            paused = self._paused.is_set()
            for k, master in enumerate(self._masters):
                if master in readable:
                    data = b""
                    with contextlib.suppress(OSError):  # nothing there (BlockingIOError) or closed
                        data = os.read(master, 65536)
                    if paused:
                        self.dropped[k] += len(data)
                    elif data:
                        busy_until[k] = max(busy_until[k], now) + len(data) / rate
                        lines[k].append((busy_until[k], bytearray(data)))
                        queued[k] += len(data)
                        self.max_queue[k] = max(self.max_queue[k], queued[k])
            for k in range(2):
                if paused:
                    self.dropped[k] += queued[k]
                    lines[k].clear()
                    queued[k] = 0
                    continue
                self._deliver(k, lines[k], now, rate, queued)

    def _deliver(self, k: int, line: deque[tuple[float, bytearray]], now: float, rate: float,
                 queued: list[int]) -> None:
        """Write what the UART of direction ``k`` has finished sending by ``now``."""
        while line:
            done_at, data = line[0]
            sendable = len(data) if done_at <= now else len(data) - int((done_at - now) * rate) - 1
            if sendable <= 0:
                return
            try:
                sent = os.write(self._masters[1 - k], bytes(data[:sendable]))
            except BlockingIOError:  # the reader's side is full: the bytes wait, as in a UART FIFO
                return
            del data[:sent]
            queued[k] -= sent
            self.moved[k] += sent
            if data:
                return
            line.popleft()
