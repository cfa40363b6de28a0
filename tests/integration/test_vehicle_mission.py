"""A follower's own mission on a real heli-fcs against the world (lockstep, loopback): the count it answers with,
an upload of global items checked against its envelope, the flight in mode MISSION with every item reported,
the refusal in FORMATION, and the mission kept in its file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from heliform.geodesy import ned_to_geodetic
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from tests.support.one_vehicle import one_vehicle_fleet

M = mavlink


@pytest.fixture(scope="module")
def one(tmp_path_factory):
    """Vehicle 1 armed and holding at 4 m (and the leader)."""
    with one_vehicle_fleet(tmp_path_factory.mktemp("vehicle_mission"), "mission") as one:
        yield {"gs": one.gs, "fleet": one.fleet}


def _answer(gs, msg, kind: str, timeout_s: float = 3.0):
    """Send ``msg`` to vehicle 1 and return its first answer of type ``kind`` (None: none)."""
    gs.send(1, msg)
    return gs.wait_for(lambda m: m.get_type() == kind and m.get_srcSystem() == 1, timeout_s)


def _item(fleet, seq: int, north: float, east: float, alt: float, command=M.MAV_CMD_NAV_WAYPOINT):
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], fleet.home_lat_deg, fleet.home_lon_deg, fleet.home_alt_m)
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, 0, 0,
                                              0, math.nan, round(lat * 1e7), round(lon * 1e7), alt)


def _upload(gs, items) -> int:
    """Upload ``items`` to vehicle 1 answering its requests; return the ACK's result."""
    request = _answer(gs, M.MAVLink_mission_count_message(1, 1, len(items)), "MISSION_REQUEST_INT")
    while request is not None:
        reply = _answer(gs, items[request.seq], "MISSION_REQUEST_INT" if request.seq < len(items) - 1
                        else "MISSION_ACK")
        if reply is None or reply.get_type() == "MISSION_ACK":
            return -1 if reply is None else reply.type
        request = reply
    return -1


def test_a_follower_without_a_mission_answers_the_list_request_with_a_count_of_zero(one) -> None:
    count = _answer(one["gs"], M.MAVLink_mission_request_list_message(1, 1), "MISSION_COUNT")
    assert count is not None and count.count == 0


def test_a_follower_refuses_an_item_outside_its_envelope_naming_the_item(one) -> None:
    gs, fleet = one["gs"], one["fleet"]
    since = gs.request_start()
    result = _upload(gs, [_item(fleet, 0, 5.0, 0.0, 4.0), _item(fleet, 1, 5.0, 0.0, 200.0)])
    assert result == M.MAV_MISSION_INVALID
    assert "mission refused: mission item 1: altitude 200.0 m above GF_ALT_MAX 120 m" in gs.reason(1, since)


def test_a_follower_holding_flies_its_mission_reports_every_item_and_ends_holding_at_the_last(one) -> None:
    gs, fleet = one["gs"], one["fleet"]
    assert gs.action.arm([1])[0].accepted
    assert gs.action.takeoff([1], 4.0)[0].accepted
    assert gs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "takeoff complete" in m.text, 60.0) is not None
    items = [_item(fleet, 0, 3.0, 0.0, 5.0), _item(fleet, 1, 3.0, 3.0, 5.0)]
    assert _upload(gs, items) == M.MAV_MISSION_ACCEPTED
    count = _answer(gs, M.MAVLink_mission_request_list_message(1, 1), "MISSION_COUNT")
    assert count.count == 2
    reached: list[int] = []
    gs.listeners.append(lambda m: reached.append(m.seq) if m.get_type() == "MISSION_ITEM_REACHED"
                        and m.get_srcSystem() == 1 else None)
    since = gs.request_start()
    assert gs.action.command([1], M.MAV_CMD_MISSION_START, 0, 0)[0].accepted
    assert gs.wait_for(lambda m: m.get_type() == "HELIFORM_FORMATION_STATUS" and m.get_srcSystem() == 1
                       and m.mode == Mode.MISSION, 5.0) is not None
    done = gs.wait_for(lambda m: m.get_type() == "MISSION_CURRENT" and m.get_srcSystem() == 1
                       and m.mission_state == M.MISSION_STATE_COMPLETE, 40.0)
    assert done is not None and (done.seq, done.total) == (1, 2)
    assert reached == [0, 1]
    gs.pump(3.0)
    assert "mission done: holding" in gs.texts_since(1, since)
    np.testing.assert_allclose(gs.vehicles[1].position_ned_m, [3.0, 3.0, -5.0], atol=0.3)
    saved = json.loads((fleet.params_dir / "mission_1.json").read_text())
    assert [row[0] for row in saved["items"]] == [0, 1]


def test_a_follower_in_formation_refuses_mission_start_with_the_reason(one) -> None:
    gs = one["gs"]
    assert gs.action.set_mode([1], Mode.FORMATION)[0].accepted
    since = gs.request_start()
    (answer,) = gs.action.command([1], M.MAV_CMD_MISSION_START, 0, 0)
    assert answer.result == M.MAV_RESULT_DENIED
    assert "in FORMATION the formation flies the leader's mission" in gs.reason(1, since)
