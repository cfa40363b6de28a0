"""The ``hil`` suite: what a bench test of real hardware checks, over a serial line, in real time.

By default the suite builds its own bench: a SITL world in real-time mode behind a
pseudo-terminal pair whose relay enforces the byte budget of a 3 Mbaud UART
(:mod:`tests.support.pty_relay`), one heli-fcs on the other end (``--plant serial:...``), the
router and the virtual leader. With ``HELIFORM_HIL_PLANT=ENDPOINT`` (e.g.
``serial:/dev/ttyUSB0:3000000`` or ``tcp:192.168.1.20:4560``) it runs heli-fcs against
whatever speaks the world's side of the HIL link there (docs/hil.md), and skips the one check
that needs to cut the line itself.

Every check runs twice, once per state source of heli-fcs (``--state-source``): ``truth`` flies on
the world's ``ODOMETRY``; ``ekf`` on its onboard estimator, fed ``HIL_SENSOR`` at the IMU rate and
``HIL_GPS`` from the scenario's ``rtk`` sensors the way PX4's HIL is fed (docs/hil.md).

    python -m pytest -m hil -q
"""

from __future__ import annotations

import json
import math
import os
import random
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario
from heliform.protocol import Mode
from heliform.px4_mode import custom_mode
from tests.support.mavlink_recorder import MavlinkRecorder
from tests.support.pty_relay import PtyRelay

pytestmark = pytest.mark.hil
M = mavlink
PLANT = os.environ.get("HELIFORM_HIL_PLANT")
BAUD = 3_000_000
STANDBY, UNINIT = M.MAV_STATE_STANDBY, M.MAV_STATE_UNINIT
HOLD = custom_mode(Mode.HOLD)  # PX4 AUTO.LOITER
# [fleet] rt_priority for the bench (0: normal scheduling). HELIFORM_HIL_RT_PRIORITY=P makes the
# world and heli-fcs ask for SCHED_FIFO P (and the relay P + 1) on a machine shared with other load.
RT_PRIORITY = int(os.environ.get("HELIFORM_HIL_RT_PRIORITY", "0"))


@pytest.fixture(scope="module", params=["truth", "ekf"])
def bench(request, tmp_path_factory):
    source = request.param
    out = tmp_path_factory.mktemp(f"hil-{source}")
    offset = random.randrange(0, 900)
    scenario = idle_scenario(out / "bench.toml", 1)
    if source == "ekf":  # the world sends the rtk sensors; heli-fcs flies on its estimator
        scenario.write_text(scenario.read_text() + '\n[sensors]\nprofile = "rtk"\n')
    fleet = write_fleet_file(out / "fleet.toml", str(scenario), name="bench", clock="realtime",
                             base_port=24000 + offset, zenoh_port=25000 + offset, gcs_port=26000 + offset,
                             api_base_port=27000 + offset, step_timeout_s=5.0, rt_priority=RT_PRIORITY)
    relay = None if PLANT else PtyRelay(BAUD, rt_priority=RT_PRIORITY + 1 if RT_PRIORITY else 0)
    gs = MavlinkRecorder(26000 + offset)
    with FleetProcesses(out) as procs:
        router = procs.start("router", ["-m", "gcs_tools.fleet.router", "--listen", f"tcp/127.0.0.1:{25000 + offset}"])
        procs.wait_for_line(router, "ready", 30.0)
        if relay is not None:
            procs.start("world", ["-m", "sitl.cli", "serve", "--config", str(fleet), "--start", "ground",
                                  "--vehicle-link", f"1=serial:{relay.a}:{BAUD}"], stop_first=True)
        plant = PLANT or f"serial:{relay.b}:{BAUD}"
        procs.start("leader", ["-m", "fcs.cli", "--config", str(fleet), "--leader"])
        fcs = procs.start("fcs1", ["-m", "fcs.cli", "--config", str(fleet), "--id", "1", "--plant", plant,
                                   "--state-source", source])
        try:
            assert wait_status(gs, STANDBY, 90.0), f"no healthy heartbeat; see {fcs.log_path}"
            yield {"gs": gs, "relay": relay, "procs": procs, "fcs": fcs, "source": source}
        finally:
            gs.close()
            procs.stop_all()
            if relay is not None:
                relay.close()


def last_heartbeat(gs: MavlinkRecorder):
    beats = [m for m in gs.by_type["HEARTBEAT"] if m.get_srcSystem() == 1]
    return beats[-1] if beats else None


def wait_status(gs: MavlinkRecorder, status: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        gs.pump(0.2)
        beat = last_heartbeat(gs)
        if beat is not None and beat.system_status == status:
            return True
    return False


def positions(gs: MavlinkRecorder, since: int) -> list:
    return [m for m in gs.by_type["LOCAL_POSITION_NED"][since:] if m.get_srcSystem() == 1]


def test_the_link_comes_up_and_the_vehicle_sends_a_disarmed_helicopter_heartbeat(bench) -> None:
    beat = last_heartbeat(bench["gs"])
    assert (beat.type, beat.autopilot, beat.system_status) == (M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_PX4,
                                                                STANDBY)
    assert not beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    relay = bench["relay"]
    if relay is not None:  # the states and answers really cross the line
        end = time.monotonic() + 10.0
        while min(relay.moved) <= 10_000 and time.monotonic() < end:
            bench["gs"].pump(0.1)
        assert min(relay.moved) > 10_000, relay.moved


def test_takeoff_while_disarmed_is_refused_with_a_reason(bench) -> None:
    gs = bench["gs"]
    ack = gs.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
    assert ack is not None and ack.result == M.MAV_RESULT_DENIED
    gs.pump(0.5)
    assert any("arm" in text.lower() for text in gs.statustexts(1)), gs.statustexts(1)


@pytest.mark.skipif(PLANT is not None, reason="cutting the line needs the suite's own relay")
def test_arming_with_the_line_cut_is_refused_and_the_vehicle_says_why(bench) -> None:
    gs, relay = bench["gs"], bench["relay"]
    relay.pause()
    try:
        assert wait_status(gs, UNINIT, 10.0), "the vehicle did not report its plant link down"
        ack = gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED
        gs.pump(0.5)
        assert any("plant link" in text for text in gs.statustexts(1)), gs.statustexts(1)
    finally:
        relay.resume()
    assert wait_status(gs, STANDBY, 20.0), "the link did not come back"


def test_the_vehicle_takes_off_holds_a_hover_within_0p2_m_for_10_s_lands_and_disarms(bench) -> None:
    gs = bench["gs"]
    assert gs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    start = positions(gs, 0)[-1]
    assert gs.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0).result == M.MAV_RESULT_ACCEPTED
    end = time.monotonic() + 40
    while time.monotonic() < end and last_heartbeat(gs).custom_mode != HOLD:
        gs.pump(0.2)
    assert last_heartbeat(gs).custom_mode == HOLD, "takeoff did not complete"
    since = len(gs.by_type["LOCAL_POSITION_NED"])
    gs.pump(10.0)
    hover = positions(gs, since)
    assert len(hover) >= 50  # 10 Hz stream on the wall clock
    worst = max(math.dist((m.x, m.y, m.z), (start.x, start.y, -5.0)) for m in hover)
    assert worst < 0.2, f"hover wandered {worst:.3f} m from the takeoff target"
    assert gs.command(1, M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    end = time.monotonic() + 40
    while time.monotonic() < end and last_heartbeat(gs).base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
        gs.pump(0.2)
    assert not last_heartbeat(gs).base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "did not disarm after landing"
    assert abs(positions(gs, 0)[-1].z) < 0.1
    print(f"hover ({bench['source']}): worst {worst:.3f} m over {len(hover)} samples", file=sys.stderr)


def _late_estimator_status(bench) -> list:
    """The second half of vehicle 1's ESTIMATOR_STATUS so far (the ekf bench only)."""
    if bench["source"] != "ekf":
        pytest.skip("the truth source runs no estimator (no ESTIMATOR_STATUS)")
    gs = bench["gs"]
    gs.pump(2.0)
    status = [m for m in gs.by_type["ESTIMATOR_STATUS"] if m.get_srcSystem() == 1]
    assert len(status) >= 2, "no ESTIMATOR_STATUS"
    return status[len(status) // 2:]


def test_on_the_ekf_source_the_estimator_stays_aligned_on_an_rtk_fixed_fix(bench) -> None:
    late = _late_estimator_status(bench)
    assert all(m.flags != 0 for m in late), [m.flags for m in late]
    fixes = [m for m in bench["gs"].by_type["GPS_RAW_INT"] if m.get_srcSystem() == 1]
    assert fixes and fixes[-1].fix_type == M.GPS_FIX_TYPE_RTK_FIXED


def test_on_the_ekf_source_the_median_late_test_ratio_is_below_one(bench) -> None:
    """Measured 0.09-0.12; the largest under 0.5 since the IMU feels the touchdown (10-36 before, docs/hil.md)."""
    late = _late_estimator_status(bench)
    ratios = sorted(max(m.vel_ratio, m.pos_horiz_ratio, m.pos_vert_ratio, m.mag_ratio) for m in late)
    print(f"ekf bench: {len(late)} late ESTIMATOR_STATUS, test ratio median {ratios[len(ratios) // 2]:.3f}, "
          f"max {ratios[-1]:.3f}", file=sys.stderr)
    assert ratios[len(ratios) // 2] < 1.0, ratios


@pytest.mark.skipif(PLANT is not None, reason="measured against the SITL world's exact ODOMETRY")
def test_on_the_ekf_source_the_estimate_stays_within_2_cm_rms_of_the_truth_through_the_flight_and_landing(
        bench) -> None:
    """The vehicle's own figures (its log's ``estimation:`` line, written as it stops), from t = 15 s: the
    hover, the descent, the touchdown and the seconds on the ground. Measured 0.95-0.96 cm RMS, 2.2-2.3 cm at
    worst, 0.42-0.49 deg RMS and no fix rejected, with the touchdown in the IMU's samples
    (sitl.contact_motion) and its clipped part in the filter's velocity noise (docs/hil.md); 11 cm RMS,
    0.7-0.76 m at worst and 30 fixes rejected when the IMU did not feel the ground stop it."""
    if bench["source"] != "ekf":
        pytest.skip("the truth source runs no estimator")
    bench["procs"].stop(bench["fcs"])  # its last test: it logs its estimation figures as it stops
    lines = [line for line in bench["fcs"].log_path.read_text().splitlines() if "estimation: " in line]
    assert lines, f"no estimation line in {bench['fcs'].log_path}"
    summary = json.loads(lines[-1].split("estimation: ", 1)[1])
    late = summary["error"]["after_15s"]
    print(f"ekf bench: estimation after 15 s {late}, rejected {summary['innovations_rejected']}", file=sys.stderr)
    assert late["samples"] > 5000  # the takeoff ends near 15 s; the hover and landing follow
    assert late["position_m_rms"] < 0.02 and late["position_m_max"] < 0.1, late
    assert math.degrees(late["attitude_rad_rms"]) < 1.0, late
    assert summary["innovations_rejected"]["gnss_pos"] <= 3, summary["innovations_rejected"]
