"""The shared-state payload: bit-exact round trips, the byte layout, and every rejection reason."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fcs.state_codec import (
    HEADER,
    KIND_LEADER,
    KIND_VEHICLE,
    LEADER_FIELDS,
    LEADER_SIZE,
    NEIGHBOUR_FIELDS,
    REASONS,
    STATUS_ARMED,
    STATUS_HOLDING,
    STATUS_IN_FORMATION,
    VEHICLE_SIZE,
    DecodeError,
    decode,
    encode_leader,
    encode_vehicle,
)

VEHICLE = np.array([1.0, -2.5, -10.0, 0.1, 1e-300, -0.0, 3.0e8, -1.0 / 3.0, math.pi])
LEADER = np.array([100.0, 0.0, -12.0, 2.0, 0.5, 0.0, 0.01, -0.02, 0.0, -math.pi / 2])


def reason_of(payload: bytes, key_sender: int | None = None, kind: int | None = None) -> str:
    with pytest.raises(DecodeError) as info:
        decode(payload, key_sender, kind)
    return info.value.reason


def test_the_wire_field_counts_are_the_controllers_9_and_10():
    from fcs.control import vehicle

    assert (NEIGHBOUR_FIELDS, LEADER_FIELDS) == (vehicle.NEIGHBOUR_FIELDS, vehicle.LEADER_FIELDS) == (9, 10)


def test_a_vehicle_sample_is_92_bytes_and_a_leader_sample_100():
    assert HEADER.size == 20
    assert VEHICLE_SIZE == 92
    assert LEADER_SIZE == 100
    assert len(encode_vehicle(3, 0, 0, VEHICLE)) == 92
    assert len(encode_leader(100, 0, 0, LEADER)) == 100


def test_the_header_bytes_are_little_endian_at_the_documented_offsets():
    payload = encode_vehicle(0x0102, 0x0A0B0C0D, 5_000, VEHICLE, STATUS_ARMED | STATUS_HOLDING)
    assert payload[0:2] == b"HF"
    assert payload[2] == 1  # version
    assert payload[3] == 1  # kind vehicle
    assert payload[4:6] == b"\x02\x01"
    assert payload[6:8] == b"\x05\x00"
    assert payload[8:12] == b"\x0d\x0c\x0b\x0a"
    assert struct.unpack("<q", payload[12:20]) == (5_000,)
    assert struct.unpack("<9d", payload[20:]) == tuple(VEHICLE)


def test_a_vehicle_round_trip_is_bit_exact_with_its_header():
    status = STATUS_ARMED | STATUS_IN_FORMATION
    sample = decode(encode_vehicle(7, 41, 1_234_567_890, VEHICLE, status), key_sender=7, kind=KIND_VEHICLE)
    header = (sample.kind, sample.sender, sample.seq, sample.t_us, sample.status)
    assert header == (KIND_VEHICLE, 7, 41, 1_234_567_890, 3)
    assert sample.armed and sample.in_formation and not sample.holding
    assert sample.fields.dtype == np.float64
    assert sample.fields.tobytes() == VEHICLE.tobytes()  # -0.0 and subnormal-adjacent values included


def test_a_leader_round_trip_is_bit_exact():
    sample = decode(encode_leader(100, 2**32 - 1, -5, LEADER), key_sender=100, kind=KIND_LEADER)
    assert (sample.kind, sample.sender, sample.seq, sample.t_us) == (KIND_LEADER, 100, 2**32 - 1, -5)
    assert sample.fields.tobytes() == LEADER.tobytes()


def test_the_sequence_number_wraps_at_two_to_the_32():
    assert decode(encode_vehicle(1, 2**32 + 5, 0, VEHICLE)).seq == 5


def test_decoded_fields_are_read_only():
    sample = decode(encode_vehicle(1, 0, 0, VEHICLE))
    with pytest.raises(ValueError):
        sample.fields[0] = 1.0


@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=9, max_size=9),
    st.integers(1, 0xFFFF),
    st.integers(0, 2**32 - 1),
    st.integers(-(2**63), 2**63 - 1),
)
def test_any_finite_vehicle_state_round_trips_to_the_same_64_bits(values, sender, seq, t_us):
    fields = np.array(values, dtype=np.float64)
    sample = decode(encode_vehicle(sender, seq, t_us, fields), key_sender=sender)
    assert sample.fields.tobytes() == fields.tobytes()
    assert (sample.sender, sample.seq, sample.t_us) == (sender, seq, t_us)


def test_a_payload_shorter_than_its_kind_is_rejected_for_length():
    payload = encode_vehicle(1, 0, 0, VEHICLE)
    assert reason_of(payload[:-1]) == "length"
    assert reason_of(payload[:10]) == "length"  # shorter than the header
    assert reason_of(b"") == "length"


def test_a_payload_longer_than_its_kind_is_rejected_for_length():
    assert reason_of(encode_vehicle(1, 0, 0, VEHICLE) + b"\x00") == "length"
    assert reason_of(encode_leader(100, 0, 0, LEADER) + b"\x00" * 8) == "length"


def test_a_bad_magic_is_rejected_for_magic():
    assert reason_of(b"XX" + encode_vehicle(1, 0, 0, VEHICLE)[2:]) == "magic"


def test_another_version_is_rejected_for_version():
    payload = bytearray(encode_vehicle(1, 0, 0, VEHICLE))
    payload[2] = 2
    assert reason_of(bytes(payload)) == "version"


def test_an_unknown_kind_or_a_leader_on_a_vehicle_key_is_rejected_for_kind():
    payload = bytearray(encode_vehicle(1, 0, 0, VEHICLE))
    payload[3] = 9
    assert reason_of(bytes(payload)) == "kind"
    assert reason_of(encode_leader(1, 0, 0, LEADER), key_sender=1, kind=KIND_VEHICLE) == "kind"


def test_a_sender_id_other_than_the_keys_is_rejected_for_sender():
    assert reason_of(encode_vehicle(2, 0, 0, VEHICLE), key_sender=3) == "sender"
    assert reason_of(encode_leader(99, 0, 0, LEADER), key_sender=100, kind=KIND_LEADER) == "sender"


def test_unknown_status_bits_are_rejected_for_status():
    payload = bytearray(encode_vehicle(1, 0, 0, VEHICLE))
    payload[6] = 0x08
    assert reason_of(bytes(payload)) == "status"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", [0, 8])
def test_a_nan_or_infinite_field_is_rejected_for_nonfinite(bad, index):
    payload = bytearray(encode_vehicle(1, 0, 0, VEHICLE))
    struct.pack_into("<d", payload, HEADER.size + 8 * index, bad)
    assert reason_of(bytes(payload)) == "nonfinite"


def test_every_rejection_reason_is_in_the_fixed_set():
    assert REASONS == ("length", "magic", "version", "kind", "sender", "status", "nonfinite")
    with pytest.raises(ValueError):
        DecodeError("other", "not a reason")


def test_the_encoder_refuses_what_the_decoder_would_reject():
    with pytest.raises(ValueError):
        encode_vehicle(1, 0, 0, VEHICLE[:8])
    with pytest.raises(ValueError):
        encode_vehicle(1, 0, 0, np.r_[VEHICLE[:8], math.nan])
    with pytest.raises(ValueError):
        encode_vehicle(0, 0, 0, VEHICLE)
    with pytest.raises(ValueError):
        encode_vehicle(1, 0, 0, VEHICLE, status=0x10)
    with pytest.raises(ValueError):
        encode_leader(100, 0, 0, VEHICLE)
