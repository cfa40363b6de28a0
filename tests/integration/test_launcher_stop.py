"""The launcher's stop order, on real processes: the ``stop_first`` ones alone and first, then the
others signalled together, then the ``stop_last`` ones once those have exited."""

from __future__ import annotations

import sys
import time

from gcs_tools.fleet.launcher import FleetProcesses

# A process that says "ready", and on SIGTERM writes when it got it, lingers 0.3 s (as a heli-fcs
# closing its links does), writes when it exits, and exits 0.
CHILD = """
import signal, sys, time
def on_term(*_):
    print("term", time.time(), flush=True)
    time.sleep(0.3)
    print("exit", time.time(), flush=True)
    sys.exit(0)
signal.signal(signal.SIGTERM, on_term)
print("ready", flush=True)
while True:
    time.sleep(0.05)
"""


def _stamps(path) -> dict[str, float]:
    return {word: float(t) for word, t in (line.split() for line in path.read_text().splitlines()[1:])}


def test_stop_all_stops_the_first_alone_signals_the_middle_together_and_the_last_after_them(tmp_path) -> None:
    with FleetProcesses(tmp_path) as procs:
        last = procs.start("router", [sys.executable, "-c", CHILD], stop_last=True)
        first = procs.start("world", [sys.executable, "-c", CHILD], stop_first=True)
        middle = [procs.start(f"fcs{i}", [sys.executable, "-c", CHILD]) for i in (1, 2, 3)]
        for record in (last, first, *middle):
            procs.wait_for_line(record, "ready", 30.0)
    stamps = {r.name: _stamps(r.log_path) for r in (last, first, *middle)}
    assert all(r.process.returncode == 0 and r.stopped_by_launcher for r in (last, first, *middle))
    mids = [stamps[r.name] for r in middle]
    assert stamps["world"]["exit"] < min(m["term"] for m in mids)      # the world alone, first
    assert max(m["term"] for m in mids) < min(m["exit"] for m in mids)  # all three signalled before any left
    assert max(m["exit"] for m in mids) < stamps["router"]["term"]      # the router after them
    assert time.time() > stamps["router"]["exit"]
