"""A text progress bar on a stream: redrawn in place on a terminal, sparse lines otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar"]


class ProgressBar:
    """Call with the fraction done (0..1).

    Parameters
    ----------
    label : str
        Shown before the bar.
    total_s : float
        Simulated seconds the fraction refers to (shown as ``t = ... s``).
    stream : file, optional
        Default ``sys.stderr``. Without a terminal, a line is printed every 10 %.
    """

    def __init__(self, label: str, total_s: float, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.total_s = total_s
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self._last_decile = -1

    def __call__(self, fraction: float) -> None:
        fraction = min(max(fraction, 0.0), 1.0)
        elapsed = time.perf_counter() - self.start
        sim = fraction * self.total_s
        speed = f"{sim / elapsed:5.1f}x real time" if elapsed > 0 else ""
        if self.tty:
            filled = round(self.width * fraction)
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {100 * fraction:5.1f}%  t = {sim:6.1f} s  {speed}")
            if fraction >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
            return
        decile = int(fraction * 10)
        if decile > self._last_decile:
            self._last_decile = decile
            self.stream.write(f"{self.label}: {100 * fraction:3.0f}%  t = {sim:.1f} s  {speed}\n")
            self.stream.flush()
