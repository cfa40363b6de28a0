"""The flight controller's end of the HIL link (contract: :mod:`heliform.hil`).

The world is the server (PX4 convention): the controller connects to TCP ``host:port`` (or
sends to a UDP port, or opens a serial line: :mod:`heliform.serial_port`), sends a HEARTBEAT
first, then receives ``ODOMETRY`` stamped with the simulated time and answers each with
``HIL_ACTUATOR_CONTROLS`` for the same ``time_usec``.
Malformed or unexpected bytes are counted and dropped; nothing raised here stops the loop.

Frames are split by :class:`heliform.mavframe.FrameReader` and the two messages of the
contract are decoded and encoded by :mod:`heliform.hil` (about 5 us per exchange instead of
pymavlink's 70 us). Other messages of the world (``HIL_SENSOR``, ``HIL_GPS``,
``HIL_STATE_QUATERNION``) are counted by id and not decoded: the controller flies on
``ODOMETRY`` only.
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from heliform.airframe import Airframe
from heliform.hil import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    MSG_ODOMETRY,
    decode_odometry,
    encode_actuator_controls,
    inputs_to_controls,
)
from heliform.kinematics import quaternion_to_euler
from heliform.mavframe import FrameReader, pack_message
from heliform.serial_port import SerialEndpoint, SerialPort, parse_serial_endpoint

__all__ = ["PlantLink", "PlantSample", "plant_link_from_endpoint"]


@dataclass
class PlantSample:
    """One state from the world: ``t_us`` simulated microseconds, ``x (12,)`` [p, v, euler, omega_b]."""

    t_us: int
    x: np.ndarray


@dataclass
class LinkCounters:
    """What the link has seen."""

    samples: int = 0
    rx_frames: int = 0
    malformed: int = 0  # runs of bytes that are no valid frame
    garbage_bytes: int = 0
    bad_crc: int = 0
    unknown_id: int = 0
    rejected: int = 0  # well-formed ODOMETRY with bad content (NaN state, wrong frame, bad quaternion)
    stale: int = 0  # ODOMETRY not later than the last state of this connection (t = 0 starts a new run)
    other: int = 0  # well-formed messages of other kinds (HIL_SENSOR, HIL_GPS, ...)
    reconnects: int = 0
    tx_dropped: int = 0
    by_type: dict = field(default_factory=dict)  # msgid -> count of the other kinds


class PlantLink:
    """Client end of one vehicle's HIL link.

    Parameters
    ----------
    host, port : str, int
        The world's address for this vehicle.
    transport : str
        ``"tcp"``, ``"udp"`` or ``"serial"``.
    system_id : int
        This vehicle's MAVLink system id.
    airframe : Airframe
        For the actuator scaling.
    serial : SerialEndpoint, optional
        The line, for ``transport = "serial"`` (``host`` and ``port`` are then unused).
    """

    def __init__(self, host: str, port: int, transport: str, system_id: int, airframe: Airframe,
                 serial: SerialEndpoint | None = None) -> None:
        if transport not in ("tcp", "udp", "serial"):
            raise ValueError(f"transport = {transport!r}: expected 'tcp', 'udp' or 'serial'")
        if (transport == "serial") != (serial is not None):
            raise ValueError("a serial plant link needs its endpoint (and only a serial link has one)")
        self.address = (host, port)
        self.serial = serial
        self.transport = transport
        self.system_id = system_id
        self.airframe = airframe
        self.sock: socket.socket | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.counters = LinkCounters()
        self._reader = FrameReader(self.counters)
        self.last_t_us = -1
        self.last_rx_wall = 0.0
        self._heartbeat_wall = 0.0

    # -- connection ------------------------------------------------------------------------
    @property
    def up(self) -> bool:
        """Connected and a state received within the last 2 wall seconds."""
        return self.sock is not None and time.monotonic() - self.last_rx_wall < 2.0

    def connect(self, deadline_s: float = 30.0) -> bool:
        """(Re)connect, retrying until ``deadline_s`` wall seconds have passed; send a HEARTBEAT."""
        end = time.monotonic() + deadline_s
        while True:
            try:
                if self.transport == "serial":
                    sock = SerialPort(self.serial)
                elif self.transport == "tcp":
                    sock = socket.create_connection(self.address, timeout=1.0)
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                else:
                    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    sock.connect(self.address)
                if self.transport != "serial":
                    sock.setblocking(False)
                self.close()
                self.sock = sock
                self._reader.reset()
                self.last_t_us = -1  # a new connection: the world may start its clock again
                self.counters.reconnects += 1
                self.send_heartbeat()
                return True
            except OSError:
                if time.monotonic() >= end:
                    return False
                time.sleep(0.05)

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else -1

    def _send(self, data: bytes) -> None:
        if self.sock is None:
            return
        try:
            self.sock.send(data) if self.transport == "udp" else self.sock.sendall(data)
        except (BlockingIOError, InterruptedError):
            # the world is not reading (down or stalled: it names us); the packet is dropped
            self.counters.tx_dropped += 1
        except OSError:
            self.close()

    def send_heartbeat(self) -> None:
        msg = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
        )
        self._send(pack_message(self.mav, msg))
        self._heartbeat_wall = time.monotonic()

    def keep_alive(self) -> None:
        """While no state arrives, repeat the HEARTBEAT once a second.

        Over TCP the first one is enough (the connection tells the world who is there); a serial
        line or a UDP port has no connection, and a HEARTBEAT sent before the world opened its
        end (pyserial flushes a port's input when it opens it) would otherwise be the only one.
        """
        if self.sock is None or self.transport == "tcp":
            return
        now = time.monotonic()
        if now - self.last_rx_wall > 1.0 and now - self._heartbeat_wall >= 1.0:
            self.send_heartbeat()

    # -- traffic ---------------------------------------------------------------------------
    def receive(self) -> list[PlantSample]:
        """Read what has arrived (one ``recv``; UDP: every queued datagram); return the valid states in order."""
        sock = self.sock
        if sock is None:
            return []
        udp = self.transport == "udp"
        frames = []
        while True:
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.close()
                break
            if not data:
                if not udp:
                    self.close()
                break
            frames += self._reader.feed(data, datagram=udp)
            if not udp:
                break
        out = []
        c = self.counters
        for msgid, _sysid, payload in frames:
            if msgid != MSG_ODOMETRY:
                c.other += 1
                c.by_type[msgid] = c.by_type.get(msgid, 0) + 1
                continue
            sample = self._state(payload)
            if sample is None:
                c.rejected += 1
                continue
            if sample.t_us <= self.last_t_us and sample.t_us != 0:
                c.stale += 1  # not after the last state: answered already, or from the past
                continue
            c.samples += 1
            self.last_t_us = sample.t_us
            out.append(sample)
        if out:
            self.last_rx_wall = time.monotonic()
        return out

    @staticmethod
    def _state(payload: bytes) -> PlantSample | None:
        decoded = decode_odometry(payload)
        if decoded is None:
            return None
        t_us, (x, y, z, qw, qx, qy, qz, vx, vy, vz, p, q, r) = decoded
        if not math.isfinite(x + y + z + qw + qx + qy + qz + vx + vy + vz + p + q + r):
            return None
        try:
            phi, theta, psi = quaternion_to_euler(qw, qx, qy, qz)
        except ValueError:
            return None
        return PlantSample(t_us, np.array([x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]))

    def send_controls(self, t_us: int, u: np.ndarray, armed: bool) -> None:
        """Answer the state of ``t_us`` with inputs ``u = [T_M, T_T, a, b]`` (zeros if disarmed)."""
        if armed:
            controls = inputs_to_controls(u, self.airframe)
            mode = MAV_MODE_FLAG_SAFETY_ARMED
        else:
            controls, mode = (0.0, 0.0, 0.0, 0.0), 0
        self._send(encode_actuator_controls(self.mav, t_us, controls, mode))


def plant_link_from_endpoint(text: str, system_id: int, airframe: Airframe) -> PlantLink:
    """A plant link from ``--plant``: ``tcp:HOST:PORT``, ``udp:HOST:PORT`` or ``serial:DEVICE:BAUD``.

    Raises
    ------
    ValueError
        The text names no valid endpoint (the message says which part is wrong).
    """
    kind, _, rest = text.partition(":")
    if kind == "serial":
        return PlantLink("", 0, "serial", system_id, airframe, parse_serial_endpoint(text))
    if kind in ("tcp", "udp"):
        host, sep, port = rest.rpartition(":")
        if sep and host and port.isdigit() and 1 <= int(port) <= 65535:
            return PlantLink(host, int(port), kind, system_id, airframe)
    raise ValueError(f"--plant {text!r}: expected tcp:HOST:PORT, udp:HOST:PORT or serial:DEVICE:BAUD")
