"""A real-time fleet the machine cannot carry refuses to arm and says why, instead of failing to take off.

Eight followers, their world, leader and router all pinned to one core (``sched_setaffinity`` before
the launch: every child inherits it), with an unrelated process spinning on that core, cannot keep a
1 kHz loop: each heli-fcs falls behind and flies only
the newest of the states that queued up. Arming is then refused with the share of states skipped and
the limit (``COM_RT_SKIP_MAX``, fcs/realtime_check.py). The same fleet on every core of the machine
is the control case (docs/performance.md). Minutes long: `python -m pytest -m load`.
"""

from __future__ import annotations

import os
import random
import re
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario, start_fleet
from gcs_tools.station.ground_station import GroundStation
from heliform.fleet import load_fleet
from heliform.mavlink import heliform_dialect as mavlink

pytestmark = [pytest.mark.system, pytest.mark.load]

M = mavlink
FOLLOWERS = list(range(1, 9))
SKIPPED = re.compile(r"arming refused: the real-time loop skipped (\d+)% of plant states in the last "
                     r"([\d.]+) s \(COM_RT_SKIP_MAX 5%\)")


@contextmanager
def busy(core: int):
    """An unrelated process spinning on ``core`` (started once the fleet is up: it would slow the start-up
    too). Eight followers alone load one core of this machine kind just past the limit (5-6 % of states
    skipped); with a neighbour spinning on it they skip several times the limit, as on a busy machine."""
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    os.sched_setaffinity(burner.pid, {core})
    try:
        yield
    finally:
        burner.kill()
        burner.wait()


def test_eight_real_time_followers_on_one_core_refuse_to_arm_naming_the_share_of_states_skipped(tmp_path) -> None:
    offset = random.randrange(0, 900)
    watch_port = 13000 + offset
    path = write_fleet_file(tmp_path / "fleet.toml", str(idle_scenario(tmp_path / "idle.toml", len(FOLLOWERS))),
                            clock="realtime", step_timeout_s=60.0, base_port=11000 + offset,
                            zenoh_port=12000 + offset, gcs_port=14000 + offset, api_base_port=16000 + offset,
                            extra_gcs_endpoints=(f"udp:127.0.0.1:{watch_port}",))
    cores = os.sched_getaffinity(0)
    gs = GroundStation(listen=("127.0.0.1", watch_port))
    with FleetProcesses(tmp_path) as procs:
        try:
            os.sched_setaffinity(0, {min(cores)})
            try:
                start_fleet(procs, load_fleet(path), path, ["--start", "ground"], [])
            finally:
                os.sched_setaffinity(0, cores)
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline and not all(
                    s in gs.vehicles and gs.vehicles[s].heartbeat is not None for s in FOLLOWERS):
                gs.pump(0.2)
            assert all(s in gs.vehicles for s in FOLLOWERS), sorted(gs.vehicles)
            with busy(min(cores)):
                gs.pump(3.0)  # more than the check's 2 s window of flying (or skipping) states
                answers = gs.action.arm(FOLLOWERS)
        finally:
            gs.close()
            procs.stop_all()
    refused = {a.system_id: a for a in answers if not a.accepted}
    assert sorted(refused) == FOLLOWERS, [a.describe() for a in answers]
    for answer in refused.values():
        assert answer.result == M.MAV_RESULT_DENIED
        match = SKIPPED.search(answer.text)
        assert match, answer.describe()
        assert int(match.group(1)) > 5 and 0.5 <= float(match.group(2)) <= 2.2
