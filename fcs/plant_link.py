"""The flight controller's end of the HIL link (contract: :mod:`heliform.hil`).

The world is the server (PX4 convention): the controller connects to TCP ``host:port`` (or
sends to a UDP port, or opens a serial line: :mod:`heliform.serial_port`), sends a HEARTBEAT
first, then receives ``ODOMETRY`` stamped with the simulated time and answers each with
``HIL_ACTUATOR_CONTROLS`` for the same ``time_usec``.
Malformed or unexpected bytes are counted and dropped; nothing raised here stops the loop.

Frames are split by :class:`heliform.mavframe.FrameReader` and the two messages of the
contract are decoded and encoded by :mod:`heliform.hil` (about 5 us per exchange instead of
pymavlink's 70 us). Other messages of the world are counted by id and not decoded: the
controller flies on ``ODOMETRY`` only. When ``HIL_SENSOR``, ``HIL_GPS`` or ``HIL_STATE_QUATERNION``
arrive, the link asks the world to stop sending them (``MAV_CMD_SET_MESSAGE_INTERVAL``, interval
-1; :data:`heliform.hil.OPTIONAL_MESSAGES`), again at most once a wall second while they keep
coming (a lost request on UDP, a new connection), and not again once the world refuses.

Each link sits on a :class:`PlantConnection`, its own by default. A process hosting several
vehicles (:mod:`fcs.host`) puts their TCP links on one (:func:`share_connection`): one socket,
one read per tick for all their states, one write for all their answers (:meth:`PlantLink.cork`).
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
    MSG_COMMAND_ACK,
    MSG_ODOMETRY,
    OPTIONAL_MESSAGES,
    decode_command_ack,
    decode_odometry,
    encode_actuator_controls,
    inputs_to_controls,
)
from heliform.kinematics import quaternion_to_euler
from heliform.mavframe import FrameReader, pack_message
from heliform.serial_port import SerialEndpoint, SerialPort, parse_serial_endpoint

__all__ = ["PlantConnection", "PlantLink", "PlantSample", "plant_link_from_endpoint", "share_connection"]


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
    off_requests: int = 0  # times the optional messages were asked off (heliform.hil.OPTIONAL_MESSAGES)
    off_refused: bool = False  # the world refused: not asked again
    reconnects: int = 0
    tx_dropped: int = 0
    by_type: dict = field(default_factory=dict)  # msgid -> count of the other kinds


class PlantConnection:
    """The socket under one vehicle's plant link, or under the links of several vehicles of one
    process (:func:`share_connection`): a TCP connection, a UDP socket or a serial line.

    Shared (TCP only), the world sends each frame with the vehicle's system id as its component
    id (:mod:`sitl.hil_link`); frames are split by it into one queue per link, and a frame
    with the world's own component id goes to the first link (the lowest system id: the one
    whose port the connection goes to). Malformed bytes are counted on that first link.

    Parameters
    ----------
    host, port : str, int
        The world's address for the (first) vehicle.
    transport : str
        ``"tcp"``, ``"udp"`` or ``"serial"``.
    serial : SerialEndpoint, optional
        The line, for ``transport = "serial"``.
    """

    def __init__(self, host: str, port: int, transport: str, serial: SerialEndpoint | None = None) -> None:
        self.address = (host, port)
        self.transport = transport
        self.serial = serial
        self.sock: socket.socket | None = None
        #: counts the connections made; a link is on the current one when its ``generation`` is this
        self.generation = 0
        self.links: list[PlantLink] = []
        self._reader: FrameReader | None = None
        self._queues: dict[int, list] = {}
        self._corked: list[bytes] | None = None

    @property
    def shared(self) -> bool:
        """Several links ride on this connection."""
        return len(self.links) > 1

    def attach(self, link: PlantLink) -> None:
        """Add a link (the first one's counters also count the connection's malformed bytes)."""
        if link.system_id in self._queues:
            raise ValueError(f"system {link.system_id} is on this plant connection already")
        self.links.append(link)
        self._queues[link.system_id] = []
        if self._reader is None:
            self._reader = FrameReader(link.counters)

    def open(self, deadline_s: float) -> bool:
        """(Re)connect, retrying until ``deadline_s`` wall seconds have passed."""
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
                self.generation += 1
                self._reader.reset()
                for queue in self._queues.values():
                    queue.clear()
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

    def frames(self, system_id: int) -> list:
        """What arrived for ``system_id``, that link's queue emptied. Read (one ``recv``; UDP: every
        queued datagram, split into the links' queues) only when nothing waits for it already:
        on a shared connection one read usually brings a tick's states for every link."""
        sock = self.sock
        if sock is not None and not self._queues[system_id]:
            udp = self.transport == "udp"
            got = []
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
                got += self._reader.feed(data, datagram=udp)
                if not udp:
                    break
            if got:
                self._split(got)
        queue = self._queues[system_id]
        out = queue[:]
        queue.clear()
        return out

    def _split(self, frames: list) -> None:
        queues = self._queues
        if len(queues) == 1:
            queues[self.links[0].system_id] += frames
            return
        first = queues[self.links[0].system_id]
        for frame in frames:
            queues.get(frame[2], first).append(frame)

    def pending(self, system_id: int) -> bool:
        """Frames for ``system_id`` wait in its queue (read with another link's)."""
        return bool(self._queues[system_id])

    def send(self, data: bytes) -> bool:
        """Write (or, corked, keep for :meth:`uncork`); False: dropped (the world is not reading)."""
        if self.sock is None:
            return True
        if self._corked is not None:
            self._corked.append(data)
            return True
        try:
            self.sock.send(data) if self.transport == "udp" else self.sock.sendall(data)
        except (BlockingIOError, InterruptedError):
            return False  # the world is not reading (down or stalled: it names us); the packet is dropped
        except OSError:
            self.close()
        return True

    def cork(self) -> None:
        """Keep what is sent until :meth:`uncork`: a tick's answers leave in one write. Only a shared
        connection keeps anything: on a link's own, its answer is one write already."""
        if self._corked is None and self.shared:
            self._corked = []

    def uncork(self) -> bool:
        """Write what :meth:`cork` kept; False: dropped."""
        parts, self._corked = self._corked, None
        return not parts or self.send(b"".join(parts))


def share_connection(links: list[PlantLink]) -> PlantConnection | None:
    """Put the TCP plant links of one process on one connection, to the port of the lowest system
    id (docs/world.md, "A shared connection"); None when fewer than two are TCP."""
    tcp = sorted((link for link in links if link.transport == "tcp"), key=lambda link: link.system_id)
    if len(tcp) < 2:
        return None
    host, port = tcp[0].address
    conn = PlantConnection(host, port, "tcp")
    for link in tcp:
        link.use(conn)
    return conn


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
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.counters = LinkCounters()
        self.connection = PlantConnection(host, port, transport, serial)
        self.connection.attach(self)
        self._generation = 0  # the connection's generation this link joined (sent its HEARTBEAT on)
        self.last_t_us = -1
        self.last_rx_wall = 0.0
        self._heartbeat_wall = 0.0
        self._off_request_wall = -math.inf

    def use(self, connection: PlantConnection) -> None:
        """Ride on ``connection`` (shared with other links of this process) instead of one's own."""
        if self.connection.sock is not None:
            raise RuntimeError(f"system {self.system_id}: the plant link is connected already")
        connection.attach(self)
        self.connection = connection
        self._generation = 0

    # -- connection ------------------------------------------------------------------------
    @property
    def sock(self) -> socket.socket | None:
        """The socket this link is on, or None (not connected, or not joined to a new connection)."""
        conn = self.connection
        return conn.sock if self._generation == conn.generation else None

    @property
    def up(self) -> bool:
        """Connected and a state received within the last 2 wall seconds."""
        return self.sock is not None and time.monotonic() - self.last_rx_wall < 2.0

    def connect(self, deadline_s: float = 30.0) -> bool:
        """(Re)connect, retrying until ``deadline_s`` wall seconds have passed; send a HEARTBEAT.

        On a shared connection that is up, join it (the HEARTBEAT tells the world this link rides on it)."""
        conn = self.connection
        if (conn.sock is None or not conn.shared) and not conn.open(deadline_s):
            return False
        self._generation = conn.generation
        self.last_t_us = -1  # a new connection: the world may start its clock again
        self.counters.reconnects += 1
        self.send_heartbeat()
        return True

    def close(self) -> None:
        """Close the connection (a shared one for every link on it)."""
        self.connection.close()

    def fileno(self) -> int:
        sock = self.sock
        return sock.fileno() if sock is not None else -1

    def readable(self, readable) -> bool:
        """Something to read for this link: its socket is in ``readable`` (what select returned),
        or frames for it were read with another link's."""
        sock = self.sock
        return sock is not None and (sock in readable or self.connection.pending(self.system_id))

    def _send(self, data: bytes) -> None:
        if self.sock is not None and not self.connection.send(data):
            self.counters.tx_dropped += 1

    def cork(self) -> None:
        """Keep this link's (and its connection's) sends until :meth:`uncork` (one write)."""
        self.connection.cork()

    def uncork(self) -> None:
        if not self.connection.uncork():
            self.counters.tx_dropped += 1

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
        if self.sock is None:
            return []
        frames = self.connection.frames(self.system_id)
        out = []
        c = self.counters
        for msgid, _sysid, _compid, payload in frames:
            if msgid != MSG_ODOMETRY:
                c.other += 1
                c.by_type[msgid] = c.by_type.get(msgid, 0) + 1
                if msgid in OPTIONAL_MESSAGES:
                    self._ask_optional_off()
                elif msgid == MSG_COMMAND_ACK:
                    self._on_ack(payload)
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

    def _ask_optional_off(self) -> None:
        """Ask the world to stop the optional messages on this link (at most once a wall second)."""
        now = time.monotonic()
        if self.counters.off_refused or now - self._off_request_wall < 1.0:
            return
        self._off_request_wall = now
        self.counters.off_requests += 1
        for msg_id in OPTIONAL_MESSAGES:
            msg = self.mav.command_long_encode(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, -1, 0, 0, 0, 0, 0)
            self._send(pack_message(self.mav, msg))

    def _on_ack(self, payload: bytes) -> None:
        command, result = decode_command_ack(payload)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and result != mavlink.MAV_RESULT_ACCEPTED:
            self.counters.off_refused = True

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
