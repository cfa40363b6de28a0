"""The mission protocol as a pure state machine (fcs.mission_protocol) and the items it keeps (fcs.mission_items):
upload, download, the legacy messages, refusals naming the item, retries and timeouts, clear and set current."""

from __future__ import annotations

import math

import pytest

from fcs.envelope import Envelope
from fcs.mission_items import MissionItem, Origin, StepKind, load_mission, mission_step, save_mission
from fcs.mission_protocol import RETRY_S, TIMEOUT_S, MissionProtocol
from heliform.geodesy import ned_to_geodetic
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink
HOME = Origin(47.397742, 8.545594, 488.0)
GCS = ("127.0.0.1", 14550)
me = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def wire(msg):
    """What the node receives: the message parsed from its bytes, with the GCS's ids."""
    return mavlink.MAVLink(None).parse_buffer(msg.pack(me))[0]


def protocol(envelope: Envelope | None = None) -> MissionProtocol:
    return MissionProtocol(lambda item: mission_step(item, HOME, envelope or Envelope()))


def global_item(seq: int, north_m: float, east_m: float, rel_alt_m: float, command=M.MAV_CMD_NAV_WAYPOINT,
                frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, param1=0.0):
    lat, lon, _ = ned_to_geodetic([north_m, east_m, 0.0], HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
    return M.MAVLink_mission_item_int_message(100, 1, seq, frame, command, int(seq == 0), 1, param1, 1.0, 0.0,
                                              math.nan, round(lat * 1e7), round(lon * 1e7), rel_alt_m)


def speed_item(seq: int, speed: float):
    return M.MAVLink_mission_item_int_message(100, 1, seq, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1,
                                              1.0, speed, -1.0, 0.0, 0, 0, math.nan)


def upload(mission: MissionProtocol, items: list, now: float = 0.0):
    """Count, then every item asked for; return the replies' messages in order."""
    out = [*mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, len(items))), GCS, now).messages]
    for item in items:
        out += mission.on_message(wire(item), GCS, now).messages
    return out


def square() -> list:
    return [global_item(0, 20.0, 0.0, 10.0), speed_item(1, 2.0), global_item(2, 20.0, 20.0, 10.0, param1=4.0),
            global_item(3, 0.0, 20.0, 10.0)]


def test_an_upload_asks_for_each_item_with_mission_request_int_and_ends_with_an_accepting_ack() -> None:
    mission = protocol()
    replies = upload(mission, square())
    assert [(m.get_type(), getattr(m, "seq", None)) for m in replies] == [
        ("MISSION_REQUEST_INT", 0), ("MISSION_REQUEST_INT", 1), ("MISSION_REQUEST_INT", 2),
        ("MISSION_REQUEST_INT", 3), ("MISSION_ACK", None)]
    assert replies[-1].type == M.MAV_MISSION_ACCEPTED
    assert (replies[0].target_system, replies[0].target_component) == (255, 190)
    assert len(mission.items) == 4 and mission.state == M.MISSION_STATE_NOT_STARTED
    steps = [mission.check(i) for i in mission.items]
    assert [s.kind for s in steps] == [StepKind.WAYPOINT, StepKind.SPEED, StepKind.WAYPOINT, StepKind.WAYPOINT]
    assert steps[2].target_ned_m == pytest.approx((20.0, 20.0, -10.0), abs=0.01)
    assert (steps[1].speed_mps, steps[2].hold_s) == (2.0, 4.0)


def test_a_download_returns_every_item_exactly_as_uploaded_to_both_request_forms() -> None:
    mission = protocol()
    sent = square()
    upload(mission, sent)
    (count,) = mission.on_message(wire(M.MAVLink_mission_request_list_message(100, 1)), GCS, 1.0).messages
    assert (count.get_type(), count.count, count.target_system) == ("MISSION_COUNT", 4, 255)
    for seq, item in enumerate(sent):
        request = (M.MAVLink_mission_request_int_message if seq % 2 else M.MAVLink_mission_request_message)
        (back,) = mission.on_message(wire(request(100, 1, seq)), GCS, 1.0).messages
        assert back.get_type() == "MISSION_ITEM_INT"
        fields = ("seq", "frame", "command", "current", "autocontinue", "x", "y", "param1", "param2", "param3")
        assert [getattr(back, f) for f in fields] == [getattr(wire(item), f) for f in fields]
        assert [back.z, back.param4] == pytest.approx([item.z, item.param4], nan_ok=True)
    (ack,) = mission.on_message(wire(M.MAVLink_mission_request_int_message(100, 1, 4)), GCS, 1.0).messages
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", M.MAV_MISSION_INVALID_SEQUENCE)


def test_a_legacy_mission_item_is_taken_as_the_float_form_of_the_item() -> None:
    mission = protocol()
    mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, 2)), GCS, 0.0)
    lat, lon = HOME.lat_deg + 1e-4, HOME.lon_deg + 2e-4
    legacy = M.MAVLink_mission_item_message(100, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                                            1, 1, 0, 0, 0, 0, lat, lon, 12.0)
    (ask,) = mission.on_message(wire(legacy), GCS, 0.0).messages
    assert (ask.get_type(), ask.seq) == ("MISSION_REQUEST_INT", 1)
    local = M.MAVLink_mission_item_message(100, 1, 1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                           0, 0, 0, 0, 3.25, -4.5, -8.0)
    (ack,) = mission.on_message(wire(local), GCS, 0.0).messages
    assert ack.type == M.MAV_MISSION_ACCEPTED
    first, second = mission.items
    got = wire(legacy)  # float32 degrees: good to ~0.5 m at this latitude (why MISSION_ITEM_INT exists)
    assert abs(got.x - lat) < 5e-6
    assert (first.frame, first.x, first.y, first.z) == (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, round(got.x * 1e7),
                                                         round(got.y * 1e7), 12.0)
    assert (second.x, second.y, second.z) == (32_500, -45_000, -8.0)
    assert mission.check(first).target_ned_m == pytest.approx((11.13, 15.01, -12.0), abs=0.5)


@pytest.mark.parametrize(("bad", "result", "words"), [
    (global_item(1, 5, 5, 10, frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME, "mission item 1: frame 12"),
    (global_item(1, 5, 5, 10, command=M.MAV_CMD_NAV_LOITER_TURNS), M.MAV_MISSION_UNSUPPORTED,
     "mission item 1: command 18 not supported"),
    (global_item(1, 5, 5, 0.5), M.MAV_MISSION_INVALID, "mission item 1: altitude 0.5 m below GF_ALT_MIN 1 m"),
    (global_item(1, 5, 5, 130.0), M.MAV_MISSION_INVALID, "mission item 1: altitude 130.0 m above GF_ALT_MAX"),
    (global_item(1, 1200, 0, 10), M.MAV_MISSION_INVALID, "mission item 1: 1200.0 m from home beyond GF_MAX_HOR"),
    (global_item(1, 5, 5, math.nan), M.MAV_MISSION_INVALID, "mission item 1: altitude not finite"),
    (global_item(1, 5, 5, 10, param1=-2.0), M.MAV_MISSION_INVALID_PARAM1, "mission item 1: hold time -2 s"),
    (speed_item(1, 45.0), M.MAV_MISSION_INVALID_PARAM2, "mission item 1: speed 45 m/s not in (0, 20]"),
])
def test_a_bad_item_ends_the_upload_with_its_result_and_a_reason_naming_the_item(bad, result, words) -> None:
    mission = protocol()
    upload(mission, square())
    mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, 2)), GCS, 0.0)
    mission.on_message(wire(global_item(0, 5, 0, 10)), GCS, 0.0)
    reply = mission.on_message(wire(bad), GCS, 0.0)
    (ack,) = reply.messages
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", result)
    assert reply.text.startswith("mission refused: " + words), reply.text
    assert len(mission.items) == 4 and not mission.uploading  # the last complete mission stays


def test_an_unanswered_request_is_sent_again_every_retry_alternating_its_form_until_the_timeout() -> None:
    mission = protocol()
    mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, 2)), GCS, 10.0)
    assert mission.poll(10.0 + RETRY_S / 2).messages == []
    kinds, k = [], 0
    while mission.uploading:  # polled every 0.1 s: a retry every 0.3 s (the first poll past RETRY_S)
        k += 1
        reply = mission.poll(10.0 + k * 0.1)
        kinds += [(m.get_type(), m.seq, k) for m in reply.messages]
    assert k == 51 and k * 0.1 == pytest.approx(TIMEOUT_S + 0.1)  # the first poll more than TIMEOUT_S after the count
    assert kinds[:3] == [("MISSION_REQUEST", 0, 3), ("MISSION_REQUEST_INT", 0, 6), ("MISSION_REQUEST", 0, 9)]
    assert len(kinds) == 16
    assert reply.text == "mission upload timed out: no item 0 of 2 for 5 s (mission unchanged)"
    assert mission.items == []


def test_a_repeated_item_is_left_to_the_retry_and_a_repeat_after_the_ack_gets_the_ack_again() -> None:
    mission = protocol()
    mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, 2)), GCS, 0.0)
    mission.on_message(wire(global_item(0, 5, 0, 10)), GCS, 0.0)
    assert mission.on_message(wire(global_item(0, 5, 0, 10)), GCS, 0.1).messages == []
    (ask,) = mission.poll(0.1 + RETRY_S + 0.01).messages
    assert ask.seq == 1
    (ack,) = mission.on_message(wire(global_item(1, 5, 5, 10)), GCS, 0.5).messages
    (again,) = mission.on_message(wire(global_item(1, 5, 5, 10)), GCS, 1.0).messages
    assert ack.type == again.type == M.MAV_MISSION_ACCEPTED


def test_clear_all_and_a_count_of_zero_empty_the_mission_and_set_current_moves_the_current_item() -> None:
    mission = protocol()
    upload(mission, square())
    reply = mission.on_message(wire(M.MAVLink_mission_set_current_message(100, 1, 2)), GCS, 0.0)
    (current,) = reply.messages
    assert reply.current_set and (current.seq, current.total, current.mission_state) == (
        2, 4, M.MISSION_STATE_NOT_STARTED)
    reply = mission.on_message(wire(M.MAVLink_mission_set_current_message(100, 1, 9)), GCS, 0.0)
    assert not reply.current_set and reply.messages[0].seq == 2 and "no item 9" in reply.text
    reply = mission.on_message(wire(M.MAVLink_mission_clear_all_message(100, 1)), GCS, 0.0)
    assert reply.changed and reply.messages[0].type == M.MAV_MISSION_ACCEPTED
    assert (mission.items, mission.current, mission.state) == ([], 0, M.MISSION_STATE_NO_MISSION)
    upload(mission, square())
    reply = mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, 0)), GCS, 0.0)
    assert reply.changed and mission.items == []
    (count,) = mission.on_message(wire(M.MAVLink_mission_request_list_message(100, 1)), GCS, 0.0).messages
    assert count.count == 0


def test_fence_and_rally_transfers_are_unsupported_and_their_lists_are_empty() -> None:
    mission = protocol()
    (ack,) = mission.on_message(wire(M.MAVLink_mission_count_message(100, 1, 3, M.MAV_MISSION_TYPE_FENCE)),
                                GCS, 0.0).messages
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_UNSUPPORTED, M.MAV_MISSION_TYPE_FENCE)
    (count,) = mission.on_message(wire(M.MAVLink_mission_request_list_message(100, 1, M.MAV_MISSION_TYPE_RALLY)),
                                  GCS, 0.0).messages
    assert (count.count, count.mission_type) == (0, M.MAV_MISSION_TYPE_RALLY)


def test_the_home_row_of_a_qgc_wpl_file_is_kept_but_not_flown_and_other_ground_level_items_are_refused() -> None:
    envelope = Envelope()
    home_row = MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                           round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7), 488.0)
    assert mission_step(home_row, HOME, envelope).kind == StepKind.HOME
    with pytest.raises(ValueError, match=r"mission item 1: altitude -?0\.0 m below GF_ALT_MIN 1 m"):
        mission_step(MissionItem(1, *list(home_row.__dict__.values())[1:]), HOME, envelope)
    amsl = MissionItem(1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_LOITER_TIME, 0, 1, 6.0, 0, 0, 0,
                       round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7), 500.0)
    step = mission_step(amsl, HOME, envelope)
    assert (step.kind, step.hold_s, step.target_ned_m[2]) == (StepKind.WAYPOINT, 6.0, pytest.approx(-12.0))
    here = MissionItem(2, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
    step = mission_step(here, HOME, envelope)
    assert step.kind == StepKind.LAND and math.isnan(step.target_ned_m[0])


def test_a_saved_mission_loads_back_equal_nan_included_and_a_broken_file_loads_none(tmp_path) -> None:
    mission = protocol()
    upload(mission, square())
    path = tmp_path / "mission_100.json"
    save_mission(path, mission.items)
    items, warnings = load_mission(path, mission.check)
    assert warnings == [] and len(items) == 4
    for a, b in zip(items, mission.items, strict=True):
        assert [v for v in a.__dict__.values()] == pytest.approx(list(b.__dict__.values()), nan_ok=True)
    path.write_text('{"items": [[0, 6, 16]]}')
    items, warnings = load_mission(path, mission.check)
    assert items == [] and "refused" in warnings[0]
    tight = protocol(Envelope(max_hor_dist_m=10.0))
    save_mission(path, mission.items)
    items, warnings = load_mission(path, tight.check)
    assert items == [] and "GF_MAX_HOR_DIST" in warnings[0]
