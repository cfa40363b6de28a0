"""The fence in the web view's frames (gcs_tools.web.fleet_view): the GF_* parameters heard, unknown
when none is, and where each vehicle is against them (fcs.envelope's own check)."""

from __future__ import annotations

import pytest

from gcs_tools.web.fleet_view import FENCE_PARAMS, LEADER_FENCE_PARAMS, build_frame, fence_status, fence_view

FENCE = {"GF_ALT_MIN": 1.0, "GF_ALT_MAX": 120.0, "GF_MAX_HOR_DIST": 30.0, "GF_MIN_SEP": 0.5, "GF_ACTION": 1.0}
LIMITS = {"alt_min_m": 1.0, "alt_max_m": 120.0, "max_hor_dist_m": 30.0, "min_sep_m": 0.5, "action": "HOLD"}


def follower(sysid: int, position, mode: str = "FORMATION", armed: bool = True, lost: bool = False) -> dict:
    return {"id": sysid, "kind": "follower", "mode": mode, "armed": armed, "position_ned_m": list(position),
            "link": {"heartbeat_age_s": 0.2, "lost": lost}}


def test_the_fence_parameters_are_the_follower_s_five_gf_and_the_leader_s_three() -> None:
    assert FENCE_PARAMS == ("GF_ALT_MIN", "GF_ALT_MAX", "GF_MAX_HOR_DIST", "GF_MIN_SEP", "GF_ACTION")
    assert LEADER_FENCE_PARAMS == ("GF_ALT_MIN", "GF_ALT_MAX", "GF_MAX_HOR_DIST")


def test_the_fence_is_the_gf_parameters_heard_and_unknown_when_none_is() -> None:
    assert fence_view({**FENCE, "TKO_SPEED": 0.5}) == LIMITS
    assert fence_view(None) is None
    assert fence_view({"TKO_SPEED": 0.5}) is None  # other parameters say nothing of the fence
    assert fence_view({"GF_MAX_HOR_DIST": 40.0}) == {"alt_min_m": None, "alt_max_m": None, "max_hor_dist_m": 40.0,
                                                     "min_sep_m": None, "action": None}
    assert fence_view({"GF_MAX_HOR_DIST": float("nan"), "GF_ACTION": 7.0}) is None  # not a value: not heard


@pytest.mark.parametrize(("position", "mode", "armed", "status", "reason"), [
    ((10.0, 10.0, -5.0), "FORMATION", True, "inside", None),
    ((24.0, 18.0, -5.0), "FORMATION", True, "near",  # 30.0 m: on the fence is inside, as the vehicle says
     "30.0 m from home, within 2 m of GF_MAX_HOR_DIST 30 m"),
    ((24.0, 18.5, -5.0), "FORMATION", True, "breach", "30.3 m from home beyond GF_MAX_HOR_DIST 30 m"),
    ((28.5, 0.0, -5.0), "HOLD", True, "near", "28.5 m from home, within 2 m of GF_MAX_HOR_DIST 30 m"),
    ((0.0, 0.0, -121.0), "HOLD", True, "breach", "altitude 121.0 m above GF_ALT_MAX 120 m"),
    ((0.0, 0.0, -119.0), "HOLD", True, "near", "altitude 119.0 m, within 2 m of GF_ALT_MAX 120 m"),
    ((0.0, 0.0, -0.5), "HOLD", True, "breach", "altitude 0.5 m below GF_ALT_MIN 1 m"),
    ((0.0, 0.0, -2.5), "FORMATION", True, "near", "altitude 2.5 m, within 2 m of GF_ALT_MIN 1 m"),
    ((0.0, 0.0, -0.5), "TAKEOFF", True, "inside", None),  # the floor is not applied in take-off and landing
    ((0.0, 0.0, -0.5), "LAND", True, "inside", None),
    ((0.0, 0.0, 0.0), "HOLD", False, "inside", None),  # on the ground, disarmed
])
def test_a_position_against_the_fence_is_inside_near_or_a_breach_named_as_the_vehicle_names_it(
        position, mode, armed, status, reason) -> None:
    assert fence_status(LIMITS, position, mode, armed) == (status, reason)


def test_only_the_limits_heard_are_checked_and_without_fence_or_position_the_status_is_unknown() -> None:
    only_ceiling = fence_view({"GF_ALT_MAX": 50.0})
    assert fence_status(only_ceiling, (5000.0, 0.0, -0.1), "HOLD", True) == ("inside", None)
    assert fence_status(only_ceiling, (0.0, 0.0, -51.0), "HOLD", True)[0] == "breach"
    assert fence_status(None, (0.0, 0.0, -5.0), "HOLD", True) == ("unknown", None)
    assert fence_status(LIMITS, None, "HOLD", True) == ("unknown", None)


def test_a_frame_gives_each_vehicle_its_own_fence_and_marks_the_one_outside_it() -> None:
    rows = [follower(1, (0.0, -2.0, -5.0)), follower(2, (35.0, 0.0, -5.0)), follower(3, (0.0, 2.0, -5.0)),
            {"id": 100, "kind": "leader", "mode": "LEADER", "armed": False, "position_ned_m": [0.0, 0.0, -5.0],
             "link": {"heartbeat_age_s": 0.2, "lost": False}}]
    params = {1: FENCE, 2: FENCE, 3: {**FENCE, "GF_MAX_HOR_DIST": 50.0},
              100: {"GF_ALT_MIN": 1.0, "GF_ALT_MAX": 120.0, "GF_MAX_HOR_DIST": 1000.0}}
    frame = build_frame(rows, 1.0, "x", params=params)
    vehicles = {v["id"]: v for v in frame["vehicles"]}
    assert [vehicles[i]["fence"]["max_hor_dist_m"] for i in (1, 2, 3)] == [30.0, 30.0, 50.0]
    assert [vehicles[i]["fence_status"] for i in (1, 2, 3)] == ["inside", "breach", "inside"]
    assert vehicles[2]["fence_reason"] == "35.0 m from home beyond GF_MAX_HOR_DIST 30 m"
    assert frame["leader"]["fence"] == {"alt_min_m": 1.0, "alt_max_m": 120.0, "max_hor_dist_m": 1000.0,
                                        "min_sep_m": None, "action": None}
    assert frame["leader"]["fence_status"] == "inside"
    unknown = build_frame(rows, 1.0, "x")
    assert {v["fence_status"] for v in unknown["vehicles"]} == {"unknown"}
    assert all(v["fence"] is None for v in unknown["vehicles"]) and unknown["leader"]["fence"] is None


def test_two_vehicles_closer_than_gf_min_sep_are_both_marked_and_a_lost_one_makes_no_other_too_close() -> None:
    rows = [follower(1, (0.0, 0.0, -5.0)), follower(2, (0.3, 0.0, -5.0)), follower(3, (10.0, 0.2, -5.0)),
            follower(4, (10.0, 0.0, -5.0), lost=True)]
    frame = build_frame(rows, 1.0, "x", params={i: FENCE for i in (1, 2, 3, 4)})
    status = [v["fence_status"] for v in frame["vehicles"]]
    assert status == ["breach", "breach", "inside", "breach"]  # 4's last position is checked against 3's
    assert frame["vehicles"][0]["fence_reason"] == "0.30 m from another vehicle, below GF_MIN_SEP 0.5 m"
