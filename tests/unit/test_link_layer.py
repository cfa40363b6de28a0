"""The shared link layer (heliform.link): frame reader, endpoints, corking and riders, without sockets."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from heliform.link.counters import LinkCounters
from heliform.link.endpoints import (
    SerialEndpoint,
    TcpConnect,
    TcpListen,
    Udp,
    connect_endpoint,
    listen_endpoint,
    parse_endpoint,
)
from heliform.link.frames import FrameReader
from heliform.link.shared import Cork, Riders


def heartbeat(sysid: int = 1, seq: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, sysid, 1)
    mav.seq = seq
    return mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4).pack(mav)


def heartbeat_v1(sysid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, sysid, 1, use_native=False)
    mav.WIRE_PROTOCOL_VERSION = "1.0"
    return mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav, force_mavlink1=True)


def test_whole_frames_back_to_back_take_the_fast_path_and_are_all_returned():
    c = LinkCounters()
    frames = FrameReader(c).feed(heartbeat(1) + heartbeat(2, 1) + heartbeat(3, 2))
    assert [f[1] for f in frames] == [1, 2, 3] and c.rx_frames == 3 and c.malformed == 0


def test_a_frame_split_across_reads_is_kept_until_complete_and_a_datagram_keeps_nothing():
    frame = heartbeat(7)
    c = LinkCounters()
    reader = FrameReader(c)
    assert reader.feed(frame[:5]) == [] and c.malformed == 0
    assert [f[1] for f in reader.feed(frame[5:])] == [7]
    d = LinkCounters()
    datagram_reader = FrameReader(d)
    assert datagram_reader.feed(frame[:5], datagram=True) == [] and d.malformed == 1
    assert datagram_reader.feed(frame[5:], datagram=True) == [] and d.rx_frames == 0


def test_garbage_before_and_after_good_frames_is_counted_and_mavlink1_frames_are_found_too():
    c = LinkCounters()
    frames = FrameReader(c).feed(b"\x01\x02\x03" + heartbeat_v1(4) + b"\x00" + heartbeat(5), datagram=True)
    assert [(f[0], f[1]) for f in frames] == [(0, 4), (0, 5)]
    assert c.malformed == 2 and c.garbage_bytes == 4


def test_a_bad_crc_is_skipped_and_the_frame_behind_it_found():
    bad = bytearray(heartbeat(1))
    bad[-1] ^= 0xFF
    c = LinkCounters()
    frames = FrameReader(c).feed(bytes(bad) + heartbeat(2))
    assert [f[1] for f in frames] == [2] and c.bad_crc >= 1


def test_endpoints_are_values_named_by_transport_and_say_what_opening_them_does():
    assert listen_endpoint("tcp", "0.0.0.0", 4561) == TcpListen("0.0.0.0", 4561)
    assert listen_endpoint("udp", "::", 4561) == Udp("::", 4561, bind=True)
    assert connect_endpoint("udp", "h", 1) == Udp("h", 1)
    assert parse_endpoint("tcp:world:4561") == TcpConnect("world", 4561)
    assert parse_endpoint("serial:/dev/ttyUSB0:921600") == SerialEndpoint("/dev/ttyUSB0", 921600)
    assert TcpConnect("world", 4561).opening() == "connect to tcp://world:4561"
    assert SerialEndpoint("/dev/x", 115200).opening() == "open serial:/dev/x:115200"
    assert TcpConnect("w", 1).shareable and TcpConnect("w", 1).has_connection and not Udp("w", 1).has_connection
    assert Udp("w", 1).datagram and not SerialEndpoint("/dev/x", 115200).datagram
    with pytest.raises(ValueError, match="--plant 'ftp:h:21': expected tcp:HOST:PORT"):
        parse_endpoint("ftp:h:21", option="--plant")
    with pytest.raises(ValueError, match="expected 'tcp' or 'udp'"):
        listen_endpoint("serial", "h", 1)


def test_a_cork_holds_writes_until_released_once():
    cork = Cork()
    assert cork.held is None and cork.release() == b""
    cork.hold()
    cork.held += b"ab"
    cork.hold()  # a second rider of the connection: nothing lost
    cork.held += b"c"
    assert cork.release() == b"abc" and cork.held is None and cork.release() == b""


def test_riders_are_adopted_once_each_and_released_together():
    riders: Riders[str] = Riders()
    riders.adopt(5, "five")
    riders.adopt(7, "seven")
    with pytest.raises(ValueError, match="system 5"):
        riders.adopt(5, "again")
    riders.leave(9)
    riders.leave(7)
    assert riders == {5: "five"} and riders.release() == ["five"] and riders == {}
