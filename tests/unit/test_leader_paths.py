"""The virtual leader's commanded paths (fcs.leader_paths): circle, figure eight, waypoints, missions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.leader_paths import MissionPath, RampedCircle, RampedFigureEight, WaypointPath, mission_legs
from fcs.mission_items import MissionStep, StepKind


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


def test_mission_legs_climb_hold_speed_up_land_at_the_floor_and_return_to_the_start() -> None:
    nan = math.nan
    steps = [MissionStep(0, StepKind.TAKEOFF, (nan, nan, -12.0)),
             MissionStep(1, StepKind.WAYPOINT, (10.0, 0.0, -12.0), hold_s=3.0),
             MissionStep(2, StepKind.SPEED, speed_mps=2.0),
             MissionStep(3, StepKind.LAND, (10.0, 5.0, 0.0)),
             MissionStep(4, StepKind.RTL)]
    legs = mission_legs(steps, [0.0, 0.0, -10.0], 1.0, 1.5)
    assert [(g.seq, g.arrival) for g in legs] == [(0, True), (1, True), (1, False), (3, False), (3, True),
                                                  (4, False), (4, True)]
    ends = [g.end_ned_m for g in legs]
    assert ends == [(0, 0, -12), (10, 0, -12), (10, 0, -12), (10, 5, -12), (10, 5, -1.5), (0, 0, -1.5),
                    (0, 0, -10)]
    durations = [g.duration_s for g in legs]
    assert durations == pytest.approx([1.875 * 2 / 1.0, 1.875 * 10 / 1.0, 3.0, 1.875 * 5 / 2.0,
                                       1.875 * 10.5 / 2.0, 1.875 * math.hypot(10, 5) / 2.0, 1.875 * 8.5 / 2.0])
    path = MissionPath([0.0, 0.0, -10.0], legs, 100.0)
    assert min(-path.sample(t)[2] for t in np.arange(100.0, path.end_s, 0.05)) >= 1.5 - 1e-9
    at_hold = 100.0 + durations[0] + durations[1] + 1.0
    np.testing.assert_allclose(path.sample(at_hold), [10, 0, -12, 0, 0, 0, 0, 0, 0], atol=1e-12)
    assert path.reached_items(at_hold) == [0, 1]
    assert path.reached_items(path.end_s) == [0, 1, 3, 4]
    np.testing.assert_allclose(path.sample(path.end_s + 5.0)[0:3], [0.0, 0.0, -10.0])
