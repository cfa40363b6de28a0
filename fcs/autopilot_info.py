"""A node's identity as MAVLink states it: AUTOPILOT_VERSION (148), its capability bits, versions and uids.

Pure: the message is formed from the package version, the fleet's name and the system id; nothing
here reads a clock or a socket. :class:`fcs.node.MavlinkNode` sends it on ``MAV_CMD_REQUEST_MESSAGE``
(param1 148) and on ``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES`` (520).

Versions. ``flight_sw_version`` is the PX4 release whose interface heliform speaks (mode encoding,
messages and commands as PX4 1.15 sends and takes them: docs/interop.md), :data:`PX4_INTERFACE`,
encoded as PX4 does (``major << 24 | minor << 16 | patch << 8 | type``). heliform's own version
(the package's, :data:`heliform.__version__`) would read as PX4 0.1.0, which QGroundControl's PX4
plugin warns about (it wants 1.4.1 or later); so it goes where PX4 puts a vendor's version: the
first three bytes of ``flight_custom_version`` (patch, minor, major, as MAVSDK's Info reads them:
``flight_sw_vendor_major/minor/patch``). The version type byte (dev, alpha, beta, rc, official)
is the package version's.

uids. ``uid`` (64 bit) and ``uid2`` (18 bytes) are the first bytes of SHA-256 over
``heliform/<fleet name>/<system id>``: the same on every start of that vehicle, different for every
vehicle of a fleet and for the same id in another fleet; never 0.
"""

from __future__ import annotations

import hashlib
import re

from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["CAPABILITIES", "PX4_INTERFACE", "autopilot_version", "flight_sw_version", "parse_version", "vehicle_uids"]

MSG = mavlink

#: The PX4 release whose MAVLink interface heliform implements (what flight_sw_version says).
PX4_INTERFACE = (1, 15, 0)

#: MAV_PROTOCOL_CAPABILITY bits every heliform node (followers and the leader) has: mission items with
#: integer coordinates, COMMAND_INT, MAVLink 2, float parameters (PARAM_VALUE carries the value as a
#: float, no byte-wise encoding), local and global position setpoints.
CAPABILITIES = (MSG.MAV_PROTOCOL_CAPABILITY_MISSION_INT | MSG.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MSG.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MSG.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | MSG.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MSG.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)

#: PEP 440 pre-release and development tags -> FIRMWARE_VERSION_TYPE.
_VERSION_TYPES = {"dev": MSG.FIRMWARE_VERSION_TYPE_DEV, "a": MSG.FIRMWARE_VERSION_TYPE_ALPHA,
                  "b": MSG.FIRMWARE_VERSION_TYPE_BETA, "rc": MSG.FIRMWARE_VERSION_TYPE_RC}
_VERSION = re.compile(r"(\d+)\.(\d+)(?:\.(\d+))?(?:[.-]?(a|b|rc|dev)\d*)?")


def parse_version(text: str) -> tuple[int, int, int, int]:
    """(major, minor, patch, FIRMWARE_VERSION_TYPE) of a package version such as ``0.1.0``, ``1.2rc1``
    or ``0.2.0.dev3`` (a local part after ``+`` is ignored).

    Raises
    ------
    ValueError
        ``text`` does not start with ``major.minor``, or a part exceeds 255.
    """
    match = _VERSION.match(text.split("+", 1)[0])
    if match is None:
        raise ValueError(f"version {text!r}: not major.minor[.patch][tag]")
    parts = [int(match.group(i) or 0) for i in (1, 2, 3)]
    if max(parts) > 255:
        raise ValueError(f"version {text!r}: a part exceeds 255 (one byte each)")
    tag = match.group(4)
    return parts[0], parts[1], parts[2], _VERSION_TYPES[tag] if tag else MSG.FIRMWARE_VERSION_TYPE_OFFICIAL


def flight_sw_version(major: int, minor: int, patch: int, version_type: int) -> int:
    """PX4's encoding of a version in one uint32: ``major << 24 | minor << 16 | patch << 8 | type``."""
    return (major << 24) | (minor << 16) | (patch << 8) | version_type


def vehicle_uids(fleet_name: str, system_id: int) -> tuple[int, list[int]]:
    """(uid, uid2) of vehicle ``system_id`` of fleet ``fleet_name``: 8 and 18 bytes of SHA-256."""
    digest = hashlib.sha256(f"heliform/{fleet_name}/{system_id}".encode()).digest()
    uid = int.from_bytes(digest[0:8], "little") or 1  # 0 would mean "no uid"
    return uid, list(digest[8:26])


def autopilot_version(fleet_name: str, system_id: int, package_version: str):
    """AUTOPILOT_VERSION of vehicle ``system_id`` (module docstring: what each field says)."""
    major, minor, patch, version_type = parse_version(package_version)
    uid, uid2 = vehicle_uids(fleet_name, system_id)
    vendor = [patch, minor, major, 0, 0, 0, 0, 0]  # flight_custom_version: the vendor's version, low byte first
    return MSG.MAVLink_autopilot_version_message(
        CAPABILITIES, flight_sw_version(*PX4_INTERFACE, version_type), 0, 0, 0, vendor, [0] * 8, [0] * 8,
        0, 0, uid, uid2)
