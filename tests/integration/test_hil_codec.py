"""The HIL link's own framing (heliform.link.frames, heliform.hil): the bytes pymavlink would send."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcs.plant_link import PlantLink, share_connection
from heliform.airframe import load_airframe
from heliform.hil import (
    MAV_FRAME_LOCAL_NED,
    decode_actuator_controls,
    decode_odometry,
    encode_actuator_controls,
    encode_odometry,
)
from heliform.kinematics import euler_to_quaternion, quaternion_to_euler
from heliform.link.counters import LinkCounters
from heliform.link.endpoints import TcpConnect
from heliform.link.frames import FrameReader
from sitl.hil_messages import Home, encode_hil_gps, encode_hil_sensor, encode_hil_state_quaternion

X = [1.0, -2.0, -10.0, 0.5, -0.25, 0.125, 0.04, -0.02, 1.2, 0.01, 0.02, -0.03]
HOME = Home()


def parse(data: bytes) -> list:
    return mavlink.MAVLink(None).parse_buffer(data) or []


def test_actuator_controls_are_byte_identical_to_pymavlinks_packing_with_advancing_sequence_numbers():
    ours, theirs = mavlink.MAVLink(None, 3, 1), mavlink.MAVLink(None, 3, 1)
    for k, (t_us, controls, mode) in enumerate([(0, (0.0, 0.0, 0.0, 0.0), 0),
                                                (2000, (0.41, -0.2, 0.05, -1.0), 128),
                                                (123_456_789_000, (1.0, 1.0, -1.0, 1e-9), 128)]):
        fast = encode_actuator_controls(ours, t_us, controls, mode)
        ref = theirs.hil_actuator_controls_encode(t_us, [*controls] + [0.0] * 12, mode, 1).pack(theirs)
        theirs.seq += 1
        assert fast == ref
        assert fast[4] == k


def test_actuator_controls_decode_back_to_their_float32_channels_mode_and_flags():
    frame = encode_actuator_controls(mavlink.MAVLink(None, 1, 1), 5_000, (0.4, -0.25, 0.0, 0.0), 128)
    (msgid, sysid, _, payload), = FrameReader(LinkCounters()).feed(frame)
    t_us, controls, mode, flags = decode_actuator_controls(payload)
    assert (msgid, sysid, t_us, mode, flags) == (93, 1, 5_000, 128, 1)
    assert controls[:4] == (pytest.approx(0.4), -0.25, 0.0, 0.0) and len(controls) == 16


def test_odometry_decodes_to_the_float32_state_and_the_body_to_ned_quaternion():
    frame = encode_odometry(mavlink.MAVLink(None, 250, 1), 42_000, X)
    (_, _, _, payload), = FrameReader(LinkCounters()).feed(frame)
    t_us, (x, y, z, qw, qx, qy, qz, vx, vy, vz, p, q, r) = decode_odometry(payload)
    assert t_us == 42_000
    want = [X[i] for i in (0, 1, 2, 3, 4, 5, 9, 10, 11)]
    np.testing.assert_array_equal(np.float32([x, y, z, vx, vy, vz, p, q, r]), np.float32(want))
    np.testing.assert_allclose(quaternion_to_euler(qw, qx, qy, qz), X[6:9], atol=1e-6)


def test_an_odometry_in_another_frame_than_local_ned_is_not_the_contracts_and_decodes_to_none():
    mav = mavlink.MAVLink(None, 250, 1)
    q = euler_to_quaternion(*X[6:9])
    nan_cov = [math.nan] + [0.0] * 20
    body_frame = mav.odometry_encode(1, 8, 8, *X[0:3], q, *X[3:6], *X[9:12], nan_cov, nan_cov, 0, 0, 100).pack(mav)
    (_, _, _, payload), = FrameReader(LinkCounters()).feed(body_frame)
    assert decode_odometry(payload) is None
    local = mav.odometry_encode(1, MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED, *X[0:3], q, *X[3:6], *X[9:12],
                                nan_cov, nan_cov, 0, 0, 100).pack(mav)
    (_, _, _, payload), = FrameReader(LinkCounters()).feed(local)
    assert decode_odometry(payload)[0] == 1


@pytest.mark.parametrize("kind", ["sensor", "gps", "state"])
def test_the_sensor_messages_are_byte_identical_to_pymavlinks_packing(kind):
    ours, theirs = mavlink.MAVLink(None, 250, 1), mavlink.MAVLink(None, 250, 1)
    scratch = np.zeros((3, 3))
    a_ned = [0.3, -0.1, 0.2]
    if kind == "sensor":
        fast = encode_hil_sensor(ours, 7, X, a_ned, HOME, 9.81, scratch)
    elif kind == "gps":
        fast = encode_hil_gps(ours, 7, X, HOME)
    else:
        fast = encode_hil_state_quaternion(ours, 7, X, a_ned, HOME, 9.81, scratch)
    (msg,) = parse(fast)
    cls = type(msg)
    ref = cls(*(getattr(msg, name) for name in cls.fieldnames)).pack(theirs)
    assert fast == ref


# -- the flight controller's end over a real socket ------------------------------------------------------
@pytest.fixture
def linked():
    """A PlantLink connected over TCP loopback to a bare listening socket playing the world."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    link = PlantLink(TcpConnect("127.0.0.1", listener.getsockname()[1]), 1, load_airframe())
    assert link.connect(5.0)
    world, _ = listener.accept()
    world.settimeout(2.0)
    yield link, world
    link.close()
    world.close()
    listener.close()


def receive_all(link: PlantLink, seconds: float = 0.3) -> list:
    end = time.monotonic() + seconds
    out = []
    while time.monotonic() < end:
        out += link.receive()
        if out:
            break
        time.sleep(0.005)
    return out


def test_the_controller_end_takes_a_state_and_answers_with_its_time_and_scaled_inputs(linked):
    link, world = linked
    heartbeat = world.recv(4096)
    assert parse(heartbeat)[0].get_type() == "HEARTBEAT"
    world.sendall(encode_odometry(mavlink.MAVLink(None, 250, 1), 6_000, X))
    (sample,) = receive_all(link)
    assert sample.t_us == 6_000
    np.testing.assert_allclose(sample.x, X, atol=1e-6)
    airframe = load_airframe()
    link.send_controls(6_000, np.array([0.5 * airframe.T_M_max_N, 0.0, 0.0, 0.0]), armed=True)
    (msg,) = parse(world.recv(4096))
    assert msg.get_type() == "HIL_ACTUATOR_CONTROLS" and msg.time_usec == 6_000 and msg.mode == 128
    assert msg.controls[0] == pytest.approx(0.5)


def test_garbage_sensor_messages_and_a_nan_state_are_counted_and_only_good_states_come_out(linked):
    link, world = linked
    world.recv(4096)
    mav = mavlink.MAVLink(None, 250, 1)
    bad = list(X)
    bad[4] = math.nan
    world.sendall(bytes(range(1, 60)) + encode_hil_gps(mav, 1_000, X, HOME) + encode_odometry(mav, 1_000, bad)
                  + encode_odometry(mav, 2_000, X))
    samples = receive_all(link)
    c = link.counters
    assert [s.t_us for s in samples] == [2_000]
    assert (c.malformed, c.other, c.rejected, c.samples) == (1, 1, 1, 1)
    assert c.by_type == {mavlink.MAVLINK_MSG_ID_HIL_GPS: 1}


def commands_to_world(world: socket.socket, count: int) -> list:
    parser, out = mavlink.MAVLink(None), []
    while len(out) < count:
        out += [m for m in parser.parse_buffer(world.recv(65536)) or [] if m.get_type() == "COMMAND_LONG"]
    return out


def test_sensor_messages_arriving_make_the_controller_ask_the_world_to_stop_them_at_most_once_a_second(linked):
    link, world = linked
    world.recv(4096)  # the HEARTBEAT
    mav = mavlink.MAVLink(None, 250, 1)
    sensor = encode_hil_sensor(mav, 0, X, [0.0, 0.0, 0.0], HOME, 9.81, np.zeros((3, 3)))
    world.sendall(sensor + encode_odometry(mav, 0, X))
    assert [s.t_us for s in receive_all(link)] == [0]
    asked = commands_to_world(world, 3)
    assert [(m.command, m.param1, m.param2, m.target_system) for m in asked] == [
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1.0, 0) for msg_id in (107, 113, 115)]
    world.sendall(sensor + encode_odometry(mav, 1_000, X))
    receive_all(link)
    assert link.counters.off_requests == 1  # within the second: not again
    time.sleep(1.0)
    world.sendall(sensor + encode_odometry(mav, 2_000, X))
    receive_all(link)
    assert len(commands_to_world(world, 3)) == 3 and link.counters.off_requests == 2


def test_a_world_that_refuses_is_not_asked_again(linked):
    link, world = linked
    world.recv(4096)
    mav = mavlink.MAVLink(None, 250, 1)
    gps = encode_hil_gps(mav, 0, X, HOME)
    world.sendall(gps + encode_odometry(mav, 0, X))
    receive_all(link)
    commands_to_world(world, 3)
    refusal = mav.command_ack_encode(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 0)
    world.sendall(refusal.pack(mav) + encode_odometry(mav, 1_000, X))
    receive_all(link)
    assert link.counters.off_refused
    time.sleep(1.0)
    world.sendall(gps + encode_odometry(mav, 2_000, X))
    assert [s.t_us for s in receive_all(link)] == [2_000]
    assert link.counters.off_requests == 1


# -- several vehicles of one process on one connection (fcs.plant_link.share_connection) -----------------
def world_odometry(compid: int, t_us: int) -> bytes:
    return encode_odometry(mavlink.MAVLink(None, 250, compid), t_us, X)


def read_frames(sock: socket.socket, count: int) -> list:
    reader, frames = FrameReader(LinkCounters()), []
    while len(frames) < count:
        frames += reader.feed(sock.recv(65536))
    return frames


def test_the_links_of_one_process_share_one_connection_to_the_lowest_ids_port_and_split_by_component():
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    airframe = load_airframe()
    first = PlantLink(TcpConnect("127.0.0.1", listener.getsockname()[1]), 2, airframe)
    second = PlantLink(TcpConnect("127.0.0.1", 1), 7, airframe)  # its own port is never used
    conn = share_connection([second, first])
    try:
        assert conn.shared and conn.endpoint == first.endpoint
        assert second.connect(5.0) and first.connect(5.0)
        world, _ = listener.accept()
        world.settimeout(2.0)
        hello = read_frames(world, 2)
        assert [(msgid, sysid) for msgid, sysid, _, _ in hello] == [(0, 7), (0, 2)]
        # one write with both states: one read brings them; the other link's waits for it in its queue
        world.sendall(world_odometry(7, 4_000) + world_odometry(2, 4_000))
        (mine,) = receive_all(first)
        assert mine.t_us == 4_000 and second.readable(()) and not first.readable(())
        (theirs,) = second.receive()
        assert theirs.t_us == 4_000
        # the answers, corked, leave together, each with its vehicle's system id
        first.cork()
        second.cork()
        for link in (first, second):
            link.send_controls(4_000, np.zeros(4), armed=False)
        first.uncork()
        second.uncork()
        answers = read_frames(world, 2)
        assert [(msgid, sysid) for msgid, sysid, _, _ in answers] == [(93, 2), (93, 7)]
        assert [decode_actuator_controls(p)[0] for _, _, _, p in answers] == [4_000, 4_000]
        # a frame with the world's own component id goes to the first link (the lowest id)
        world.sendall(world_odometry(1, 6_000))
        assert [s.t_us for s in receive_all(second, 0.2)] == [] and [s.t_us for s in receive_all(first)] == [6_000]
        # the world closes the connection: both links are down; each joins the new one with its HEARTBEAT
        world.close()
        receive_all(first, 0.3)
        assert first.sock is None and second.sock is None
        assert first.connect(5.0)
        world, _ = listener.accept()
        world.settimeout(2.0)
        assert second.sock is None and first.sock is not None
        assert second.connect(5.0) and second.sock is first.sock
        assert [sysid for _, sysid, _, _ in read_frames(world, 2)] == [2, 7]
        assert first.counters.reconnects == second.counters.reconnects == 2
        world.close()
    finally:
        first.close()
        listener.close()
