"""The flight controller's end of the HIL link (contract: :mod:`heliform.hil`).

The world is the server (PX4 convention): the controller opens its endpoint
(:mod:`heliform.link.endpoints`: connects to TCP ``host:port``, sends to a UDP port, or opens a
serial line), sends a HEARTBEAT first, then receives ``ODOMETRY`` stamped with the simulated time
and answers each with ``HIL_ACTUATOR_CONTROLS`` for the same ``time_usec``.
Malformed or unexpected bytes are counted and dropped; nothing raised here stops the loop.

Frames are split by :class:`heliform.link.frames.FrameReader` and the two messages of the
contract are decoded and encoded by :mod:`heliform.hil` (about 5 us per exchange instead of
pymavlink's 70 us). Other messages of the world are counted by id and not decoded: the
controller flies on ``ODOMETRY`` unless an onboard estimator rides on the link (:attr:`PlantLink.sensing`,
:mod:`fcs.plant_sensing`: the ``ekf`` state source), which takes ``HIL_SENSOR`` and ``HIL_GPS`` and
whose estimate then replaces the ``ODOMETRY`` state of each sample (kept as its ``truth``). When
``HIL_SENSOR``, ``HIL_GPS`` (without an estimator) or ``HIL_STATE_QUATERNION`` arrive, the link asks
the world to stop sending them (``MAV_CMD_SET_MESSAGE_INTERVAL``, interval
-1; :data:`heliform.hil.OPTIONAL_MESSAGES`), again at most once a wall second while they keep
coming (a lost request on UDP, a new connection), and not again once the world refuses.

Each link sits on a :class:`PlantConnection`, its own by default. A process hosting several
vehicles (:mod:`fcs.host`) puts their TCP links on one (:func:`share_connection`): one socket,
one read per tick for all their states, one write for all their answers (:meth:`PlantLink.cork`,
:class:`heliform.link.shared.Cork`).
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcs.plant_sensing import PlantEstimator
from heliform.airframe import Airframe
from heliform.hil import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    MSG_COMMAND_ACK,
    MSG_HIL_GPS,
    MSG_HIL_SENSOR,
    MSG_ODOMETRY,
    OPTIONAL_MESSAGES,
    decode_command_ack,
    decode_odometry,
    encode_actuator_controls,
    inputs_to_controls,
)
from heliform.kinematics import quaternion_to_euler
from heliform.link.counters import LinkCounters
from heliform.link.endpoints import Endpoint, SerialEndpoint, parse_endpoint
from heliform.link.frames import FrameReader, pack_message
from heliform.link.shared import Cork, Riders

__all__ = ["PlantConnection", "PlantCounters", "PlantLink", "PlantSample", "plant_link_from_endpoint",
           "share_connection"]


@dataclass
class PlantSample:
    """One state from the world: ``t_us`` simulated microseconds, ``x (12,)`` [p, v, euler, omega_b].

    With an onboard estimator on the link (:attr:`PlantLink.sensing`) ``x`` is its estimate and
    ``truth`` the ``ODOMETRY`` state beside it; else ``truth`` is None (``x`` is the truth)."""

    t_us: int
    x: np.ndarray
    truth: np.ndarray | None = None


@dataclass
class PlantCounters(LinkCounters):
    """The link layer's counters and what the controller's end counts of the messages."""

    samples: int = 0
    rejected: int = 0  # well-formed ODOMETRY with bad content (NaN state, wrong frame, bad quaternion)
    stale: int = 0  # ODOMETRY not later than the last state of this connection (t = 0 starts a new run)
    other: int = 0  # well-formed messages of other kinds (HIL_SENSOR, HIL_GPS, ...)
    off_requests: int = 0  # times the optional messages were asked off (heliform.hil.OPTIONAL_MESSAGES)
    off_refused: bool = False  # the world refused: not asked again
    reconnects: int = 0
    tx_dropped: int = 0
    unestimated: int = 0  # states flown on ODOMETRY although an estimator rides on the link: it was not aligned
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
    endpoint : Endpoint
        The world's end for the (first) vehicle: :class:`~heliform.link.endpoints.TcpConnect`, a
        connected :class:`~heliform.link.endpoints.Udp` or a :class:`~heliform.link.endpoints.SerialEndpoint`.
    """

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self._datagram = endpoint.datagram
        self.sock: Any = None
        #: counts the connections made; a link is on the current one when its ``generation`` is this
        self.generation = 0
        self.links: list[PlantLink] = []
        self._reader: FrameReader | None = None
        self._queues: Riders[list] = Riders()
        self._cork = Cork()

    @property
    def shared(self) -> bool:
        """Several links ride on this connection."""
        return len(self.links) > 1

    def attach(self, link: PlantLink) -> None:
        """Add a link (the first one's counters also count the connection's malformed bytes)."""
        self._queues.adopt(link.system_id, [])
        self.links.append(link)
        if self._reader is None:
            self._reader = FrameReader(link.counters)

    def open(self, deadline_s: float) -> bool:
        """(Re)connect, retrying until ``deadline_s`` wall seconds have passed."""
        end = time.monotonic() + deadline_s
        while True:
            try:
                sock = self.endpoint.open()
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
            udp = self._datagram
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
                self._reader.counters.rx_bytes += len(data)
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
        held = self._cork.held
        if held is not None:
            held += data
            return True
        try:
            self.endpoint.send_all(self.sock, data)
        except (BlockingIOError, InterruptedError):
            return False  # the world is not reading (down or stalled: it names us); the packet is dropped
        except OSError:
            self.close()
        return True

    def cork(self) -> None:
        """Keep what is sent until :meth:`uncork`: a tick's answers leave in one write. Only a shared
        connection keeps anything: on a link's own, its answer is one write already."""
        if self.shared:
            self._cork.hold()

    def uncork(self) -> bool:
        """Write what :meth:`cork` kept; False: dropped."""
        data = self._cork.release()
        return not data or self.send(data)


def share_connection(links: list[PlantLink]) -> PlantConnection | None:
    """Put the TCP plant links of one process on one connection, to the port of the lowest system
    id (docs/world.md, "A shared connection"); None when fewer than two are TCP."""
    tcp = sorted((link for link in links if link.endpoint.shareable), key=lambda link: link.system_id)
    if len(tcp) < 2:
        return None
    conn = PlantConnection(tcp[0].endpoint)
    for link in tcp:
        link.use(conn)
    return conn


class PlantLink:
    """Client end of one vehicle's HIL link.

    Parameters
    ----------
    endpoint : Endpoint
        The world's end for this vehicle (:class:`PlantConnection`).
    system_id : int
        This vehicle's MAVLink system id.
    airframe : Airframe
        For the actuator scaling.
    """

    def __init__(self, endpoint: Endpoint, system_id: int, airframe: Airframe) -> None:
        self.endpoint = endpoint
        self.system_id = system_id
        self.airframe = airframe
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.counters = PlantCounters()
        self.connection = PlantConnection(endpoint)
        self.connection.attach(self)
        self._generation = 0  # the connection's generation this link joined (sent its HEARTBEAT on)
        self.last_t_us = -1
        self.last_rx_wall = 0.0
        self._heartbeat_wall = 0.0
        self._off_request_wall = -math.inf
        #: the onboard estimator fed from HIL_SENSOR / HIL_GPS (fcs.plant_sensing), or None: fly on ODOMETRY
        self.sensing: PlantEstimator | None = None

    @property
    def serial(self) -> SerialEndpoint | None:
        """The line of a serial link (for its budget), else None."""
        return self.endpoint if isinstance(self.endpoint, SerialEndpoint) else None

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

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Send a ``STATUSTEXT`` to the world (text cut to 50 characters), e.g. a
        :func:`heliform.hil.waiting_text` note."""
        self._send(pack_message(self.mav, mavlink.MAVLink_statustext_message(severity, text[:50].encode("ascii"))))

    def keep_alive(self) -> None:
        """While no state arrives, repeat the HEARTBEAT once a second.

        Over TCP the first one is enough (the connection tells the world who is there); a serial
        line or a UDP port has no connection, and a HEARTBEAT sent before the world opened its
        end (pyserial flushes a port's input when it opens it) would otherwise be the only one.
        """
        if self.sock is None or self.endpoint.has_connection:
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
        sensing = self.sensing
        for msgid, _sysid, _compid, payload in frames:
            if msgid != MSG_ODOMETRY:
                c.other += 1
                c.by_type[msgid] = c.by_type.get(msgid, 0) + 1
                if sensing is not None and sensing.on_frame(msgid, payload):
                    continue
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
            if sensing is not None:
                if sensing.aligned:
                    sensing.note_truth(sample.t_us, sample.x)
                    sample = PlantSample(sample.t_us, sensing.x_hat.copy(), sample.x)
                else:
                    c.unestimated += 1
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
            if self.sensing is not None and msg_id in (MSG_HIL_SENSOR, MSG_HIL_GPS):
                continue  # the estimator flies on them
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
    return PlantLink(parse_endpoint(text, option="--plant"), system_id, airframe)
