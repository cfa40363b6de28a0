"""AUTOPILOT_VERSION (fcs.autopilot_info): the capability bits, the version encodings and the uids, as numbers."""

from __future__ import annotations

import pytest

from fcs.autopilot_info import CAPABILITIES, PX4_INTERFACE, autopilot_version, flight_sw_version, parse_version
from heliform import __version__
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink


@pytest.mark.parametrize(("text", "expected"), [
    ("0.1.0", (0, 1, 0, M.FIRMWARE_VERSION_TYPE_OFFICIAL)),
    ("1.2", (1, 2, 0, M.FIRMWARE_VERSION_TYPE_OFFICIAL)),
    ("2.3.4rc1", (2, 3, 4, M.FIRMWARE_VERSION_TYPE_RC)),
    ("0.2.0.dev3", (0, 2, 0, M.FIRMWARE_VERSION_TYPE_DEV)),
    ("1.0.0b2", (1, 0, 0, M.FIRMWARE_VERSION_TYPE_BETA)),
    ("1.0.0a1+local.7", (1, 0, 0, M.FIRMWARE_VERSION_TYPE_ALPHA)),
])
def test_a_package_version_parses_into_major_minor_patch_and_its_release_type(text, expected) -> None:
    assert parse_version(text) == expected


@pytest.mark.parametrize("text", ["one", "1", "256.0.0"])
def test_a_version_that_does_not_fit_px4s_bytes_is_refused(text) -> None:
    with pytest.raises(ValueError):
        parse_version(text)


def test_flight_sw_version_is_px4s_byte_encoding() -> None:
    assert flight_sw_version(1, 15, 0, 255) == 0x010F00FF
    assert flight_sw_version(1, 4, 1, 0) == 0x01040100


def test_the_version_says_the_px4_interface_and_carries_the_package_version_as_the_vendors() -> None:
    msg = autopilot_version("demo", 1, "0.1.0")
    v = msg.flight_sw_version
    assert (v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF) == (*PX4_INTERFACE, M.FIRMWARE_VERSION_TYPE_OFFICIAL)
    assert v >> 8 >= flight_sw_version(1, 4, 1, 0) >> 8  # QGroundControl's PX4 plugin warns below 1.4.1
    assert list(msg.flight_custom_version[0:3]) == [0, 1, 0]  # patch, minor, major (MAVSDK's vendor version)
    major, minor, patch, _ = parse_version(__version__)
    assert list(autopilot_version("demo", 1, __version__).flight_custom_version[0:3]) == [patch, minor, major]


def test_the_capabilities_are_the_features_heliform_has_and_no_others() -> None:
    have = [M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT]
    assert CAPABILITIES == sum(have) == 8590
    assert autopilot_version("demo", 1, "0.1.0").capabilities == CAPABILITIES
    lacking = [M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
               M.MAV_PROTOCOL_CAPABILITY_FTP, M.MAV_PROTOCOL_CAPABILITY_TERRAIN,
               M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION, M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE]
    assert all(not CAPABILITIES & bit for bit in lacking)


def test_uids_are_stable_per_vehicle_unique_in_a_fleet_and_differ_between_fleets() -> None:
    ids = [*range(1, 65), 100]
    first = {(s, f): autopilot_version(f, s, "0.1.0") for s in ids for f in ("demo", "other")}
    again = {(s, f): autopilot_version(f, s, "0.1.0") for s in ids for f in ("demo", "other")}
    assert all(first[k].uid == again[k].uid and list(first[k].uid2) == list(again[k].uid2) for k in first)
    assert len({m.uid for m in first.values()}) == len(first) == 130
    assert len({bytes(m.uid2) for m in first.values()}) == 130
    assert all(m.uid != 0 and len(m.uid2) == 18 and any(m.uid2) for m in first.values())


def test_the_message_packs_into_a_mavlink_2_frame() -> None:
    frame = autopilot_version("demo", 3, "0.1.0").pack(M.MAVLink(None, 3, 1))
    decoded = M.MAVLink(None).decode(bytearray(frame))
    assert decoded.get_type() == "AUTOPILOT_VERSION" and decoded.get_srcSystem() == 3
    assert decoded.uid == autopilot_version("demo", 3, "0.1.0").uid
