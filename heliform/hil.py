"""The HIL link contract between the world (``sitl``) and a flight controller (``fcs``).

Both ends import this module, so the scaling of the actuator channels and the frames of the
state message are defined once.

World -> controller, every lockstep exchange (``time_usec`` = simulated time, microseconds):

- ``ODOMETRY`` (331): ``frame_id = child_frame_id = MAV_FRAME_LOCAL_NED``; x, y, z = p_ned (m);
  vx, vy, vz = v_ned (m/s); q = body -> NED attitude (w, x, y, z); rollspeed, pitchspeed,
  yawspeed = omega_b (rad/s, body FRD). All float32: the state the controller flies on.
- ``HIL_SENSOR`` (107), ``HIL_GPS`` (113), ``HIL_STATE_QUATERNION`` (115) at their configured
  rates, for sensor realism and PX4-compatible ground truth. Their position and velocity are
  integers (1e-7 deg, mm, cm/s), so the controller never feeds on them.

Controller -> world, to choose what the link carries (:data:`OPTIONAL_MESSAGES`):

- ``COMMAND_LONG`` ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511), as on a PX4 or ArduPilot link:
  ``param1`` = 107, 113 or 115, ``param2`` = -1 (stop sending it on this link) or 0 (send it at
  the fleet's rate again, the default). The world answers every ``COMMAND_LONG`` with a
  ``COMMAND_ACK``; any other message or interval is refused (``MAV_RESULT_DENIED``, and a
  ``STATUSTEXT`` saying why): ``ODOMETRY`` is the lockstep message and is always sent. A new
  connection (or UDP peer) starts with every message on. heli-fcs flies on ``ODOMETRY`` alone,
  so it turns the three off when they arrive (:class:`fcs.plant_link.PlantLink`).

Controller -> world, one reply per exchange:

- ``HIL_ACTUATOR_CONTROLS`` (93) with the same ``time_usec``, ``mode`` (128 = armed),
  ``flags`` bit 0 (lockstep) and ``controls[0:4]`` = the inputs normalised by the airframe's
  limits (:func:`inputs_to_controls`):

  ===========  =========================  =======
  channel      input                      range
  ===========  =========================  =======
  controls[0]  T_M / T_M_max_N            [0, 1]
  controls[1]  T_T / max(|T_T_min|, T_T_max)  [-1, 1]
  controls[2]  a / a_max_rad              [-1, 1]
  controls[3]  b / b_max_rad              [-1, 1]
  ===========  =========================  =======

Both messages are framed by :mod:`heliform.link.frames` with the generated classes' ``struct``
layouts (byte-identical to pymavlink's ``pack``, about ten times faster; tests compare).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

from heliform.airframe import Airframe
from heliform.kinematics import euler_to_quaternion
from heliform.link.frames import SequenceSource, encode_frame

__all__ = [
    "HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP",
    "MAV_FRAME_LOCAL_NED",
    "MAV_MODE_FLAG_SAFETY_ARMED",
    "MSG_COMMAND_ACK",
    "MSG_COMMAND_LONG",
    "MSG_HIL_ACTUATOR_CONTROLS",
    "MSG_HIL_GPS",
    "MSG_HIL_SENSOR",
    "MSG_ODOMETRY",
    "MSG_STATUSTEXT",
    "OPTIONAL_MESSAGES",
    "controls_to_inputs",
    "decode_actuator_controls",
    "decode_command_ack",
    "decode_command_long",
    "decode_hil_gps",
    "decode_hil_sensor",
    "decode_odometry",
    "encode_actuator_controls",
    "encode_odometry",
    "inputs_to_controls",
    "parse_waiting",
    "waiting_text",
]

MAV_FRAME_LOCAL_NED = 1
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

_ODO = mavlink.MAVLink_odometry_message
_HAC = mavlink.MAVLink_hil_actuator_controls_message
MSG_ODOMETRY = _ODO.id
MSG_HIL_ACTUATOR_CONTROLS = _HAC.id
_ODO_SIZE = _ODO.unpacker.size
_CMD = mavlink.MAVLink_command_long_message
_ACK = mavlink.MAVLink_command_ack_message
MSG_COMMAND_LONG = _CMD.id
MSG_COMMAND_ACK = _ACK.id
MSG_STATUSTEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT
MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
_SENSOR_UNPACK = mavlink.MAVLink_hil_sensor_message.unpacker
_GPS_UNPACK = mavlink.MAVLink_hil_gps_message.unpacker
#: What a controller may turn off on its link (``MAV_CMD_SET_MESSAGE_INTERVAL``): HIL_SENSOR,
#: HIL_GPS, HIL_STATE_QUATERNION, by message id and name.
OPTIONAL_MESSAGES = {
    mavlink.MAVLINK_MSG_ID_HIL_SENSOR: "HIL_SENSOR",
    mavlink.MAVLINK_MSG_ID_HIL_GPS: "HIL_GPS",
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: "HIL_STATE_QUATERNION",
}
_HAC_SIZE = _HAC.unpacker.size
_ODO_HEAD = struct.Struct("<Q13f")  # time_usec, x, y, z, q[4], vx, vy, vz, rollspeed, pitchspeed, yawspeed
_ODO_FRAMES = struct.Struct("<BB")  # frame_id, child_frame_id, after the two covariances
_ODO_FRAMES_AT = _ODO_HEAD.size + 42 * 4
_UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20  # MAVLink: NaN first element = unknown
# the rest of the ODOMETRY payload never changes: covariances unknown, both frames LOCAL_NED,
# reset_counter 0, estimator_type 0 (unknown), quality 100 (ground truth)
_ODO_TAIL = struct.pack("<42f5B", *_UNKNOWN_COVARIANCE, *_UNKNOWN_COVARIANCE, MAV_FRAME_LOCAL_NED,
                        MAV_FRAME_LOCAL_NED, 0, 0, 100)
assert _ODO_HEAD.size + len(_ODO_TAIL) == _ODO_SIZE
_HAC_PACK = _HAC.unpacker  # <QQ16fB: time_usec, flags, controls[16], mode
_ZERO_CHANNELS = (0.0,) * 12
_INF = math.inf


def _scales(a: Airframe) -> tuple[float, float, float, float]:
    return a.T_M_max_N, max(abs(a.T_T_min_N), abs(a.T_T_max_N)), a.a_max_rad, a.b_max_rad


def inputs_to_controls(u: tuple[float, float, float, float] | list[float], a: Airframe) -> list[float]:
    """[T_M N, T_T N, a rad, b rad] -> the four normalised channels, clipped to their ranges
    (T_M to [0, 1], the others to [-1, 1]); a non-finite input gives 0."""
    s_tm, s_tt, s_a, s_b = _scales(a)
    # plain floats (an array's tolist is ten times cheaper than float() of each element);
    # exactly four: a ValueError otherwise
    t_m, t_t, fa, fb = u.tolist() if hasattr(u, "tolist") else [float(v) for v in u]
    return [_clip(t_m / s_tm, 0.0), _clip(t_t / s_tt, -1.0), _clip(fa / s_a, -1.0), _clip(fb / s_b, -1.0)]


def _clip(c: float, lo: float) -> float:
    if lo <= c <= 1.0:  # in range (the usual case; False for NaN)
        return c
    if c != c or c in (math.inf, -math.inf):  # NaN, or an infinite input
        return 0.0
    return 1.0 if c > 1.0 else lo


def controls_to_inputs(controls, a: Airframe) -> list[float]:
    """The first four channels -> [T_M N, T_T N, a rad, b rad]; a non-finite channel becomes 0."""
    s_tm, s_tt, s_a, s_b = _scales(a)
    c0, c1, c2, c3 = controls[:4]  # (spelled out, without math.isfinite calls: once per vehicle and step)
    return [float(c0) * s_tm if -_INF < c0 < _INF else 0.0, float(c1) * s_tt if -_INF < c1 < _INF else 0.0,
            float(c2) * s_a if -_INF < c2 < _INF else 0.0, float(c3) * s_b if -_INF < c3 < _INF else 0.0]


# -- the two messages of the link ---------------------------------------------------------------------
def encode_odometry(sender: SequenceSource, t_us: int, x: Sequence[float]) -> bytes:
    """``ODOMETRY`` frame of a state row: float32 p_ned, v_ned, quaternion and omega_b.

    Parameters
    ----------
    sender : MAVLink
        Source ids; its sequence number advances.
    t_us : int
        Simulated time, us.
    x : (12,) float
        ``[p_ned m, v_ned m/s, (phi, theta, psi) rad, omega_b rad/s]``.
    """
    w, qx, qy, qz = euler_to_quaternion(x[6], x[7], x[8])
    payload = _ODO_HEAD.pack(t_us, x[0], x[1], x[2], w, qx, qy, qz, x[3], x[4], x[5], x[9], x[10], x[11])
    return encode_frame(sender, _ODO.id, _ODO.crc_extra, payload + _ODO_TAIL)


def decode_odometry(payload: bytes) -> tuple[int, tuple[float, ...]] | None:
    """``ODOMETRY`` payload -> ``(time_usec us, (x, y, z, qw, qx, qy, qz, vx, vy, vz, p, q, r))``.

    Returns None for an odometry that is not the contract's (``frame_id`` and
    ``child_frame_id`` must both be ``MAV_FRAME_LOCAL_NED``). MAVLink 2's truncated trailing
    zeros are restored first. The values are not checked for finiteness here.
    """
    if len(payload) < _ODO_SIZE:
        payload = payload + bytes(_ODO_SIZE - len(payload))
    if _ODO_FRAMES.unpack_from(payload, _ODO_FRAMES_AT) != (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED):
        return None
    fields = _ODO_HEAD.unpack_from(payload)
    return fields[0], fields[1:]


def encode_actuator_controls(sender: SequenceSource, t_us: int, controls: Sequence[float], mode: int,
                             flags: int = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP) -> bytes:
    """``HIL_ACTUATOR_CONTROLS`` frame: the four channels of :func:`inputs_to_controls`, the rest zero.

    Parameters
    ----------
    sender : MAVLink
        Source ids; its sequence number advances.
    t_us : int
        ``time_usec`` of the state answered, us.
    controls : (4,) float
        Normalised channels.
    mode : int
        ``MAV_MODE_FLAG_SAFETY_ARMED`` when armed, else 0.
    flags : int
        Bit 0: lockstep.
    """
    payload = _HAC_PACK.pack(t_us, flags, controls[0], controls[1], controls[2], controls[3], *_ZERO_CHANNELS, mode)
    return encode_frame(sender, _HAC.id, _HAC.crc_extra, payload)


def decode_actuator_controls(payload: bytes) -> tuple[int, tuple[float, ...], int, int]:
    """``HIL_ACTUATOR_CONTROLS`` payload -> ``(time_usec us, controls[16], mode, flags)``.

    MAVLink 2's truncated trailing zeros are restored first.
    """
    if len(payload) < _HAC_SIZE:
        payload = payload + bytes(_HAC_SIZE - len(payload))
    fields = _HAC_PACK.unpack_from(payload)
    return fields[0], fields[2:18], fields[18], fields[1]


def _padded(payload: bytes, size: int) -> bytes:
    return payload + bytes(size - len(payload)) if len(payload) < size else payload


def decode_command_long(payload: bytes) -> tuple[int, tuple[float, ...], int, int]:
    """``COMMAND_LONG`` payload -> ``(command, (param1, ..., param7), target_system, target_component)``.

    MAVLink 2's truncated trailing zeros are restored first.
    """
    # param1..7, command, target_system, target_component, confirmation
    fields = _CMD.unpacker.unpack_from(_padded(payload, _CMD.unpacker.size))
    return fields[7], fields[0:7], fields[8], fields[9]


def decode_hil_sensor(payload: bytes) -> tuple:
    """``HIL_SENSOR`` payload -> ``(time_usec, xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag,
    abs_pressure, diff_pressure, pressure_alt, temperature, fields_updated, id)`` (m/s^2, rad/s,
    gauss, hPa, m, degC; MAVLink 2's truncated zeros restored)."""
    return _SENSOR_UNPACK.unpack_from(_padded(payload, _SENSOR_UNPACK.size))


def decode_hil_gps(payload: bytes) -> tuple:
    """``HIL_GPS`` payload -> ``(time_usec, lat degE7, lon degE7, alt mm, eph cm, epv cm, vel cm/s, vn, ve,
    vd cm/s, cog cdeg, fix_type, satellites_visible, id, yaw)`` in wire order (MAVLink 2's truncated
    zeros restored)."""
    return _GPS_UNPACK.unpack_from(_padded(payload, _GPS_UNPACK.size))


def decode_command_ack(payload: bytes) -> tuple[int, int]:
    """``COMMAND_ACK`` payload -> ``(command, result)`` (MAVLink 2's truncated zeros restored)."""
    fields = _ACK.unpacker.unpack_from(_padded(payload, _ACK.unpacker.size))
    return fields[0], fields[1]


# -- the controller's note that it is waiting for its neighbours (docs/world.md, "Who is blamed") --
_WAITING = "waiting for "


def waiting_text(senders: Sequence[int], t_us: int) -> str:
    """The ``STATUSTEXT`` a controller sends on its HIL link while its answer to the state of
    ``t_us`` waits for ``senders``' neighbour states: ``waiting for 1,100 at t=7592000`` (the
    first senders that fit in the 50 characters)."""
    ids = [str(int(s)) for s in senders]
    while len(text := f"{_WAITING}{','.join(ids)} at t={int(t_us)}") > 50 and len(ids) > 1:
        ids.pop()
    return text


def parse_waiting(payload: bytes) -> tuple[tuple[int, ...], int] | None:
    """``(senders, t_us)`` of a :func:`waiting_text` ``STATUSTEXT`` payload, None for any other text."""
    text = payload[1:51].split(b"\0", 1)[0].decode("ascii", "replace")
    if not text.startswith(_WAITING):
        return None
    ids, sep, t = text[len(_WAITING):].partition(" at t=")
    try:
        senders = tuple(int(i) for i in ids.split(","))
        return (senders, int(t)) if sep and senders else None
    except ValueError:
        return None
