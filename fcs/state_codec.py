"""The shared-state payload: one compact, versioned, little-endian binary message per sample.

A follower shares its position, velocity and commanded acceleration (``NEIGHBOUR_FIELDS`` = 9
doubles) with its out-neighbours; the leader shares position, velocity, acceleration and heading
(``LEADER_FIELDS`` = 10 doubles). The values travel as float64 on purpose: under lockstep, a
vehicle fed these bytes sees exactly the numbers the in-process runner would have shared, so the
two runs agree to the last bit.

Layout (all little-endian, no padding; offsets in bytes)::

    offset size type     field
     0      2   bytes    magic b"HF"
     2      1   uint8    version (1)
     3      1   uint8    kind: 1 = vehicle, 2 = leader
     4      2   uint16   sender system id (1..65535)
     6      2   uint16   status bits (bit 0 armed, bit 1 in formation, bit 2 holding; others 0)
     8      4   uint32   sequence number (per sender, +1 per sample, wraps at 2**32)
    12      8   int64    simulated time of the state, microseconds
    20   8*n    float64  the fields: vehicle n = 9 (p_ned m, v_ned m/s, a_cmd m/s^2),
                         leader n = 10 (p_ned m, v_ned m/s, a_ned m/s^2, heading rad)

so a vehicle sample is 92 bytes and a leader sample 100 bytes.

:func:`decode` checks, in this order, and raises :class:`DecodeError` with one reason of
:data:`REASONS`: the magic, the version, the kind, the length for that kind, the sender id
against the one in the sample's key, the status bits, and that every field is finite.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

__all__ = [
    "HEADER",
    "KIND_LEADER",
    "KIND_VEHICLE",
    "LEADER_FIELDS",
    "LEADER_SIZE",
    "MAGIC",
    "NEIGHBOUR_FIELDS",
    "REASONS",
    "STATUS_ARMED",
    "STATUS_HOLDING",
    "STATUS_IN_FORMATION",
    "VEHICLE_SIZE",
    "VERSION",
    "DecodeError",
    "StateSample",
    "decode",
    "encode_leader",
    "encode_vehicle",
]

#: Fields of a vehicle sample in version 1 (= ``fcs.control.vehicle.NEIGHBOUR_FIELDS``). The wire
#: layout is fixed by the version, not imported from the controller: if the controller's count
#: ever changes, ``tests/test_state_codec.py`` fails until the version is bumped. (Not importing
#: the controller also keeps this module, the router and the tools light: no numba, no scipy.)
NEIGHBOUR_FIELDS = 9
#: Fields of a leader sample in version 1 (= ``fcs.control.vehicle.LEADER_FIELDS``).
LEADER_FIELDS = 10

MAGIC = b"HF"
VERSION = 1
KIND_VEHICLE = 1
KIND_LEADER = 2

STATUS_ARMED = 1 << 0
STATUS_IN_FORMATION = 1 << 1
STATUS_HOLDING = 1 << 2
_STATUS_KNOWN = STATUS_ARMED | STATUS_IN_FORMATION | STATUS_HOLDING

#: magic, version, kind, sender, status, sequence, t_us
HEADER = struct.Struct("<2sBBHHIq")
_FIELDS = {KIND_VEHICLE: NEIGHBOUR_FIELDS, KIND_LEADER: LEADER_FIELDS}
_BODY = {kind: struct.Struct(f"<{n}d") for kind, n in _FIELDS.items()}
VEHICLE_SIZE = HEADER.size + _BODY[KIND_VEHICLE].size
LEADER_SIZE = HEADER.size + _BODY[KIND_LEADER].size
_SIZE = {KIND_VEHICLE: VEHICLE_SIZE, KIND_LEADER: LEADER_SIZE}

#: Every reason a payload can be rejected for (counters are keyed by these).
REASONS = ("length", "magic", "version", "kind", "sender", "status", "nonfinite")

_U32 = 1 << 32


class DecodeError(ValueError):
    """A payload that is not a valid state sample.

    Attributes
    ----------
    reason : str
        One of :data:`REASONS`.
    """

    def __init__(self, reason: str, message: str):
        if reason not in REASONS:
            raise ValueError(f"unknown rejection reason {reason!r}")
        super().__init__(f"{reason}: {message}")
        self.reason = reason


@dataclass(frozen=True, eq=False)
class StateSample:
    """One decoded state sample.

    Attributes
    ----------
    kind : int
        :data:`KIND_VEHICLE` or :data:`KIND_LEADER`.
    sender : int
        System id of the sender.
    seq : int
        Sequence number (uint32).
    t_us : int
        Simulated time of the state, microseconds.
    fields : (9,) or (10,) float64 ndarray
        The shared state, read-only (layout in the module docstring).
    status : int
        Status bits (``STATUS_*``).
    """

    kind: int
    sender: int
    seq: int
    t_us: int
    fields: np.ndarray
    status: int = 0

    @property
    def armed(self) -> bool:
        return bool(self.status & STATUS_ARMED)

    @property
    def in_formation(self) -> bool:
        return bool(self.status & STATUS_IN_FORMATION)

    @property
    def holding(self) -> bool:
        return bool(self.status & STATUS_HOLDING)


def _encode(kind: int, sender: int, seq: int, t_us: int, fields, status: int) -> bytes:
    n = _FIELDS[kind]
    values = np.asarray(fields, dtype=np.float64).reshape(-1).tolist()  # plain floats: cheap to check and pack
    if len(values) != n:
        raise ValueError(f"expected {n} fields, got shape {np.shape(fields)}")
    if not all(map(math.isfinite, values)):
        raise ValueError("fields must be finite")
    if not 1 <= sender <= 0xFFFF:
        raise ValueError(f"sender id {sender} outside 1..65535")
    if status & ~_STATUS_KNOWN or status < 0:
        raise ValueError(f"unknown status bits {status:#x}")
    if not -(1 << 63) <= t_us < (1 << 63):
        raise ValueError(f"t_us {t_us} does not fit int64")
    return HEADER.pack(MAGIC, VERSION, kind, sender, status, seq % _U32, t_us) + _BODY[kind].pack(*values)


def encode_vehicle(sender: int, seq: int, t_us: int, fields, status: int = 0) -> bytes:
    """A vehicle's shared state as a 92-byte payload.

    Parameters
    ----------
    sender : int
        System id of the vehicle, 1..65535.
    seq : int
        Sequence number; taken modulo 2**32.
    t_us : int
        Simulated time of the state, microseconds.
    fields : (9,) array_like of float
        p_ned (m), v_ned (m/s), commanded acceleration (m/s^2), NED.
    status : int
        ``STATUS_ARMED | STATUS_IN_FORMATION | STATUS_HOLDING`` bits.

    Raises
    ------
    ValueError
        Wrong number of fields, a non-finite field, or an id, status or time out of range.
    """
    return _encode(KIND_VEHICLE, sender, seq, t_us, fields, status)


def encode_leader(sender: int, seq: int, t_us: int, fields, status: int = 0) -> bytes:
    """The leader's shared state as a 100-byte payload.

    Parameters
    ----------
    sender : int
        System id of the leader (``leader.system_id`` of the fleet, 100 by default).
    seq : int
        Sequence number; taken modulo 2**32.
    t_us : int
        Simulated time of the state, microseconds.
    fields : (10,) array_like of float
        p_ned (m), v_ned (m/s), a_ned (m/s^2), heading (rad).
    status : int
        Status bits, as for :func:`encode_vehicle`.

    Raises
    ------
    ValueError
        As for :func:`encode_vehicle`.
    """
    return _encode(KIND_LEADER, sender, seq, t_us, fields, status)


def decode(payload: bytes, key_sender: int | None = None, kind: int | None = None) -> StateSample:
    """Parse and validate one payload.

    Parameters
    ----------
    payload : bytes
        The sample's bytes.
    key_sender : int, optional
        The sender id the sample's key names (``.../vehicle/<id>/state``; for the leader key,
        the fleet's leader id). The payload's own sender id must equal it.
    kind : int, optional
        The kind the key implies (a leader payload on a vehicle key is rejected).

    Returns
    -------
    StateSample
        The sample; its ``fields`` are float64 bit-for-bit as encoded.

    Raises
    ------
    DecodeError
        With ``reason`` one of :data:`REASONS`.
    """
    size = len(payload)
    if size < HEADER.size:
        raise DecodeError("length", f"{size} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, got_kind, sender, status, seq, t_us = HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise DecodeError("magic", f"magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise DecodeError("version", f"version {version}, this build reads {VERSION}")
    if got_kind not in _FIELDS or (kind is not None and got_kind != kind):
        raise DecodeError("kind", f"kind {got_kind}" + ("" if kind is None else f", key implies {kind}"))
    if size != _SIZE[got_kind]:
        raise DecodeError("length", f"{size} bytes, a kind-{got_kind} sample has {_SIZE[got_kind]}")
    if key_sender is not None and sender != key_sender:
        raise DecodeError("sender", f"payload says sender {sender}, its key says {key_sender}")
    if status & ~_STATUS_KNOWN:
        raise DecodeError("status", f"unknown status bits {status:#x}")
    values = _BODY[got_kind].unpack_from(payload, HEADER.size)
    if not all(math.isfinite(v) for v in values):
        raise DecodeError("nonfinite", "a field is NaN or infinite")
    fields = np.array(values, dtype=np.float64)
    fields.flags.writeable = False
    return StateSample(kind=got_kind, sender=sender, seq=seq, t_us=t_us, fields=fields, status=status)
