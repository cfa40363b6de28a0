"""The world's end of the HIL link (sitl.hil_link): messages, frame splitting, sockets."""

from __future__ import annotations

import contextlib
import math
import os
import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from heliform.hil import _UNKNOWN_COVARIANCE, decode_actuator_controls, encode_odometry
from heliform.kinematics import euler_to_quaternion, quaternion_to_euler
from heliform.link.counters import LinkCounters
from heliform.link.endpoints import TcpListen, Udp
from heliform.link.frames import FrameReader
from sitl.hil_link import HilLink
from sitl.hil_messages import (
    MAG_NED_GAUSS,
    Home,
    encode_hil_gps,
    encode_hil_sensor,
    encode_hil_state_quaternion,
    isa_pressure_hpa,
)

HOME = Home(47.397742, 8.545594, 488.0)
X = [1.0, -2.0, -10.0, 0.5, -0.25, 0.125, 0.04, -0.02, 1.2, 0.01, 0.02, -0.03]


def decode_all(data: bytes) -> list:
    parser = mavlink.MAVLink(None)
    return parser.parse_buffer(data) or []


def controls_frame(t_us: int, controls: list[float], sysid: int = 1, seq: int = 0, mode: int = 128,
                   flags: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, sysid, 1)
    mav.seq = seq
    return mav.hil_actuator_controls_encode(t_us, controls + [0.0] * (16 - len(controls)), mode, flags).pack(mav)


def heartbeat_frame(sysid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, sysid, 1)
    return mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 128, 0, 4).pack(mav)


# -- messages -----------------------------------------------------------------------------------------
def test_odometry_is_byte_identical_to_pymavlinks_own_packing_with_advancing_sequence_numbers():
    ours, theirs = mavlink.MAVLink(None, 250, 1), mavlink.MAVLink(None, 250, 1)
    for k, t_us in enumerate((0, 1000, 123_456_789_000)):
        fast = encode_odometry(ours, t_us, X)
        q = euler_to_quaternion(*X[6:9])
        ref = theirs.odometry_encode(t_us, 1, 1, X[0], X[1], X[2], q, X[3], X[4], X[5], X[9], X[10], X[11],
                                     _UNKNOWN_COVARIANCE, _UNKNOWN_COVARIANCE, 0, 0, 100).pack(theirs)
        theirs.seq += 1
        assert fast == ref
        assert fast[4] == k


def test_odometry_carries_the_state_as_float32_in_local_ned_with_the_body_to_ned_quaternion():
    (msg,) = decode_all(encode_odometry(mavlink.MAVLink(None, 250, 1), 42_000, X))
    assert msg.get_type() == "ODOMETRY" and msg.time_usec == 42_000
    assert msg.frame_id == msg.child_frame_id == 1
    got = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.rollspeed, msg.pitchspeed, msg.yawspeed]
    want = [X[i] for i in (0, 1, 2, 3, 4, 5, 9, 10, 11)]
    np.testing.assert_array_equal(np.float32(got), np.float32(want))
    np.testing.assert_allclose(quaternion_to_euler(*msg.q), X[6:9], atol=1e-6)
    assert math.isnan(msg.pose_covariance[0]) and msg.quality == 100


def test_hil_sensor_of_a_level_vehicle_at_rest_10_m_up_reads_minus_g_and_954_84_hpa():
    x = [0.0, 0.0, -10.0] + [0.0] * 9
    (msg,) = decode_all(encode_hil_sensor(mavlink.MAVLink(None, 250, 1), 7, x, [0.0, 0.0, 0.0], HOME, 9.81,
                                          np.zeros((3, 3))))
    assert (msg.xacc, msg.yacc) == (0.0, 0.0)
    assert msg.zacc == pytest.approx(-9.81, abs=1e-6)
    assert msg.pressure_alt == pytest.approx(498.0)
    assert msg.abs_pressure == pytest.approx(954.84, abs=0.005)  # ISA at 498 m
    assert isa_pressure_hpa(0.0) == pytest.approx(1013.25)
    np.testing.assert_allclose([msg.xmag, msg.ymag, msg.zmag], MAG_NED_GAUSS, atol=1e-6)
    assert msg.fields_updated == 0x1BFF


def test_hil_sensor_of_a_vehicle_facing_east_sees_the_north_field_on_its_left():
    x = [0.0] * 8 + [math.pi / 2] + [0.0] * 3
    (msg,) = decode_all(encode_hil_sensor(mavlink.MAVLink(None, 250, 1), 7, x, [1.0, 0.0, 0.0], HOME, 9.81,
                                          np.zeros((3, 3))))
    n, e, d = MAG_NED_GAUSS
    np.testing.assert_allclose([msg.xmag, msg.ymag, msg.zmag], [e, -n, d], atol=1e-6)
    np.testing.assert_allclose([msg.xacc, msg.yacc, msg.zacc], [0.0, -1.0, -9.81], atol=1e-6)  # north = left


def test_hil_gps_puts_100_m_north_and_50_m_east_at_8983_and_6635_1e7_deg_from_home():
    x = [100.0, 50.0, -20.0, 1.5, -2.0, 0.3] + [0.0] * 6
    (msg,) = decode_all(encode_hil_gps(mavlink.MAVLink(None, 250, 1), 9, x, HOME))
    assert msg.lat - round(HOME.lat_deg * 1e7) == 8983
    assert msg.lon - round(HOME.lon_deg * 1e7) == 6635  # 50 m / (R cos 47.4 deg)
    assert msg.alt == 508_000
    assert (msg.vn, msg.ve, msg.vd, msg.vel) == (150, -200, 30, 250)
    assert msg.cog == round(100 * math.degrees(math.atan2(-2.0, 1.5)) % 36000)
    assert msg.fix_type == 3


def test_hil_state_quaternion_gives_cm_per_s_mm_and_milli_g_and_clamps_out_of_range_values():
    x = [0.0, 0.0, -5.0, 1.0, 2.0, -0.5, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3]
    (msg,) = decode_all(encode_hil_state_quaternion(mavlink.MAVLink(None, 250, 1), 11, x, [0.0, 0.0, 0.0],
                                                    HOME, 9.81, np.zeros((3, 3))))
    assert (msg.vx, msg.vy, msg.vz, msg.alt, msg.zacc) == (100, 200, -50, 493_000, -1000)
    assert list(msg.attitude_quaternion) == [1.0, 0.0, 0.0, 0.0]
    wild = [0.0, 0.0, 0.0, 1e6, math.nan, -1e6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    (msg,) = decode_all(encode_hil_state_quaternion(mavlink.MAVLink(None, 250, 1), 12, wild, [1e9, 0.0, 0.0],
                                                    HOME, 9.81, np.zeros((3, 3))))
    assert (msg.vx, msg.vy, msg.vz, msg.xacc) == (32767, 0, -32768, 32767)


def test_actuator_controls_decode_the_same_as_pymavlink_including_truncated_trailing_zeros():
    for mode, flags, length in ((128, 1, 81), (0, 0, 24)):
        frame = controls_frame(5_000, [0.4, -0.25], mode=mode, flags=flags)
        reader = FrameReader(LinkCounters())
        ((msgid, sysid, _, payload),) = reader.feed(frame)
        assert (msgid, sysid, len(payload)) == (93, 1, length)
        t_us, controls, got_mode, got_flags = decode_actuator_controls(payload)
        (ref,) = decode_all(frame)
        assert (t_us, got_mode, got_flags) == (ref.time_usec, ref.mode, ref.flags) == (5_000, mode, flags)
        assert list(controls) == list(ref.controls)


# -- frame splitting ----------------------------------------------------------------------------------
def test_a_good_frame_behind_random_bytes_is_found_and_the_bytes_are_counted_as_one_malformed_run():
    c = LinkCounters()
    frames = FrameReader(c).feed(bytes(range(1, 200)) + controls_frame(1, [0.5]))
    assert [f[0] for f in frames] == [93]
    assert c.malformed == 1 and c.garbage_bytes == 199


def test_a_frame_with_a_bad_crc_is_counted_and_dropped_and_the_next_good_frame_is_kept():
    bad = bytearray(controls_frame(1, [0.5]))
    bad[-1] ^= 0xFF
    c = LinkCounters()
    frames = FrameReader(c).feed(bytes(bad) + controls_frame(2, [0.5], seq=1))
    assert len(frames) == 1 and decode_actuator_controls(frames[0][3])[0] == 2
    assert c.bad_crc == 1 and c.malformed == 1 and c.garbage_bytes == len(bad)


def test_a_lone_frame_with_a_bad_crc_is_counted_and_dropped():
    bad = bytearray(controls_frame(1, [0.5]))
    bad[20] ^= 0x01
    c = LinkCounters()
    assert FrameReader(c).feed(bytes(bad), datagram=True) == []
    assert (c.bad_crc, c.rx_frames, c.garbage_bytes) == (1, 0, len(bad))


def test_a_bogus_marker_claiming_a_255_byte_frame_does_not_swallow_the_good_frame_behind_it():
    c = LinkCounters()
    reader = FrameReader(c)
    frames = reader.feed(b"\xfd\xff\x00\x00\x00\x01\x01\x5d\x00\x00" + controls_frame(3, [0.5]))
    assert len(frames) == 1 and decode_actuator_controls(frames[0][3])[0] == 3
    assert c.garbage_bytes == 10
    assert reader.feed(b"") == []


def test_a_frame_split_over_three_reads_is_reassembled():
    frame = controls_frame(4, [0.5])
    reader = FrameReader(LinkCounters())
    assert reader.feed(frame[:5]) == [] and reader.feed(frame[5:40]) == []
    assert len(reader.feed(frame[40:])) == 1


def test_a_frame_with_an_unknown_message_id_is_counted_and_skipped():
    raw = bytearray(heartbeat_frame())
    raw[7:10] = (41999).to_bytes(3, "little")  # no dialect defines it
    c = LinkCounters()
    assert FrameReader(c).feed(bytes(raw) + heartbeat_frame()) == [(0, 1, 1, heartbeat_frame()[10:-2])]
    assert c.unknown_id == 1


def test_a_datagram_keeps_nothing_for_the_next_one():
    c = LinkCounters()
    reader = FrameReader(c)
    assert reader.feed(controls_frame(5, [0.5])[:30], datagram=True) == []
    assert c.garbage_bytes == 30
    assert len(reader.feed(controls_frame(6, [0.5]), datagram=True)) == 1


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.integers(0, 400))
def test_random_bytes_never_raise_and_never_hide_a_good_frame_that_follows(noise, cut):
    reader = FrameReader(LinkCounters())
    good = controls_frame(77, [0.3, 0.2])
    data = noise + good
    cut = min(cut, len(data))
    frames = reader.feed(data[:cut]) + reader.feed(data[cut:])
    assert any(m == 93 and decode_actuator_controls(p)[0] == 77 for m, _, _, p in frames)


# -- sockets ------------------------------------------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pump(link: HilLink, until, timeout: float = 2.0) -> None:
    """Handle the link's sockets until ``until()`` or the timeout."""
    import select

    end = time.monotonic() + timeout
    while not until() and time.monotonic() < end:
        ready, _, _ = select.select(link.sockets, [], [], 0.02)
        for s in ready:
            link.on_readable(s)


@pytest.fixture
def tcp_link():
    events = []
    link = HilLink(1, TcpListen("127.0.0.1", free_port()), name="vehicle 1", log=events.append,
                   on_up=lambda lk: events.append("UP"))
    link.open()
    yield link, events
    link.close()


def test_a_tcp_link_is_up_only_after_the_controllers_heartbeat_and_then_decodes_awaited_controls(tcp_link):
    link, events = tcp_link
    client = socket.create_connection(("127.0.0.1", link.port))
    link.expect(1000)
    client.sendall(controls_frame(1000, [0.5]))
    pump(link, lambda: link.counters.before_heartbeat == 1)
    assert link.connected and not link.up and not link.answered
    client.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    assert events[-1] == "UP"
    client.sendall(controls_frame(999, [0.1]) + controls_frame(1000, [0.5, -0.5], seq=1)
                   + controls_frame(1000, [0.9], seq=2))
    pump(link, lambda: link.counters.duplicate == 1)
    assert link.answered and link.controls_us == 1000
    assert link.controls[:2] == (0.5, -0.5)
    assert (link.counters.stale, link.counters.controls) == (1, 1)
    client.close()


def test_nan_controls_are_counted_and_flagged_as_non_finite(tcp_link):
    link, _ = tcp_link
    client = socket.create_connection(("127.0.0.1", link.port))
    client.sendall(heartbeat_frame() + controls_frame(0, [math.nan, 0.1]))
    link.expect(0)
    pump(link, lambda: link.answered)
    assert link.counters.nan_controls == 1 and not link.controls_finite
    client.close()


def test_a_controller_that_reconnects_replaces_the_old_connection_and_is_up_after_its_new_heartbeat(tcp_link):
    link, events = tcp_link
    first = socket.create_connection(("127.0.0.1", link.port))
    first.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    first.close()
    pump(link, lambda: not link.up)
    assert link.counters.disconnects == 1 and not link.connected
    assert link.send(b"x") is False
    second = socket.create_connection(("127.0.0.1", link.port))
    pump(link, lambda: link.connected)
    assert not link.up
    second.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    assert link.counters.connects == 2 and events.count("UP") == 2
    data = link.tick(2000, X)
    second.settimeout(2.0)
    (msg,) = decode_all(second.recv(4096))
    assert msg.get_type() == "ODOMETRY" and msg.time_usec == 2000 and len(data) == 245
    second.close()


def test_a_second_connection_to_a_held_link_is_refused_and_logged_with_its_address_while_the_first_flies_on(
        tcp_link):
    link, events = tcp_link
    first = socket.create_connection(("127.0.0.1", link.port))
    first.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    intruder = socket.create_connection(("127.0.0.1", link.port))
    intruder.sendall(heartbeat_frame() + controls_frame(1000, [-1.0] * 4))  # minimum thrust, as in the attack
    pump(link, lambda: link.counters.refused == 1)
    intruder.settimeout(2.0)
    with contextlib.suppress(ConnectionResetError):  # closed with its bytes unread: a reset
        assert intruder.recv(4096) == b""  # closed at once
    where = f"127.0.0.1:{intruder.getsockname()[1]}"
    assert any(f"refused a second controller from {where}" in e for e in events)
    link.expect(1000)
    first.sendall(controls_frame(1000, [0.5, 0.5, 0.5, 0.5]))
    pump(link, lambda: link.answered)
    assert link.controls[:4] == (0.5, 0.5, 0.5, 0.5) and link.counters.connects == 1
    link.tick(2000, X)
    first.settimeout(2.0)
    assert [m.get_type() for m in decode_all(first.recv(4096))] == ["ODOMETRY"]  # the first keeps flying
    intruder.close()
    first.close()


def test_a_reconnect_storm_is_refused_and_named_in_one_log_line_per_5_s():
    clock = [0.0]
    events: list[str] = []
    link = HilLink(4, TcpListen("127.0.0.1", free_port()), name="vehicle 4", log=events.append,
                   clock=lambda: clock[0])
    link.open()
    try:
        holder = socket.create_connection(("127.0.0.1", link.port))
        holder.sendall(heartbeat_frame(4))
        pump(link, lambda: link.up)
        for k in range(21):  # every 100 ms of the test clock
            storm = socket.create_connection(("127.0.0.1", link.port))
            pump(link, lambda k=k: link.counters.refused == k + 1)
            storm.close()
            clock[0] += 0.1 if k < 19 else 5.0
        refusals = [e for e in events if "refused a second controller" in e]
        assert len(refusals) == 2 and "20 refused since the last report (a reconnect storm)" in refusals[1]
        assert link.up and link.counters.disconnects == 0
        holder.close()
    finally:
        link.close()


def test_a_controller_declared_dead_is_replaced_by_a_new_connection_and_the_log_says_so(tcp_link):
    link, events = tcp_link
    hung = socket.create_connection(("127.0.0.1", link.port))
    hung.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    link.release("dropped at t=1.000 s: no answer within 2 s")
    fresh = socket.create_connection(("127.0.0.1", link.port))
    pump(link, lambda: link.counters.connects == 2)
    assert link.counters.refused == 0
    assert any("declared dead (dropped at t=1.000 s" in e and "replaced by a new connection from" in e for e in events)
    fresh.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    hung.close()
    fresh.close()


def test_a_udp_link_replies_to_the_sender_of_the_heartbeat_and_ignores_strangers():
    link = HilLink(2, Udp("127.0.0.1", free_port(), bind=True))
    link.open()
    try:
        ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ctrl.connect(("127.0.0.1", link.port))
        stranger.connect(("127.0.0.1", link.port))
        ctrl.send(heartbeat_frame(2))
        pump(link, lambda: link.up)
        stranger.send(heartbeat_frame(2))  # the controller is live: its address is not taken
        pump(link, lambda: link.counters.refused == 1)
        link.expect(3000)
        stranger.send(controls_frame(3000, [0.9], sysid=2))
        ctrl.send(os.urandom(50))
        ctrl.send(controls_frame(3000, [0.5], sysid=2))
        pump(link, lambda: link.answered)
        assert link.controls[0] == 0.5 and link.counters.before_heartbeat == 1
        assert link.counters.malformed >= 1
        link.tick(3000, X, [0.0, 0.0, 0.0], sensor=True, gps=True, state=True)
        ctrl.settimeout(2.0)
        kinds = [m.get_type() for m in decode_all(ctrl.recv(4096))]
        assert kinds == ["HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION", "ODOMETRY"]
        ctrl.close()
        stranger.close()
    finally:
        link.close()


def test_a_second_link_on_a_taken_port_fails_to_open_with_an_os_error(tcp_link):
    link, _ = tcp_link
    other = HilLink(1, TcpListen("127.0.0.1", link.port))
    with pytest.raises(OSError):
        other.open()
    assert other.sockets == []


# -- a shared connection (a heli-fcs hosting several vehicles) ---------------------------------------
@pytest.fixture
def shared_pair():
    """Links of vehicles 3 and 5, each with its port; 5 may ride on 3's connection."""
    events = []
    links = {}
    for sid in (3, 5):
        links[sid] = HilLink(sid, TcpListen("127.0.0.1", free_port()), name=f"vehicle {sid}", log=events.append,
                             on_up=lambda lk: events.append(f"UP {lk.system_id}"), peers=links)
        links[sid].open()
    yield links[3], links[5], events
    for link in links.values():
        link.close()


def pump_all(links, until, timeout: float = 2.0) -> None:
    import select

    end = time.monotonic() + timeout
    while not until() and time.monotonic() < end:
        owners = {s: link for link in links for s in link.sockets}
        ready, _, _ = select.select(list(owners), [], [], 0.02)
        for s in ready:
            owners[s].on_readable(s)


def receive_frames(sock: socket.socket, count: int) -> list:
    reader, frames = FrameReader(LinkCounters()), []
    sock.settimeout(2.0)
    while len(frames) < count:
        frames += reader.feed(sock.recv(65536))
    return frames


def test_a_heartbeat_of_another_vehicle_on_a_connection_makes_its_link_ride_on_it(shared_pair):
    owner, rider, events = shared_pair
    client = socket.create_connection(("127.0.0.1", owner.port))
    client.sendall(heartbeat_frame(3) + heartbeat_frame(5))
    pump_all([owner, rider], lambda: owner.up and rider.up)
    assert rider.carrier is owner and owner.riders == {5: rider}
    assert rider.connected and events.count("UP 3") == events.count("UP 5") == 1
    assert "vehicle 5: controller connected on vehicle 3's connection (shared)" in events
    # the tick of both leaves in one write, each frame named by its vehicle's component id
    for link in (owner, rider):
        link.cork()
    for link, t_us in ((owner, 1000), (rider, 1000)):
        link.expect(t_us)
        link.tick(t_us, X)
    for link in (owner, rider):
        link.uncork()
    frames = receive_frames(client, 2)
    assert [(msgid, sysid, compid) for msgid, sysid, compid, _ in frames] == [(331, 250, 3), (331, 250, 5)]
    # each answer goes to the link of its system id
    client.sendall(controls_frame(1000, [0.5], sysid=5) + controls_frame(1000, [0.25], sysid=3))
    pump_all([owner, rider], lambda: owner.answered and rider.answered)
    assert (owner.controls[0], rider.controls[0]) == (0.25, 0.5)
    assert owner.counters.wrong_sysid == rider.counters.wrong_sysid == 0
    client.close()
    pump_all([owner, rider], lambda: not owner.up and not rider.up)
    assert rider.carrier is None and not rider.connected and rider.counters.disconnects == 1
    assert rider.mav.srcComponent == owner.mav.srcComponent == 1


def test_a_vehicle_with_a_connection_of_its_own_is_not_taken_by_anothers_heartbeat(shared_pair):
    owner, rider, _ = shared_pair
    own = socket.create_connection(("127.0.0.1", rider.port))
    own.sendall(heartbeat_frame(5))
    pump_all([owner, rider], lambda: rider.up)
    client = socket.create_connection(("127.0.0.1", owner.port))
    client.sendall(heartbeat_frame(5) + heartbeat_frame(3))
    pump_all([owner, rider], lambda: owner.up)
    pump_all([owner, rider], lambda: owner.counters.wrong_sysid == 1)
    assert rider.carrier is None and owner.riders == {} and owner.counters.wrong_sysid == 1
    own.close()
    client.close()


def test_a_rider_whose_controller_connects_on_its_own_port_leaves_the_shared_connection(shared_pair):
    owner, rider, events = shared_pair
    client = socket.create_connection(("127.0.0.1", owner.port))
    client.sendall(heartbeat_frame(3) + heartbeat_frame(5))
    pump_all([owner, rider], lambda: rider.up)
    refused = socket.create_connection(("127.0.0.1", rider.port))  # while the shared connection flies it: refused
    pump_all([owner, rider], lambda: rider.counters.refused == 1)
    assert rider.carrier is owner and rider.up
    refused.close()
    rider.release("timed out")  # the world declares its controller dead: now a connection of its own may take it
    own = socket.create_connection(("127.0.0.1", rider.port))
    pump_all([owner, rider], lambda: rider.carrier is None)
    assert owner.riders == {} and not rider.up and "vehicle 5: controller moved to a connection of its own" in events
    own.sendall(heartbeat_frame(5))
    pump_all([owner, rider], lambda: rider.up)
    rider.tick(2000, X)
    ((msgid, _, compid, _),) = receive_frames(own, 1)
    assert (msgid, compid) == (331, 1) and owner.up
    own.close()
    client.close()


# -- what the link carries (MAV_CMD_SET_MESSAGE_INTERVAL) ------------------------------------------------
def interval_frame(msg_id: float, interval_us: float, sysid: int = 1, target: int = 250) -> bytes:
    mav = mavlink.MAVLink(None, sysid, 1)
    return mav.command_long_encode(target, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                                   0, 0, 0, 0, 0).pack(mav)


def tick_types(link: HilLink, client: socket.socket, t_us: int) -> list[str]:
    """The message types of one exchange at ``t_us`` with every optional message due."""
    data = link.tick(t_us, X, [0.0, 0.0, 0.0], sensor=True, gps=True, state=True)
    got = []
    while len(b"".join(got)) < len(data):
        got.append(client.recv(65536))
    return [msg.get_type() for msg in decode_all(b"".join(got))]


def answers(client: socket.socket, count: int) -> list:
    parser, out = mavlink.MAVLink(None), []
    client.settimeout(2.0)
    while len(out) < count:
        out += parser.parse_buffer(client.recv(65536)) or []
    return out


def test_a_controller_turns_the_sensor_messages_off_and_on_with_set_message_interval_and_gets_an_ack_each(tcp_link):
    link, events = tcp_link
    client = socket.create_connection(("127.0.0.1", link.port))
    client.sendall(heartbeat_frame())
    pump(link, lambda: link.up)
    assert tick_types(link, client, 0) == ["HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION", "ODOMETRY"]
    client.sendall(interval_frame(107, -1) + interval_frame(115, -1))
    pump(link, lambda: link.counters.commands == 2)
    acks = answers(client, 2)
    assert [(a.get_type(), a.command, a.result, a.target_system) for a in acks] == [
        ("COMMAND_ACK", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED, 1)] * 2
    assert tick_types(link, client, 1000) == ["HIL_GPS", "ODOMETRY"]
    assert not link.sends(107) and link.sends(113)
    client.sendall(interval_frame(107, 0))
    pump(link, lambda: link.counters.commands == 3)
    assert answers(client, 1)[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert tick_types(link, client, 2000) == ["HIL_SENSOR", "HIL_GPS", "ODOMETRY"]
    assert "vehicle 1: HIL_SENSOR off at the controller's request" in events
    assert "vehicle 1: HIL_SENSOR on at the controller's request" in events
    client.close()


@pytest.mark.parametrize(("msg_id", "interval_us", "why"), [
    (331, -1, "HIL: only messages 107, 113, 115 can be set"),  # ODOMETRY is the lockstep message
    (107, 5000, "HIL: HIL_SENSOR interval must be -1 or 0"),
    (113.5, -1, "HIL: only messages 107, 113, 115 can be set"),
    (math.nan, -1, "HIL: only messages 107, 113, 115 can be set"),
    (115, math.inf, "HIL: HIL_STATE_QUATERNION interval must be -1 or 0"),
])
def test_a_request_the_link_cannot_serve_is_denied_with_a_statustext_saying_why(tcp_link, msg_id, interval_us, why):
    link, _ = tcp_link
    client = socket.create_connection(("127.0.0.1", link.port))
    client.sendall(heartbeat_frame() + interval_frame(msg_id, interval_us))
    pump(link, lambda: link.counters.commands == 1)
    text, ack = answers(client, 2)
    assert text.get_type() == "STATUSTEXT" and text.text == why
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_DENIED)
    assert link.off == set() and link.counters.commands_refused == 1
    client.close()


def test_another_command_is_unsupported_and_one_for_another_system_or_before_the_heartbeat_is_ignored(tcp_link):
    link, _ = tcp_link
    client = socket.create_connection(("127.0.0.1", link.port))
    client.sendall(interval_frame(107, -1))  # before the HEARTBEAT
    pump(link, lambda: link.counters.ignored == 1)
    mav = mavlink.MAVLink(None, 1, 1)
    arm = mav.command_long_encode(250, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    client.sendall(heartbeat_frame() + interval_frame(107, -1, target=7) + arm)
    pump(link, lambda: link.counters.commands == 1)
    text, ack = answers(client, 2)
    assert text.text == "HIL link: command 400 not supported"
    assert (ack.command, ack.result) == (400, mavlink.MAV_RESULT_UNSUPPORTED)
    assert link.counters.ignored == 2 and link.off == set()
    client.close()


def test_a_new_connection_starts_with_every_message_on_again(tcp_link):
    link, _ = tcp_link
    first = socket.create_connection(("127.0.0.1", link.port))
    first.sendall(heartbeat_frame() + interval_frame(107, -1) + interval_frame(113, -1))
    pump(link, lambda: link.counters.commands == 2)
    assert link.off == {107, 113}
    first.close()
    second = socket.create_connection(("127.0.0.1", link.port))
    second.sendall(heartbeat_frame())
    pump(link, lambda: link.counters.connects == 2 and link.up)
    assert link.off == set()
    assert tick_types(link, second, 0) == ["HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION", "ODOMETRY"]
    second.close()


def test_a_rider_turns_off_its_own_messages_only(shared_pair):
    owner, rider, _ = shared_pair
    client = socket.create_connection(("127.0.0.1", owner.port))
    client.sendall(heartbeat_frame(3) + heartbeat_frame(5) + interval_frame(107, -1, sysid=5))
    pump_all([owner, rider], lambda: rider.counters.commands == 1)
    assert rider.off == {107} and owner.off == set()
    ((msgid, _, compid, _),) = receive_frames(client, 1)
    assert (msgid, compid) == (mavlink.MAVLINK_MSG_ID_COMMAND_ACK, 5)
    client.close()
