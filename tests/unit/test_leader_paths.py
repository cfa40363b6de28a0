"""The virtual leader's commanded paths (fcs.leader_paths) and its mission upload (fcs.mission)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.leader_paths import RampedCircle, RampedFigureEight, WaypointPath
from fcs.mission import MissionReceiver
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink


@pytest.mark.parametrize("path", [
    RampedCircle([1.0, 2.0, -10.0], 1.0, 5.0, -2.0, 3.0),
    RampedFigureEight([1.0, 2.0, -10.0], 1.0, 6.0, 4.0, 2.0, 3.0),
])
def test_leader_paths_start_at_rest_where_the_leader_is_and_their_derivatives_agree(path) -> None:
    t = np.arange(0.0, 15.0, 1e-3)
    s = np.array([path.sample(k) for k in t])
    np.testing.assert_allclose(s[0, 0:3], [1.0, 2.0, -10.0], atol=1e-12)
    np.testing.assert_allclose(s[1000, 3:9], 0.0, atol=1e-12)  # at t0: no velocity, no acceleration
    np.testing.assert_allclose(np.gradient(s[:, 0:3], t, axis=0)[5:-5], s[5:-5, 3:6], atol=1e-5)
    np.testing.assert_allclose(np.gradient(s[:, 3:6], t, axis=0)[5:-5], s[5:-5, 6:9], atol=1e-5)
    assert np.linalg.norm(s[-1, 3:6]) > 0.5


def test_a_waypoint_path_visits_every_point_at_rest_with_consistent_derivatives() -> None:
    path = WaypointPath([0.0, 0.0, -10.0], [[4.0, 0.0, -10.0], [4.0, 3.0, -12.0]], 2.0, 2.0)
    assert path.end_s == pytest.approx(2.0 + 1.875 * (4.0 + math.hypot(3.0, 2.0)) / 2.0)
    t = np.arange(0.0, path.end_s + 1.0, 1e-3)
    s = np.array([path.sample(k) for k in t])
    np.testing.assert_allclose(np.gradient(s[:, 0:3], t, axis=0)[5:-5], s[5:-5, 3:6], atol=1e-4)
    assert np.max(np.linalg.norm(s[:, 3:6], axis=1)) == pytest.approx(2.0, rel=1e-3)
    first = 2.0 + 1.875 * 4.0 / 2.0
    np.testing.assert_allclose(path.sample(first), [4.0, 0, -10, 0, 0, 0, 0, 0, 0], atol=1e-12)
    assert [path.reached(x) for x in (first - 1e-3, first, path.end_s)] == [0, 1, 2]


def test_a_mission_upload_is_asked_item_by_item_and_acknowledged_and_bad_items_end_it() -> None:
    me = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def wire(msg):  # what the leader receives: parsed from bytes, with our ids
        return mavlink.MAVLink(None).parse_buffer(msg.pack(me))[0]

    def item(seq: int, frame=M.MAV_FRAME_LOCAL_NED, command=M.MAV_CMD_NAV_WAYPOINT, z=-10.0):
        return wire(M.MAVLink_mission_item_int_message(100, 1, seq, frame, command, 0, 1, 0, 0, 0, 0,
                                                        int(seq * 2e4), 15_000, z))

    mission = MissionReceiver()
    (ask,), _ = mission.on_count(wire(M.MAVLink_mission_count_message(100, 1, 2)))
    assert (ask.get_type(), ask.seq, ask.target_system) == ("MISSION_REQUEST_INT", 0, 255)
    (ask,), _ = mission.on_item(item(0))
    assert ask.seq == 1
    (again,), _ = mission.on_item(item(0))  # a retry of item 0: ask for 1 again
    assert again.seq == 1
    (ack,), reason = mission.on_item(item(1))
    assert (ack.get_type(), ack.type, reason) == ("MISSION_ACK", M.MAV_MISSION_ACCEPTED, "")
    np.testing.assert_allclose(mission.waypoints_ned_m, [[0.0, 1.5, -10.0], [2.0, 1.5, -10.0]])
    for bad, error in ((item(0, frame=M.MAV_FRAME_GLOBAL), M.MAV_MISSION_UNSUPPORTED_FRAME),
                       (item(0, command=M.MAV_CMD_NAV_LAND), M.MAV_MISSION_UNSUPPORTED),
                       (item(0, z=math.nan), M.MAV_MISSION_INVALID), (item(1), M.MAV_MISSION_INVALID_SEQUENCE)):
        mission.on_count(wire(M.MAVLink_mission_count_message(100, 1, 1)))
        (ack,), reason = mission.on_item(bad)
        assert ack.type == error and reason.startswith("mission refused")
    (ack,), reason = mission.on_count(wire(M.MAVLink_mission_count_message(100, 1, 101)))
    assert ack.type == M.MAV_MISSION_NO_SPACE
    assert mission.waypoints_ned_m is not None  # a failed upload keeps the last complete mission
