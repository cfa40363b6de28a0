"""Reading a fleet's processes from their logs, for the tests that start them one by one."""

from __future__ import annotations

import time

from gcs_tools.fleet.launcher import ProcessRecord
from gcs_tools.fleet.up import sim_time

__all__ = ["wait_log", "wait_sim_time"]


def wait_log(record: ProcessRecord, text: str, timeout_s: float, since: int = 0, pump=None) -> float:
    """Wall seconds until ``text`` is in the record's log after offset ``since``.

    ``pump``: a ground station to serve meanwhile (its ``pump(s)``), else sleep.
    """
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        if text in record.log_path.read_text(errors="replace")[since:]:
            return time.monotonic() - start
        pump.pump(0.05) if pump is not None else time.sleep(0.05)
    raise AssertionError(f"{record.name}: no {text!r} within {timeout_s} s:\n{record.log_path.read_text()[-2000:]}")


def wait_sim_time(world: ProcessRecord, t_s: float, pump=None, timeout_s: float = 120.0) -> float:
    """Wait until the world's progress lines say ``t >= t_s`` (it must keep running); its time then."""
    end = time.monotonic() + timeout_s
    while (now := sim_time(world.log_path)) < t_s:
        assert time.monotonic() < end, f"the world never reached t = {t_s} s (at {now} s)"
        assert world.process.poll() is None, world.log_path.read_text()[-2000:]
        pump.pump(0.05) if pump is not None else time.sleep(0.05)
    return now
