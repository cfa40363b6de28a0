"""heliform's flight modes on the wire, in PX4's encoding: what MAVSDK, QGroundControl and MAVProxy decode.

A HEARTBEAT with ``autopilot = MAV_AUTOPILOT_PX4`` carries the mode as PX4's ``px4_custom_mode``:
``custom_mode = main << 16 | sub << 24`` (docs/interop.md section 2). heliform's own modes
(:class:`heliform.protocol.Mode`, the state machine's numbering, which ``HELIFORM_FORMATION_STATUS.mode``
keeps) map onto it as

============  ===================  ==========  =====================
Mode          PX4 main / sub       custom_mode MAV_STANDARD_MODE
============  ===================  ==========  =====================
STANDBY       4 AUTO / 1 READY     0x01040000  NON_STANDARD
ARMED         4 AUTO / 1 READY     0x01040000  NON_STANDARD
TAKEOFF       4 AUTO / 2 TAKEOFF   0x02040000  TAKEOFF
HOLD          4 AUTO / 3 LOITER    0x03040000  POSITION_HOLD
MISSION       4 AUTO / 4 MISSION   0x04040000  MISSION
RTL           4 AUTO / 5 RTL       0x05040000  SAFE_RECOVERY
LAND          4 AUTO / 6 LAND      0x06040000  LAND
FORMATION     6 OFFBOARD / 0       0x00060000  NON_STANDARD
============  ===================  ==========  =====================

STANDBY and ARMED share READY; the HEARTBEAT's SAFETY_ARMED bit tells them apart (:func:`mode_of_heartbeat`).
Requests (``MAV_CMD_DO_SET_MODE``, ``SET_MODE``, ``MAV_CMD_DO_SET_STANDARD_MODE``) decode to a :class:`Mode`
or to a :class:`Refusal`: UNSUPPORTED for a mode heliform does not fly (MANUAL, ACRO, POSCTL, ...), DENIED for
one it has but that is not entered by request (READY). Pure: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode

__all__ = ["AVAILABLE", "ENCODING", "STANDARD_MODES", "AvailableMode", "Px4Main", "Px4Sub", "Refusal",
           "available_modes", "base_mode", "custom_mode", "decode_request", "decode_set_mode",
           "decode_standard_mode", "main_sub", "mode_of_heartbeat", "standard_mode"]

M = mavlink


class Px4Main(IntEnum):
    """PX4's main modes (``PX4_CUSTOM_MAIN_MODE_*``, px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8
    SIMPLE = 9
    TERMINATION = 10


class Px4Sub(IntEnum):
    """PX4's sub modes of AUTO (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


#: heliform mode -> PX4 (main, sub).
ENCODING: dict[Mode, tuple[int, int]] = {
    Mode.STANDBY: (Px4Main.AUTO, Px4Sub.READY),
    Mode.ARMED: (Px4Main.AUTO, Px4Sub.READY),
    Mode.TAKEOFF: (Px4Main.AUTO, Px4Sub.TAKEOFF),
    Mode.HOLD: (Px4Main.AUTO, Px4Sub.LOITER),
    Mode.MISSION: (Px4Main.AUTO, Px4Sub.MISSION),
    Mode.RTL: (Px4Main.AUTO, Px4Sub.RTL),
    Mode.LAND: (Px4Main.AUTO, Px4Sub.LAND),
    Mode.FORMATION: (Px4Main.OFFBOARD, 0),
}

#: MAV_STANDARD_MODE -> heliform mode (MAV_CMD_DO_SET_STANDARD_MODE, CURRENT_MODE).
STANDARD_MODES: dict[int, Mode] = {
    M.MAV_STANDARD_MODE_POSITION_HOLD: Mode.HOLD,
    M.MAV_STANDARD_MODE_SAFE_RECOVERY: Mode.RTL,
    M.MAV_STANDARD_MODE_MISSION: Mode.MISSION,
    M.MAV_STANDARD_MODE_LAND: Mode.LAND,
    M.MAV_STANDARD_MODE_TAKEOFF: Mode.TAKEOFF,
}

#: Main modes heliform has a mode for; every other main mode (MANUAL, ACRO, POSCTL...) is UNSUPPORTED.
_FLOWN_MAINS = {Px4Main.AUTO, Px4Main.OFFBOARD}


@dataclass(frozen=True)
class Refusal:
    """A mode request refused: ``result`` a MAV_RESULT (DENIED or UNSUPPORTED), ``reason`` in words."""

    result: int
    reason: str


def main_sub(custom: int) -> tuple[int, int]:
    """(main, sub) of a 32-bit PX4 ``custom_mode`` (main in bits 16-23, sub in bits 24-31)."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


def custom_mode(mode: Mode) -> int:
    """The HEARTBEAT ``custom_mode`` of ``mode``: ``main << 16 | sub << 24``."""
    main, sub = ENCODING[mode]
    return int(main) << 16 | int(sub) << 24


def base_mode(mode: Mode, armed: bool) -> int:
    """The HEARTBEAT ``base_mode``: CUSTOM_MODE_ENABLED, SAFETY_ARMED when armed, and in the AUTO and
    OFFBOARD modes that fly (every one but READY) AUTO, GUIDED and STABILIZE enabled, as PX4 sets them."""
    flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if mode not in (Mode.STANDBY, Mode.ARMED):
        flags |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    return flags


def standard_mode(mode: Mode) -> int:
    """The MAV_STANDARD_MODE of ``mode`` (NON_STANDARD for READY and FORMATION)."""
    for standard, ours in STANDARD_MODES.items():
        if ours == mode:
            return standard
    return M.MAV_STANDARD_MODE_NON_STANDARD


def mode_of_heartbeat(custom: int, base: int) -> Mode | None:
    """The heliform mode a HEARTBEAT reports (READY: ARMED or STANDBY by its SAFETY_ARMED bit); None: no
    heliform mode has that encoding."""
    pair = main_sub(custom)
    if pair == ENCODING[Mode.STANDBY]:
        return Mode.ARMED if base & M.MAV_MODE_FLAG_SAFETY_ARMED else Mode.STANDBY
    for mode, encoded in ENCODING.items():
        if encoded == pair:
            return mode
    return None


def decode_request(main: float, sub: float) -> Mode | Refusal:
    """A PX4 (main, sub) request (MAV_CMD_DO_SET_MODE param2/param3, or SET_MODE's custom_mode) as the
    heliform mode it asks for, or why not: UNSUPPORTED for a mode heliform does not fly or that does not
    exist, DENIED for READY (entered by landing or disarming, not by request)."""
    if not (float(main).is_integer() and float(sub).is_integer()):
        return Refusal(M.MAV_RESULT_DENIED, f"set mode: main {main} / sub {sub} are not whole numbers")
    main, sub = int(main), int(sub)
    if main not in Px4Main._value2member_map_:
        return Refusal(M.MAV_RESULT_UNSUPPORTED, f"set mode: no PX4 main mode {main}")
    name = Px4Main(main).name
    if main not in _FLOWN_MAINS:
        return Refusal(M.MAV_RESULT_UNSUPPORTED, f"set mode {name}: not a mode this vehicle flies")
    if main == Px4Main.OFFBOARD:
        if sub != 0:
            return Refusal(M.MAV_RESULT_UNSUPPORTED, f"set mode OFFBOARD: no sub mode {sub}")
        return Mode.FORMATION
    if sub not in Px4Sub._value2member_map_:
        return Refusal(M.MAV_RESULT_UNSUPPORTED, f"set mode AUTO: no sub mode {sub}")
    if sub == Px4Sub.READY:
        return Refusal(M.MAV_RESULT_DENIED, "set mode AUTO.READY: entered by landing or disarming")
    for mode, encoded in ENCODING.items():
        if encoded == (main, sub) and mode not in (Mode.STANDBY, Mode.ARMED):
            return mode
    return Refusal(M.MAV_RESULT_UNSUPPORTED, f"set mode AUTO.{Px4Sub(sub).name}: not a mode this vehicle flies")


def decode_set_mode(flags: float, main: float, sub: float) -> Mode | Refusal:
    """MAV_CMD_DO_SET_MODE (param1 = MAV_MODE_FLAG bits, which must have CUSTOM_MODE_ENABLED; param2 main,
    param3 sub) as a mode or a refusal."""
    if not float(flags).is_integer() or not int(flags) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return Refusal(M.MAV_RESULT_UNSUPPORTED,
                       f"set mode: base mode {flags} without CUSTOM_MODE_ENABLED (only custom modes)")
    return decode_request(main, sub)


def decode_standard_mode(standard: float) -> Mode | Refusal:
    """MAV_CMD_DO_SET_STANDARD_MODE's param1 (a MAV_STANDARD_MODE) as a mode or a refusal."""
    if float(standard).is_integer() and int(standard) in STANDARD_MODES:
        return STANDARD_MODES[int(standard)]
    names = M.enums["MAV_STANDARD_MODE"]
    name = names[int(standard)].name if float(standard).is_integer() and int(standard) in names else standard
    return Refusal(M.MAV_RESULT_UNSUPPORTED, f"set standard mode {name}: not a mode this vehicle flies")


@dataclass(frozen=True)
class AvailableMode:
    """One row of AVAILABLE_MODES: ``standard_mode`` (MAV_STANDARD_MODE), ``custom_mode`` (PX4 encoding),
    ``properties`` (MAV_MODE_PROPERTY bits) and ``name`` (empty for a standard mode, as the spec asks)."""

    mode: Mode
    standard_mode: int
    custom_mode: int
    properties: int
    name: str


#: A follower's modes in AVAILABLE_MODES order (mode_index = position + 1): the settable ones, then READY,
#: which is entered by landing or disarming only.
AVAILABLE: tuple[Mode, ...] = (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL, Mode.MISSION, Mode.FORMATION,
                               Mode.STANDBY)


def available_modes() -> list[AvailableMode]:
    """The rows of AVAILABLE_MODES for a follower (:data:`AVAILABLE`): FORMATION and READY by name."""
    rows = []
    for mode in AVAILABLE:
        standard = standard_mode(mode)
        name = "" if standard != M.MAV_STANDARD_MODE_NON_STANDARD else "READY" if mode == Mode.STANDBY else mode.name
        properties = M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE if mode == Mode.STANDBY else 0
        rows.append(AvailableMode(mode, standard, custom_mode(mode), properties, name))
    return rows
