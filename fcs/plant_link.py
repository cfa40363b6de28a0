"""The flight controller's end of the HIL link (contract: :mod:`heliform.hil`).

The world is the server (PX4 convention): the controller connects to TCP ``host:port`` (or
sends to a UDP port), sends a HEARTBEAT first, then receives ``ODOMETRY`` stamped with the
simulated time and answers each with ``HIL_ACTUATOR_CONTROLS`` for the same ``time_usec``.
Malformed or unexpected bytes are counted and dropped; nothing raised here stops the loop.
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
    HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
    MAV_MODE_FLAG_SAFETY_ARMED,
    inputs_to_controls,
)
from heliform.kinematics import quaternion_to_euler

__all__ = ["PlantLink", "PlantSample"]


@dataclass
class PlantSample:
    """One state from the world: ``t_us`` simulated microseconds, ``x (12,)`` [p, v, euler, omega_b]."""

    t_us: int
    x: np.ndarray


@dataclass
class LinkCounters:
    """What the link has seen."""

    samples: int = 0
    malformed: int = 0
    rejected: int = 0  # well-formed messages with bad content (NaN state, time going back)
    other: int = 0  # well-formed messages of other kinds (HIL_SENSOR, HIL_GPS, ...)
    reconnects: int = 0
    tx_dropped: int = 0
    by_type: dict = field(default_factory=dict)


class PlantLink:
    """Client end of one vehicle's HIL link.

    Parameters
    ----------
    host, port : str, int
        The world's address for this vehicle.
    transport : str
        ``"tcp"`` or ``"udp"``.
    system_id : int
        This vehicle's MAVLink system id.
    airframe : Airframe
        For the actuator scaling.
    """

    def __init__(self, host: str, port: int, transport: str, system_id: int, airframe: Airframe) -> None:
        self.address = (host, port)
        self.transport = transport
        self.system_id = system_id
        self.airframe = airframe
        self.sock: socket.socket | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.counters = LinkCounters()
        self.last_t_us = -1
        self.last_rx_wall = 0.0
        self._controls = [0.0] * 16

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
                if self.transport == "tcp":
                    sock = socket.create_connection(self.address, timeout=1.0)
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                else:
                    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    sock.connect(self.address)
                sock.setblocking(False)
                self.close()
                self.sock = sock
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
            self.sock.sendall(data) if self.transport == "tcp" else self.sock.send(data)
        except (BlockingIOError, InterruptedError):
            # the world is not reading (down or stalled: it names us); the packet is dropped
            self.counters.tx_dropped += 1
        except OSError:
            self.close()

    def send_heartbeat(self) -> None:
        msg = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
        )
        self._send(msg.pack(self.mav))

    # -- traffic ---------------------------------------------------------------------------
    def receive(self) -> list[PlantSample]:
        """Read what has arrived; return the valid states in order (possibly none)."""
        if self.sock is None:
            return []
        chunks = []
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.close()
                break
            if not data:
                if self.transport == "tcp":
                    self.close()
                break
            chunks.append(data)
            if self.transport == "udp":
                continue
        if not chunks:
            return []
        try:
            messages = self.mav.parse_buffer(b"".join(chunks)) or []
        except Exception:  # pymavlink raises on some malformed frames even in robust mode
            self.counters.malformed += 1
            messages = []
        out = []
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counters.malformed += 1
                continue
            if kind != "ODOMETRY":
                self.counters.other += 1
                self.counters.by_type[kind] = self.counters.by_type.get(kind, 0) + 1
                continue
            sample = self._state(msg)
            if sample is None:
                self.counters.rejected += 1
                continue
            self.counters.samples += 1
            self.last_t_us = sample.t_us
            self.last_rx_wall = time.monotonic()
            out.append(sample)
        return out

    @staticmethod
    def _state(msg) -> PlantSample | None:
        values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, *msg.q, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(v) for v in values):
            return None
        try:
            phi, theta, psi = quaternion_to_euler(*msg.q)
        except ValueError:
            return None
        x = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, phi, theta, psi,
                      msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
        return PlantSample(int(msg.time_usec), x)

    def send_controls(self, t_us: int, u: np.ndarray, armed: bool) -> None:
        """Answer the state of ``t_us`` with inputs ``u = [T_M, T_T, a, b]`` (zeros if disarmed)."""
        controls = self._controls
        if armed:
            controls[0:4] = inputs_to_controls(u, self.airframe)
        else:
            controls[0:4] = (0.0, 0.0, 0.0, 0.0)
        mode = MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        msg = mavlink.MAVLink_hil_actuator_controls_message(t_us, controls, mode, HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
        self._send(msg.pack(self.mav))
