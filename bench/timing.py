"""Timing of one call, shared by the block benchmarks (``bench/inprocess.py``, ``bench/hil_codec.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["best_us_per_call"]


def best_us_per_call(fn: Callable[[], object], calls: int = 5000, repeats: int = 5) -> float:
    """Microseconds per call of ``fn()``: the best of ``repeats`` runs of ``calls`` calls (warm)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6
