"""The safety envelope and the audit log of one real heli-fcs against the world (lockstep, loopback):
what is refused at the door with a reason naming the limit, what changes nothing, and who did what."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from gcs_tools.station.ground_station import GroundStation
from heliform.mavlink import heliform_dialect as mavlink
from tests.support.one_vehicle import one_vehicle_fleet

M = mavlink


@pytest.fixture(scope="module")
def flying(tmp_path_factory):
    """Vehicle 1 armed and holding at 3 m."""
    with one_vehicle_fleet(tmp_path_factory.mktemp("envelope"), "envelope") as one:
        gs = one.gs
        [ack] = gs.action.command([1], M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        [ack] = gs.action.command([1], M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert gs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "takeoff complete" in m.text, 60.0) is not None
        yield {"gs": gs, "out": one.out, "fcs": one.fcs}


def _refused_text(gs: GroundStation, since: float, needle: str, timeout: float = 3.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        gs.pump(0.05)
        texts = [t for t in gs.texts_since(1, since) if needle in t]
        if texts:
            return texts[-1]
    return ""


def _audit(out) -> list[dict]:
    return [json.loads(line) for line in (out / "audit" / "vehicle_1.jsonl").read_text().splitlines()]


def test_an_underground_setpoint_is_refused_with_the_limit_named(flying) -> None:
    gs = flying["gs"]
    since = time.monotonic()
    gs.send(1, M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                               0.0, 0.0, 5.0, 0, 0, 0, 0, 0, 0, 0, 0))
    text = _refused_text(gs, since, "setpoint refused")
    assert "GF_ALT_MIN" in text
    time.sleep(1.0)
    gs.pump(0.2)
    assert -gs.vehicles[1].position_ned_m[2] > 2.0  # still up there


@pytest.mark.parametrize("p7", [float("inf"), float("-inf")])
def test_takeoff_to_an_infinite_altitude_is_refused(flying, p7) -> None:
    [ack] = flying["gs"].action.command([1], M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, p7)
    assert ack.result == M.MAV_RESULT_DENIED


def test_takeoff_above_the_ceiling_is_refused_naming_it(flying) -> None:
    gs = flying["gs"]
    since = time.monotonic()
    [ack] = gs.action.command([1], M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 300.0)
    assert ack.result == M.MAV_RESULT_DENIED
    assert "GF_ALT_MAX" in _refused_text(gs, since, "takeoff refused")


def test_arm_while_airborne_is_accepted_and_changes_nothing(flying) -> None:
    gs = flying["gs"]
    [ack] = gs.action.command([1], M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    arm = [e for e in _audit(flying["out"]) if e["kind"] == "command" and e["params"][0] == 1.0
           and e["command"] == M.MAV_CMD_COMPONENT_ARM_DISARM][-1]
    assert arm["mode_before"] == arm["mode_after"] == "HOLD"
    assert arm["rebuilt_controller"] is False


@pytest.mark.parametrize(("down_m", "ahead_us", "reason"), [
    (900.0, 1_000_000, M.HELIFORM_FORMATION_REASON_OUTSIDE_ENVELOPE),  # a slot 900 m below the leader
    (0.0, 2**63, M.HELIFORM_FORMATION_REASON_ACTIVATION_TOO_LATE),  # pending for ever: all later changes BUSY
])
def test_a_formation_outside_the_envelope_or_activating_far_ahead_is_refused(flying, down_m, ahead_us,
                                                                              reason) -> None:
    gs = flying["gs"]
    activation = min(gs.link_time_us() + ahead_us, 2**64 - 1)
    [answer] = gs.formation.set([1], np.array([[2.0, 0.0, down_m]]), [0], [True], activation, 5.0)
    assert not answer.accepted and answer.reason == reason, answer.describe()
    [status] = [gs.wait_for(lambda m: m.get_type() == "HELIFORM_FORMATION_STATUS" and m.get_srcSystem() == 1, 3.0)]
    assert status is not None and status.pending_id == 0  # nothing pending: later changes are not BUSY


def test_the_audit_log_has_every_command_with_its_source(flying) -> None:
    entries = _audit(flying["out"])
    commands = [e for e in entries if e["kind"] == "command"]
    assert [e["command"] for e in commands[:2]] == [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF]
    assert all(e["source"]["system"] == 255 and e["source"]["address"].startswith("127.0.0.1:") for e in commands)
    assert any(e["kind"] == "setpoint" and e["result"] == "refused" for e in entries)
    assert any(e["kind"] == "mode" and e["mode"] == "HOLD" for e in entries)  # takeoff complete
    refused = [e for e in entries if e["kind"] == "formation"]
    assert [e["result"] for e in refused] == ["refused", "refused"] and "GF_ALT_MIN" in refused[0]["reason"]


def test_a_forced_disarm_in_flight_is_accepted_and_told_as_critical_with_its_source(flying) -> None:
    gs = flying["gs"]
    critical = []
    gs.listeners.append(lambda m: critical.append(m.text) if m.get_type() == "STATUSTEXT"
                        and m.severity == M.MAV_SEVERITY_CRITICAL else None)
    since = time.monotonic()
    [ack] = gs.action.command([1], M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    text = _refused_text(gs, since, "FORCED DISARM")
    assert "system 255/" in text and "127.0.0.1:" in text
    assert any("FORCED DISARM" in t for t in critical)
    entry = [e for e in _audit(flying["out"]) if e["kind"] == "command"][-1]
    assert entry["params"][1] == 21196.0 and entry["mode_after"] == "STANDBY" and entry["source"]["system"] == 255
