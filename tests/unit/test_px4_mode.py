"""heliform's modes in PX4's encoding: what a HEARTBEAT says, and what a mode request asks for."""

from __future__ import annotations

import math

import pytest

from heliform import px4_mode
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from heliform.px4_mode import Refusal

M = mavlink
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
FLYING = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED


@pytest.mark.parametrize(("mode", "custom_mode", "armed", "base_mode"), [
    (Mode.STANDBY, 0x01040000, False, CUSTOM),
    (Mode.ARMED, 0x01040000, True, CUSTOM | ARMED),
    (Mode.TAKEOFF, 0x02040000, True, CUSTOM | ARMED | FLYING),
    (Mode.HOLD, 0x03040000, True, CUSTOM | ARMED | FLYING),
    (Mode.MISSION, 0x04040000, True, CUSTOM | ARMED | FLYING),
    (Mode.RTL, 0x05040000, True, CUSTOM | ARMED | FLYING),
    (Mode.LAND, 0x06040000, True, CUSTOM | ARMED | FLYING),
    (Mode.FORMATION, 0x00060000, True, CUSTOM | ARMED | FLYING),
])
def test_every_mode_has_the_px4_custom_mode_of_docs_interop_and_decodes_back(mode, custom_mode, armed,
                                                                              base_mode) -> None:
    assert px4_mode.custom_mode(mode) == custom_mode
    assert px4_mode.base_mode(mode, armed) == base_mode
    assert px4_mode.mode_of_heartbeat(custom_mode, base_mode) == mode


@pytest.mark.parametrize(("custom_mode", "base_mode"), [(4, CUSTOM), (0, CUSTOM), (0x07040000, CUSTOM | ARMED),
                                                        (0x00050000, CUSTOM | ARMED)])
def test_a_custom_mode_no_heliform_mode_has_decodes_to_none(custom_mode, base_mode) -> None:
    assert px4_mode.mode_of_heartbeat(custom_mode, base_mode) is None


@pytest.mark.parametrize(("main", "sub", "mode"), [
    (4, 2, Mode.TAKEOFF), (4, 3, Mode.HOLD), (4, 4, Mode.MISSION), (4, 5, Mode.RTL), (4, 6, Mode.LAND),
    (6, 0, Mode.FORMATION), (4.0, 3.0, Mode.HOLD),
])
def test_a_px4_request_for_a_mode_heliform_flies_decodes_to_it(main, sub, mode) -> None:
    assert px4_mode.decode_set_mode(CUSTOM | ARMED, main, sub) == mode


@pytest.mark.parametrize(("main", "sub", "result", "words"), [
    (1, 0, M.MAV_RESULT_UNSUPPORTED, "MANUAL"),
    (2, 0, M.MAV_RESULT_UNSUPPORTED, "ALTCTL"),
    (3, 0, M.MAV_RESULT_UNSUPPORTED, "POSCTL"),
    (5, 0, M.MAV_RESULT_UNSUPPORTED, "ACRO"),
    (7, 0, M.MAV_RESULT_UNSUPPORTED, "STABILIZED"),
    (8, 0, M.MAV_RESULT_UNSUPPORTED, "RATTITUDE"),
    (4, 7, M.MAV_RESULT_UNSUPPORTED, "RTGS"),
    (4, 8, M.MAV_RESULT_UNSUPPORTED, "FOLLOW_TARGET"),
    (4, 9, M.MAV_RESULT_UNSUPPORTED, "PRECLAND"),
    (4, 0, M.MAV_RESULT_UNSUPPORTED, "no sub mode 0"),
    (4, 42, M.MAV_RESULT_UNSUPPORTED, "no sub mode 42"),
    (6, 1, M.MAV_RESULT_UNSUPPORTED, "OFFBOARD: no sub mode 1"),
    (0, 0, M.MAV_RESULT_UNSUPPORTED, "no PX4 main mode 0"),
    (11, 0, M.MAV_RESULT_UNSUPPORTED, "no PX4 main mode 11"),
    (4, 1, M.MAV_RESULT_DENIED, "READY"),
    (4.5, 3, M.MAV_RESULT_DENIED, "whole numbers"),
    (math.nan, 3, M.MAV_RESULT_DENIED, "whole numbers"),
])
def test_a_px4_request_heliform_does_not_fly_is_refused_with_the_mode_named(main, sub, result, words) -> None:
    refusal = px4_mode.decode_set_mode(CUSTOM, main, sub)
    assert isinstance(refusal, Refusal) and refusal.result == result
    assert words in refusal.reason


@pytest.mark.parametrize("flags", [0, M.MAV_MODE_FLAG_SAFETY_ARMED, math.nan])
def test_a_set_mode_without_custom_mode_enabled_is_refused(flags) -> None:
    refusal = px4_mode.decode_set_mode(flags, 4, 3)
    assert isinstance(refusal, Refusal) and refusal.result == M.MAV_RESULT_UNSUPPORTED
    assert "CUSTOM_MODE_ENABLED" in refusal.reason


@pytest.mark.parametrize(("standard", "expected"), [
    (1, Mode.HOLD), (5, Mode.RTL), (6, Mode.MISSION), (7, Mode.LAND), (8, Mode.TAKEOFF),
    (0, M.MAV_RESULT_UNSUPPORTED), (2, M.MAV_RESULT_UNSUPPORTED), (3, M.MAV_RESULT_UNSUPPORTED),
    (4, M.MAV_RESULT_UNSUPPORTED), (99, M.MAV_RESULT_UNSUPPORTED), (math.nan, M.MAV_RESULT_UNSUPPORTED),
])
def test_a_standard_mode_request_decodes_to_its_mode_or_is_unsupported(standard, expected) -> None:
    got = px4_mode.decode_standard_mode(standard)
    if isinstance(expected, Mode):
        assert got == expected
        assert px4_mode.standard_mode(expected) == standard
    else:
        assert isinstance(got, Refusal) and got.result == expected and "not a mode this vehicle flies" in got.reason


@pytest.mark.parametrize("mode", [Mode.STANDBY, Mode.ARMED, Mode.FORMATION])
def test_ready_and_formation_are_non_standard(mode) -> None:
    assert px4_mode.standard_mode(mode) == M.MAV_STANDARD_MODE_NON_STANDARD


def test_main_and_sub_come_from_bytes_2_and_3_of_custom_mode() -> None:
    assert px4_mode.main_sub(4 << 16 | 3 << 24) == (4, 3)
    assert px4_mode.main_sub(0xFFFF | 6 << 16) == (6, 0)


def test_available_modes_list_every_follower_mode_once_with_formation_and_ready_by_name() -> None:
    rows = px4_mode.available_modes()
    assert [(r.mode, r.standard_mode, r.custom_mode, r.name) for r in rows] == [
        (Mode.HOLD, M.MAV_STANDARD_MODE_POSITION_HOLD, 0x03040000, ""),
        (Mode.TAKEOFF, M.MAV_STANDARD_MODE_TAKEOFF, 0x02040000, ""),
        (Mode.LAND, M.MAV_STANDARD_MODE_LAND, 0x06040000, ""),
        (Mode.RTL, M.MAV_STANDARD_MODE_SAFE_RECOVERY, 0x05040000, ""),
        (Mode.MISSION, M.MAV_STANDARD_MODE_MISSION, 0x04040000, ""),
        (Mode.FORMATION, M.MAV_STANDARD_MODE_NON_STANDARD, 0x00060000, "FORMATION"),
        (Mode.STANDBY, M.MAV_STANDARD_MODE_NON_STANDARD, 0x01040000, "READY"),
    ]
    assert [r.properties for r in rows] == [0] * 6 + [M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE]
