"""Flight modes: what a pilot may ask when, and the references each mode flies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcs.leader_paths import WaypointPath
from fcs.modes import Mode, ModeMachine, RefusedError, ReturnPlan, SmoothMove, return_altitude

GROUND = np.zeros(3)


def flying(t: float = 0.0) -> ModeMachine:
    m = ModeMachine()
    m.arm(plant_link_up=True)
    m.takeoff(t, GROUND, 10.0, 1.0)
    return m


def test_arming_with_the_plant_link_down_is_refused_and_the_vehicle_stays_disarmed() -> None:
    m = ModeMachine()
    with pytest.raises(RefusedError, match="plant link down"):
        m.arm(plant_link_up=False)
    assert m.mode == Mode.STANDBY and not m.armed


@pytest.mark.parametrize("altitude", [-5.0, 0.0, math.nan, math.inf, 1000.0])
def test_takeoff_to_a_bad_altitude_is_refused(altitude: float) -> None:
    m = ModeMachine()
    m.arm(True)
    with pytest.raises(RefusedError, match="takeoff refused"):
        m.takeoff(0.0, GROUND, altitude, 1.0)
    assert m.mode == Mode.ARMED


def test_takeoff_climbs_smoothly_to_the_altitude_then_holds() -> None:
    m = flying()
    p, v, a = m.reference(0.0)
    assert np.allclose(p, GROUND) and np.allclose(v, 0) and np.allclose(a, 0)
    duration = m.move.duration
    assert duration == pytest.approx(1.875 * 10.0 / 1.0)
    p, v, _ = m.reference(duration / 2)
    assert p[2] == pytest.approx(-5.0) and v[2] == pytest.approx(-1.0)  # peak climb = the takeoff speed
    assert m.update(duration + 0.01, np.array([0, 0, -10.0]), np.zeros(3)) is not None
    assert m.mode == Mode.HOLD


def test_formation_and_hold_need_a_flying_vehicle() -> None:
    m = ModeMachine()
    m.arm(True)
    with pytest.raises(RefusedError, match="take off first"):
        m.formation()
    with pytest.raises(RefusedError, match="take off first"):
        m.hold(0.0, GROUND)


def test_formation_is_refused_when_not_ready_with_the_reason() -> None:
    m = ModeMachine(formation_ready=lambda: (False, "no valid graph"))
    m.arm(True)
    m.takeoff(0.0, GROUND, 5.0, 1.0)
    with pytest.raises(RefusedError, match="no valid graph"):
        m.formation()
    assert m.mode == Mode.TAKEOFF


def test_disarm_in_the_air_is_refused_unless_forced() -> None:
    m = flying()
    with pytest.raises(RefusedError, match="airborne"):
        m.disarm(altitude_m=8.0)
    m.disarm(altitude_m=8.0, force=True)
    assert m.mode == Mode.STANDBY


def test_land_descends_and_disarms_one_second_after_touchdown() -> None:
    m = flying()
    m.land(20.0, np.array([1.0, 2.0, -10.0]), 0.7)
    assert m.mode == Mode.LAND
    assert m.update(40.0, np.array([1.0, 2.0, -0.01]), np.zeros(3)) is None
    assert m.update(40.5, np.array([1.0, 2.0, -0.01]), np.zeros(3)) is None
    assert m.update(41.0, np.array([1.0, 2.0, -0.01]), np.zeros(3)) == "landed: disarmed"
    assert m.mode == Mode.STANDBY


def test_repeated_commands_are_harmless() -> None:
    m = flying()
    move = m.move
    m.takeoff(0.5, GROUND, 10.0, 1.0)
    assert m.move is move
    m.arm(True)
    assert m.mode == Mode.TAKEOFF


def test_smooth_move_is_rest_to_rest() -> None:
    move = SmoothMove(np.zeros(3), np.array([3.0, 4.0, 0.0]), 1.0, 2.0)
    p0, v0, _ = move.sample(1.0)
    p1, v1, a1 = move.sample(1.0 + move.duration)
    assert np.allclose(p0, 0) and np.allclose(v0, 0)
    assert np.allclose(p1, [3, 4, 0]) and np.allclose(v1, 0) and np.allclose(a1, 0)
    speeds = [np.linalg.norm(move.sample(1.0 + f * move.duration)[1]) for f in np.linspace(0, 1, 101)]
    assert max(speeds) == pytest.approx(2.0, rel=1e-3)


# -- return to launch -----------------------------------------------------------------------------

HOME = np.array([0.0, 0.0, 0.0])


def plan(altitude_m: float = 5.0, home=HOME) -> ReturnPlan:
    return ReturnPlan(np.asarray(home, dtype=float), altitude_m, 1.0, 2.0, 0.7)


def returning(p_ned, altitude_m: float = 5.0, t: float = 100.0) -> ModeMachine:
    m = flying()
    m.hold(t - 1.0, np.asarray(p_ned, dtype=float))
    m.rtl(t, np.asarray(p_ned, dtype=float), plan(altitude_m))
    return m


@pytest.mark.parametrize(("altitude_m", "parameter_m", "ceiling_m", "expected_m"), [
    (2.0, 5.0, 120.0, 5.0),    # low: climbs to RTL_RETURN_ALT
    (9.0, 5.0, 120.0, 9.0),    # higher already: returns where it is
    (2.0, 50.0, 30.0, 30.0),   # the parameter above the ceiling: the ceiling
    (40.0, 5.0, 30.0, 30.0),   # above the ceiling (a breach): down to it
])
def test_the_return_altitude_is_the_higher_of_here_and_rtl_return_alt_within_the_ceiling(
        altitude_m, parameter_m, ceiling_m, expected_m) -> None:
    assert return_altitude(altitude_m, parameter_m, ceiling_m) == expected_m


def test_rtl_climbs_straight_up_to_the_return_altitude_first() -> None:
    m = returning([10.0, 0.0, -2.0])
    assert (m.mode, m.rtl_phase) == (Mode.RTL, "climb")
    assert m.move.duration == pytest.approx(1.875 * 3.0 / 1.0)  # 3 m at the 1 m/s climb speed
    p, v, _ = m.reference(100.0 + m.move.duration / 2)
    assert p == pytest.approx([10.0, 0.0, -3.5]) and v[2] == pytest.approx(-1.0)
    assert m.update(100.0 + m.move.duration - 0.01, np.array([10.0, 0.0, -4.9]), np.zeros(3)) is None


def test_rtl_then_flies_level_to_above_home_at_its_speed_then_descends_at_the_landing_rate() -> None:
    m = returning([10.0, 0.0, -2.0])
    t = 100.0 + m.move.duration
    assert m.update(t, np.array([10.0, 0.0, -5.0]), np.zeros(3)) == "return: at 5.0 m, 10.0 m to home"
    assert m.rtl_phase == "return"
    assert m.move.duration == pytest.approx(1.875 * 10.0 / 2.0)
    p, v, _ = m.reference(t + m.move.duration / 2)
    assert p == pytest.approx([5.0, 0.0, -5.0]) and v == pytest.approx([-2.0, 0.0, 0.0])
    t += m.move.duration
    assert m.update(t, np.array([0.0, 0.0, -5.0]), np.zeros(3)) == "return: above home, landing"
    assert m.rtl_phase == "descend" and m.mode == Mode.RTL
    assert m.move.end == pytest.approx([0.0, 0.0, 0.5])  # presses on into the ground, as LAND does
    _, v, _ = m.reference(t + m.move.duration / 2)
    assert v[2] == pytest.approx(0.7)


def test_rtl_disarms_one_second_after_touchdown_at_home() -> None:
    m = returning([0.0, 0.0, -5.0])
    m.update(200.0, np.array([0.0, 0.0, -5.0]), np.zeros(3))  # nothing to climb
    m.update(201.0, np.array([0.0, 0.0, -5.0]), np.zeros(3))  # nothing to fly
    assert m.rtl_phase == "descend"
    assert m.update(220.0, np.array([0.0, 0.0, -0.01]), np.zeros(3)) is None
    assert m.update(221.0, np.array([0.0, 0.0, -0.01]), np.zeros(3)) == "landed at home: disarmed"
    assert m.mode == Mode.STANDBY and not m.armed


def test_rtl_above_the_ceiling_first_comes_down_to_the_return_altitude() -> None:
    m = returning([0.0, 0.0, -40.0], altitude_m=30.0)
    assert m.move.end == pytest.approx([0.0, 0.0, -30.0])


def test_rtl_on_the_ground_or_without_a_home_is_refused_with_the_reason() -> None:
    m = ModeMachine()
    m.arm(True)
    with pytest.raises(RefusedError, match="not flying"):
        m.rtl(0.0, GROUND, plan())
    m = flying()
    with pytest.raises(RefusedError, match="no home position"):
        m.rtl(0.0, GROUND, plan(home=[math.nan] * 3))
    assert m.mode == Mode.TAKEOFF


def test_a_repeated_rtl_keeps_the_return_in_progress_and_hold_or_land_end_it() -> None:
    m = returning([10.0, 0.0, -2.0])
    move = m.move
    m.rtl(101.0, np.array([10.0, 0.0, -3.0]), plan())
    assert m.move is move
    m.hold(102.0, np.array([10.0, 0.0, -3.0]))
    assert m.mode == Mode.HOLD
    m.rtl(103.0, np.array([10.0, 0.0, -3.0]), plan())
    m.land(104.0, np.array([10.0, 0.0, -3.5]), 0.7)
    assert m.mode == Mode.LAND and m.move.end == pytest.approx([10.0, 0.0, 0.5])
def test_a_mission_flies_its_path_only_from_a_solo_flight_and_never_from_formation() -> None:
    machine = ModeMachine()
    path = WaypointPath([0.0, 0.0, -10.0], [[6.0, 0.0, -10.0]], 5.0, 2.0)
    with pytest.raises(RefusedError, match="not flying"):
        machine.mission(path)
    machine.arm(True)
    machine.takeoff(0.0, np.zeros(3), 10.0, 1.0)
    machine.formation()
    with pytest.raises(RefusedError, match="in FORMATION"):
        machine.mission(path)
    machine.hold(5.0, np.array([0.0, 0.0, -10.0]))
    machine.mission(path)
    assert machine.mode == Mode.MISSION and machine.solo
    p, v, _ = machine.reference(5.0 + path.durations[0] / 2)
    np.testing.assert_allclose(p, [3.0, 0.0, -10.0], atol=1e-9)
    assert v[0] == pytest.approx(2.0)  # the quintic's peak speed at the middle of the leg
