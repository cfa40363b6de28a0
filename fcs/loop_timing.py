"""Timing of a fixed-rate loop driven by arriving states: period, jitter, overruns.

A heli-fcs loop runs when a state stamped with one of its ticks arrives. In real time that is
the world's wall clock (or the hardware's), so the loop's wall period is what the controller
really got. :class:`LoopTiming` keeps the last ``window`` periods and reports their spread
from the nominal period, and counts overruns (a step that used more than its budget).
Times are passed in (seconds from any monotonic clock): the class reads no clock itself.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LoopTiming"]


class LoopTiming:
    """Wall-time statistics of one loop.

    Parameters
    ----------
    name : str
        ``inner``, ``outer``, ...
    period_s : float
        Nominal period, s (wall time in real time; 1 / rate).
    budget_s : float
        Compute time above which a step counts as an overrun, s.
    window : int
        How many recent periods the percentiles cover.
    """

    def __init__(self, name: str, period_s: float, budget_s: float, window: int = 2000) -> None:
        self.name = name
        self.period_s = float(period_s)
        self.budget_s = float(budget_s)
        self._periods = np.zeros(window)
        self._n = 0
        self._last: float | None = None
        self.runs = 0
        self.overruns = 0
        self.max_compute_s = 0.0

    def tick(self, started_s: float, compute_s: float) -> None:
        """One run of the loop that began at ``started_s`` and took ``compute_s``."""
        if self._last is not None:
            self._periods[self._n % self._periods.size] = started_s - self._last
            self._n += 1
        self._last = started_s
        self.runs += 1
        if compute_s > self.budget_s:
            self.overruns += 1
        self.max_compute_s = max(self.max_compute_s, compute_s)

    def summary(self) -> dict:
        """``period_mean_us``, ``jitter_p50_us`` and ``jitter_p99_us`` (|period - nominal|),
        ``period_max_us``, ``runs``, ``overruns``, ``max_compute_us`` (None before two runs)."""
        periods = self._periods[: min(self._n, self._periods.size)]
        out = {"loop": self.name, "nominal_us": 1e6 * self.period_s, "runs": self.runs, "overruns": self.overruns,
               "max_compute_us": 1e6 * self.max_compute_s}
        if periods.size == 0:
            return {**out, "period_mean_us": None, "period_max_us": None, "jitter_p50_us": None, "jitter_p99_us": None}
        jitter = np.abs(periods - self.period_s)
        p50, p99 = np.percentile(jitter, (50, 99))  # one call: each costs tens of us, whatever its size
        return {**out, "period_mean_us": 1e6 * float(periods.mean()), "period_max_us": 1e6 * float(periods.max()),
                "jitter_p50_us": 1e6 * float(p50), "jitter_p99_us": 1e6 * float(p99)}
