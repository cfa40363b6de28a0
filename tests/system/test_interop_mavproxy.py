"""MAVProxy (unmodified, a subprocess driven through its standard input) against an idle fleet of four.

One fleet per module (:mod:`tests.support.interop_fleet`); each test runs one short MAVProxy session on the
fleet's client port with ``--target-system N`` while heliform's ground station watches (and arms and takes off
the follower first where a test needs it in the air). Tests marked ``xfail(strict=True)`` failed before
Part 13 for the reason they give (docs/interop.md).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from heliform.mavlink import heliform_dialect as mavlink
from tests.support.interop_fleet import LEADER, PX4_HOLD, PX4_LAND, PX4_RTL, idle_fleet, px4_mode

M = mavlink
#: On PATH, or next to this interpreter (a venv run without activating it).
MAVPROXY = shutil.which("mavproxy.py") or shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
pytestmark = [pytest.mark.system, pytest.mark.interop,
              pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install -e '.[interop]')")]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    with idle_fleet(tmp_path_factory.mktemp("mavproxy"), n_clients=1) as running:
        yield running


def mavproxy(fleet, cwd, sysid: int, *commands: str, settle_s: float = 4.0, each_s: float = 3.0,
             watch=None) -> str:
    """Run MAVProxy against ``sysid``: wait ``settle_s``, type each command ``each_s`` apart, exit; pump the
    ground station meanwhile (``watch()`` after each pump); return MAVProxy's output (also in ``cwd/mavproxy.log``)."""
    lines = [f"sleep {settle_s}", "echo 'set moddebug 3'", f"echo 'vehicle {sysid}'", "sleep 1"]  # tracebacks
    for command in commands:
        lines += [f"echo '{command}'", f"sleep {each_s}"]
    lines.append("echo exit")
    proc = subprocess.Popen([MAVPROXY, f"--master=udpin:127.0.0.1:{fleet.client_ports[0]}",
                             f"--target-system={sysid}", "--nowait"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=cwd)
    feeder = subprocess.Popen(["sh", "-c", "; ".join(lines)], stdout=proc.stdin)
    fed_at = None
    budget = settle_s + 1 + each_s * len(commands) + 15.0
    start = time.monotonic()
    while proc.poll() is None and time.monotonic() - start < budget:
        fleet.gs.pump(0.2)
        if watch is not None:
            watch()
        if fed_at is None and feeder.poll() is not None:
            fed_at = time.monotonic()
        if fed_at is not None and time.monotonic() - fed_at > 3.0:
            break
    feeder.wait(5)
    if proc.poll() is None:
        proc.kill()
    output = proc.communicate(timeout=10)[0]
    (Path(cwd) / "mavproxy.log").write_text(output)  # kept for reading after a failure
    return output


def airborne(fleet, sysid: int) -> None:
    """Arm and take off ``sysid`` with heliform's own ground station; wait until it is above 1.5 m."""
    gs = fleet.gs
    if gs.vehicles[sysid].armed and -gs.vehicles[sysid].position_ned_m[2] > 1.5:
        return
    assert gs.command([sysid], M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].accepted
    nan = float("nan")
    assert gs.command([sysid], M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, 5.0)[0].accepted
    assert fleet.pump_until(lambda: -gs.vehicles[sysid].position_ned_m[2] > 1.5, 20.0)


def modes_seen(fleet, sysid: int, seen: list) -> None:
    mode = px4_mode(fleet.gs.vehicles[sysid].heartbeat)
    if not seen or seen[-1] != mode:
        seen.append(mode)


def test_mavproxy_mode_lists_the_px4_mode_names_for_a_follower(fleet, tmp_path) -> None:
    out = mavproxy(fleet, tmp_path, 1, "mode", each_s=2.0)
    assert "Detected vehicle 1:1" in out
    (listed,) = re.findall(r"Available modes:\s+(.*)", out)[:1] or [""]
    names = {name.strip() for name in listed.split(",")}
    assert {"LOITER", "MISSION", "RTL", "LAND", "TAKEOFF", "OFFBOARD"} <= names


@pytest.mark.xfail(strict=True, reason="pymavlink 2.4.50's set_mode_px4 passes px4_map's (flags, main, sub) tuple "
                                       "as param1: struct.error in MAVProxy, nothing is sent for a PX4 autopilot "
                                       "(docs/interop.md section 5; `long DO_SET_MODE 1 4 3` works)")
def test_mavproxy_mode_loiter_puts_a_flying_follower_in_hold(fleet, tmp_path) -> None:
    airborne(fleet, 2)
    seen: list = []
    out = mavproxy(fleet, tmp_path, 2, "mode LOITER", watch=lambda: modes_seen(fleet, 2, seen))
    assert "DO_SET_MODE: ACCEPTED" in out
    assert seen[-1] == PX4_HOLD


@pytest.mark.xfail(strict=True, reason="pymavlink 2.4.50's set_mode_px4 passes px4_map's tuple as param1: "
                                       "MAVProxy's rtl fails with struct.error before sending (docs/interop.md "
                                       "section 5; `long NAV_RETURN_TO_LAUNCH` works)")
def test_mavproxy_rtl_puts_a_flying_follower_in_return_to_launch(fleet, tmp_path) -> None:
    airborne(fleet, 3)
    seen: list = []
    out = mavproxy(fleet, tmp_path, 3, "rtl", watch=lambda: modes_seen(fleet, 3, seen))
    assert "DO_SET_MODE: ACCEPTED" in out
    assert PX4_RTL in seen


def test_mavproxy_long_commands_return_a_flying_follower_to_launch_and_put_it_in_hold(fleet, tmp_path) -> None:
    airborne(fleet, 1)
    seen: list = []
    out = mavproxy(fleet, tmp_path, 1, "long NAV_RETURN_TO_LAUNCH", "long DO_SET_MODE 1 4 3",
                   watch=lambda: modes_seen(fleet, 1, seen))
    assert "NAV_RETURN_TO_LAUNCH: ACCEPTED" in out and "DO_SET_MODE: ACCEPTED" in out
    assert PX4_RTL in seen and seen[-1] == PX4_HOLD


def test_mavproxy_land_lands_a_flying_follower(fleet, tmp_path) -> None:
    airborne(fleet, 4)
    seen: list = []
    out = mavproxy(fleet, tmp_path, 4, "land", watch=lambda: modes_seen(fleet, 4, seen))
    assert "DO_LAND_START: ACCEPTED" in out
    assert PX4_LAND in seen


def _plan(fleet, path) -> int:
    """A QGC WPL 110 file: home and 3 global waypoints 20 m around the leader at 10 m; return the item count."""
    lat, lon = 47.397742, 8.5455144
    d = 20.0 / 111_320.0
    rows = [(0, 1, 0, 16, lat, lon, 488.0)] + [
        (i + 1, 0, 3, 16, lat + dn, lon + de, 10.0) for i, (dn, de) in enumerate([(d, 0), (d, d), (0, d)])]
    text = "QGC WPL 110\n" + "".join(f"{seq}\t{cur}\t{frame}\t{cmd}\t0\t0\t0\t0\t{la:.7f}\t{lo:.7f}\t{alt}\t1\n"
                                     for seq, cur, frame, cmd, la, lo, alt in rows)
    path.write_text(text)
    return len(rows)


def test_mavproxy_wp_load_uploads_a_global_mission_to_the_leader(fleet, tmp_path) -> None:
    count = _plan(fleet, tmp_path / "square.txt")
    out = mavproxy(fleet, tmp_path, LEADER, f"wp load {tmp_path / 'square.txt'}", each_s=5.0)
    assert f"Loaded {count} waypoints from" in out
    assert f"Sent all {count} waypoints" in out


def test_mavproxy_wp_list_downloads_the_leaders_mission(fleet, tmp_path) -> None:
    out = mavproxy(fleet, tmp_path, LEADER, "wp list", each_s=4.0)
    assert re.search(r"Requesting \d+ waypoints", out), out[-2000:]
    assert re.search(r"Saved \d+ waypoints", out), out[-2000:]
