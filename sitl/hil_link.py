"""The MAVLink HIL link of one vehicle: the world's server end (contract: :mod:`heliform.hil`).

PX4's convention: the simulator is the server, the flight controller the client; the controller
sends a ``HEARTBEAT`` first and the link counts as *up* once the world has seen one.

- TCP (default): listen on ``host:port``, accept one controller; a new connection replaces the
  old one (the controller may reconnect).
- UDP: bind ``host:port`` and reply to the last sender of a valid frame.
- serial (``serial:DEVICE:BAUD``, hardware in the loop): open the port; the byte stream is
  handled like a TCP connection that exists from the start (:mod:`heliform.serial_port`).

World -> controller (:meth:`HilLink.tick`, one ``send`` per exchange): ``HIL_SENSOR``,
``HIL_GPS`` and ``HIL_STATE_QUATERNION`` when due, then ``ODOMETRY`` (every exchange, last, so a
controller that steps on ``ODOMETRY`` has the sensors of the same instant). All stamped with
``time_usec`` = simulated time (us). Frames: positions and velocities NED, attitude the body (FRD)
-> NED quaternion ``(w, x, y, z)``, rates and sensors body FRD.

Controller -> world: ``HIL_ACTUATOR_CONTROLS`` (decoded with the generated class's own
``struct`` layout and CRC extra), ``HEARTBEAT``, and ``COMMAND_LONG``
``MAV_CMD_SET_MESSAGE_INTERVAL`` to turn ``HIL_SENSOR``, ``HIL_GPS`` or ``HIL_STATE_QUATERNION``
off (-1) or on again (0) on this link (:data:`heliform.hil.OPTIONAL_MESSAGES`; every
``COMMAND_LONG`` gets a ``COMMAND_ACK``, a refusal a ``STATUSTEXT`` too). Anything else is
counted and ignored.

A shared connection (a heli-fcs hosting several vehicles, :mod:`fcs.host`): a ``HEARTBEAT``
from another participant's system id on a link's TCP connection (or serial line) makes that
participant's link ride on it, if it has no connection of its own. From then on the frames of
every link on the connection carry the vehicle's system id as their component id (the world
is system 250, and its component 1 on an unshared link), frames from that system id go to its
link, and :meth:`HilLink.cork` / :meth:`HilLink.uncork` send a tick's messages for all of them
in one write. The connection's loss takes its riders down with it; a rider's controller that
connects on its own port takes the link back to a connection of its own.

Bytes in are split into frames by :class:`heliform.mavframe.FrameReader`: a frame counts only
with a valid CRC; malformed bytes, bad CRCs, unknown ids and non-finite controls are counted in
:class:`LinkCounters` and dropped; no exception leaves the link.

Every message of the link is packed with the generated class's own ``struct`` layout and CRC
extra (:func:`heliform.mavframe.encode_frame`: about 3 us instead of pymavlink's 25 us,
byte-identical, tests compare). Every frame advances the link's sequence number.
"""

from __future__ import annotations

import contextlib
import math
import socket
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from heliform.hil import (
    MSG_COMMAND_LONG,
    MSG_HIL_ACTUATOR_CONTROLS,
    OPTIONAL_MESSAGES,
    decode_actuator_controls,
    decode_command_long,
    encode_odometry,
)
from heliform.kinematics import euler_to_quaternion, rotation
from heliform.mavframe import FrameReader, encode_frame, pack_message
from heliform.protocol import WORLD_COMPONENT_ID, WORLD_SYSTEM_ID
from heliform.serial_port import SerialEndpoint, SerialPort

__all__ = [
    "MAG_NED_GAUSS",
    "WORLD_COMPONENT_ID",
    "WORLD_SYSTEM_ID",
    "HilLink",
    "Home",
    "LinkCounters",
    "encode_hil_gps",
    "encode_hil_sensor",
    "encode_hil_state_quaternion",
    "isa_pressure_hpa",
    "ned_to_geodetic",
    "specific_force_body",
]

#: System and component id of the world on every link (HIL and GCS).
#: The fixed earth magnetic field, gauss, NED (about that of the default home, Zurich).
MAG_NED_GAUSS = (0.21523, 0.00771, 0.42741)
#: Sphere radius of the flat-earth conversion, m (WGS-84 equatorial radius).
EARTH_RADIUS_M = 6378137.0
#: HIL_SENSOR fields_updated: accel 0x7, gyro 0x38, mag 0x1C0, abs pressure 0x200,
#: pressure altitude 0x800, temperature 0x1000.
HIL_SENSOR_FIELDS = 0x7 | 0x38 | 0x1C0 | 0x200 | 0x800 | 0x1000

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
_SENSOR = mavlink.MAVLink_hil_sensor_message
_GPS = mavlink.MAVLink_hil_gps_message
_STATE = mavlink.MAVLink_hil_state_quaternion_message
_MAX_BACKLOG = 1 << 20  # bytes queued for a slow TCP reader before new data is dropped


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the NED frame (the fleet's ``[gcs]`` home fields).

    Attributes
    ----------
    lat_deg, lon_deg : float
        WGS-84 latitude and longitude of ``p_ned = 0``, degrees.
    alt_m : float
        Altitude above mean sea level of ``p_ned = 0``, m (``z_ned = 0`` is the ground).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0


@dataclass
class LinkCounters:
    """What a link received and sent, and what it dropped (all counts).

    ``malformed`` counts runs of discarded bytes between good frames (``garbage_bytes`` their
    length); a bad frame may be counted again when bytes before it are still incomplete.
    """

    rx_bytes: int = 0
    rx_frames: int = 0
    malformed: int = 0
    garbage_bytes: int = 0
    bad_crc: int = 0
    unknown_id: int = 0
    ignored: int = 0
    heartbeats: int = 0
    controls: int = 0
    stale: int = 0
    duplicate: int = 0
    nan_controls: int = 0
    before_heartbeat: int = 0
    wrong_sysid: int = 0
    commands: int = 0
    commands_refused: int = 0
    tx_frames: int = 0
    tx_bytes: int = 0
    tx_dropped: int = 0
    connects: int = 0
    disconnects: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return asdict(self)


def _int(value: float, lo: int, hi: int) -> int:
    """Round and clamp to an integer field; a non-finite value becomes 0."""
    if not math.isfinite(value):
        return 0
    return int(min(hi, max(lo, round(value))))


def specific_force_body(x: Sequence[float], a_ned: Sequence[float], g: float, out33: np.ndarray
                        ) -> tuple[float, float, float]:
    """What an accelerometer reads: ``R^T (a_ned - g e3)``, m/s^2, body FRD.

    Parameters
    ----------
    x : (12,) float
        State; the attitude ``x[6:9]`` is used.
    a_ned : (3,) float
        True acceleration, m/s^2, NED (zero for a vehicle resting on the ground).
    g : float
        Gravity, m/s^2.
    out33 : (3, 3) float
        Scratch, written with R (body -> NED).
    """
    rotation(x[6], x[7], x[8], out33)
    R = out33.tolist()
    ax, ay, az = a_ned[0], a_ned[1], a_ned[2] - g
    return (
        R[0][0] * ax + R[1][0] * ay + R[2][0] * az,
        R[0][1] * ax + R[1][1] * ay + R[2][1] * az,
        R[0][2] * ax + R[1][2] * ay + R[2][2] * az,
    )


def isa_pressure_hpa(altitude_m: float) -> float:
    """Static pressure of the ISA troposphere at an altitude above mean sea level, hPa."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_m) ** 5.25588


def ned_to_geodetic(north_m: float, east_m: float, down_m: float, home: Home) -> tuple[float, float, float]:
    """Flat-earth conversion of a NED position to ``(lat deg, lon deg, alt m MSL)`` around ``home``."""
    lat = home.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_m - down_m


def encode_hil_sensor(mav: mavlink.MAVLink, t_us: int, x: Sequence[float], a_ned: Sequence[float],
                      home: Home, g: float, scratch33: np.ndarray) -> bytes:
    """``HIL_SENSOR``: accelerometer (specific force), gyro, magnetometer, barometer; body FRD.

    Parameters
    ----------
    a_ned : (3,) float
        True acceleration, m/s^2, NED.
    home : Home
        ``home.alt_m - z`` is the pressure altitude, m.
    g : float
        Gravity, m/s^2.
    scratch33 : (3, 3) float
        Scratch for the rotation.
    """
    f = specific_force_body(x, a_ned, g, scratch33)
    R = scratch33.tolist()
    mn, me, md = MAG_NED_GAUSS
    mag = [R[0][k] * mn + R[1][k] * me + R[2][k] * md for k in range(3)]
    h = home.alt_m - x[2]
    payload = _SENSOR.unpacker.pack(
        t_us, f[0], f[1], f[2], x[9], x[10], x[11], mag[0], mag[1], mag[2],
        isa_pressure_hpa(h), 0.0, h, 15.0 - 0.0065 * h, HIL_SENSOR_FIELDS, 0,
    )
    return encode_frame(mav, _SENSOR.id, _SENSOR.crc_extra, payload)


def encode_hil_gps(mav: mavlink.MAVLink, t_us: int, x: Sequence[float], home: Home) -> bytes:
    """``HIL_GPS``: 3D fix, lat/lon 1e-7 deg, alt mm MSL, NED velocity cm/s (flat earth)."""
    lat, lon, alt = ned_to_geodetic(x[0], x[1], x[2], home)
    vn, ve, vd = 100.0 * x[3], 100.0 * x[4], 100.0 * x[5]
    cog = math.degrees(math.atan2(ve, vn)) % 360.0 if math.isfinite(vn + ve) else 0.0
    # wire order: time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type, satellites, id, yaw
    payload = _GPS.unpacker.pack(
        t_us, _int(lat * 1e7, -(2**31), 2**31 - 1), _int(lon * 1e7, -(2**31), 2**31 - 1),
        _int(alt * 1000.0, -(2**31), 2**31 - 1), 100, 100, _int(math.hypot(vn, ve), 0, 65534),
        _int(vn, -32768, 32767), _int(ve, -32768, 32767), _int(vd, -32768, 32767),
        _int(100.0 * cog, 0, 35999), 3, 10, 0, 0,
    )
    return encode_frame(mav, _GPS.id, _GPS.crc_extra, payload)


def encode_hil_state_quaternion(mav: mavlink.MAVLink, t_us: int, x: Sequence[float], a_ned: Sequence[float],
                                home: Home, g: float, scratch33: np.ndarray) -> bytes:
    """``HIL_STATE_QUATERNION``: PX4-style ground truth (attitude, rates, lat/lon/alt, cm/s, mG)."""
    q = euler_to_quaternion(x[6], x[7], x[8])
    lat, lon, alt = ned_to_geodetic(x[0], x[1], x[2], home)
    f = specific_force_body(x, a_ned, g, scratch33)
    speed = 100.0 * math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
    mg = 1000.0 / g
    payload = _STATE.unpacker.pack(
        t_us, *q, x[9], x[10], x[11],
        _int(lat * 1e7, -(2**31), 2**31 - 1), _int(lon * 1e7, -(2**31), 2**31 - 1),
        _int(alt * 1000.0, -(2**31), 2**31 - 1),
        _int(100.0 * x[3], -32768, 32767), _int(100.0 * x[4], -32768, 32767), _int(100.0 * x[5], -32768, 32767),
        _int(speed, 0, 65535), _int(speed, 0, 65535),
        _int(f[0] * mg, -32768, 32767), _int(f[1] * mg, -32768, 32767), _int(f[2] * mg, -32768, 32767),
    )
    return encode_frame(mav, _STATE.id, _STATE.crc_extra, payload)


# -- the link ---------------------------------------------------------------------------------------
class HilLink:
    """The world's end of one vehicle's (or the leader's) HIL link.

    Parameters
    ----------
    system_id : int
        MAVLink system id of the controller on this link (1..n, or the leader's).
    host : str
        Address to listen on (``Fleet.world_host``).
    port : int
        Port (``Fleet.plant_port(system_id)``).
    transport : {"tcp", "udp"}
    home : Home
        Geodetic origin for ``HIL_GPS`` / ``HIL_STATE_QUATERNION`` and the barometer.
    g : float
        Gravity, m/s^2 (for the accelerometer).
    name : str, optional
        For messages, e.g. ``"vehicle 3"``.
    on_change : callable, optional
        ``on_change()``: the set of sockets to read changed.
    on_up : callable, optional
        ``on_up(link)``: a first HEARTBEAT arrived on a new connection (or from a new UDP peer).
    log : callable, optional
        ``log(text)`` for connection events.
    serial : SerialEndpoint, optional
        The line of a serial link.
    resolve : callable, optional
        ``resolve(system_id) -> HilLink or None``: another participant's link, which may ride
        on this link's connection (see the module docstring). None: no shared connections.

    Attributes
    ----------
    up : bool
        A controller is connected and has sent a HEARTBEAT.
    answered : bool
        A ``HIL_ACTUATOR_CONTROLS`` for :attr:`expect_us` arrived (lockstep).
    controls : tuple of 16 float
        The last accepted controls (all zero before the first).
    controls_us : int
        Their ``time_usec`` (-1 before the first).
    controls_finite : bool
        The first four channels of :attr:`controls` are finite.
    counters : LinkCounters
    sockets : list of socket
        What to read (listener and connection, or the UDP socket).
    carrier : HilLink or None
        The link whose connection this one rides on (shared connection).
    riders : dict of int to HilLink
        The links riding on this link's connection, by system id.
    off : set of int
        The optional messages the controller turned off (message ids); empty on a new connection.
    """

    def __init__(
        self,
        system_id: int,
        host: str,
        port: int,
        transport: str = "tcp",
        *,
        home: Home | None = None,
        g: float = 9.81,
        name: str | None = None,
        on_change: Callable[[], None] | None = None,
        on_up: Callable[[HilLink], None] | None = None,
        log: Callable[[str], None] | None = None,
        serial: SerialEndpoint | None = None,
        resolve: Callable[[int], HilLink | None] | None = None,
    ) -> None:
        if transport not in ("tcp", "udp", "serial"):
            raise ValueError(f"transport = {transport!r}: expected 'tcp', 'udp' or 'serial'")
        if (transport == "serial") != (serial is not None):
            raise ValueError("a serial link needs its endpoint (and only a serial link has one)")
        self.serial = serial
        self.system_id = int(system_id)
        self.host = host
        self.port = int(port)
        self.transport = transport
        self.home = home or Home()
        self.g = float(g)
        self.name = name or f"system {system_id}"
        self._on_change = on_change or (lambda: None)
        self._on_up = on_up or (lambda link: None)
        self._log = log or (lambda text: None)
        self._resolve = resolve or (lambda system_id: None)
        self.carrier: HilLink | None = None
        self.riders: dict[int, HilLink] = {}
        self._corked: bytearray | None = None
        self.counters = LinkCounters()
        self.mav = mavlink.MAVLink(None, WORLD_SYSTEM_ID, WORLD_COMPONENT_ID)
        self._reader = FrameReader(self.counters)
        self._scratch = np.zeros((3, 3))
        self.sockets: list[socket.socket] = []
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._peer: tuple | None = None
        self._backlog = bytearray()
        self._warned_sysid = False
        self.up = False
        self.expect_us: int | None = None
        self.answered = False
        self.controls: tuple[float, ...] = (0.0,) * 16
        self.controls_us = -1
        self.controls_finite = True
        self.off: set[int] = set()

    # -- sockets ---------------------------------------------------------------------------------
    def open(self) -> None:
        """Bind (and for TCP listen); raises OSError if the port is taken."""
        if self.transport == "serial":
            self._conn = SerialPort(self.serial)
            self._reader.reset()
            self.sockets = [self._conn]
            self._on_change()
            self._log(f"{self.name}: serial link open on {self.serial}")
            return
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        if self.transport == "tcp":
            s = socket.socket(family, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((self.host, self.port))
                s.listen(4)
            except OSError:
                s.close()
                raise
            s.setblocking(False)
            self._listener = s
        else:
            s = socket.socket(family, socket.SOCK_DGRAM)
            try:
                s.bind((self.host, self.port))
            except OSError:
                s.close()
                raise
            s.setblocking(False)
            self._udp = s
        self.sockets = [s]
        self._on_change()

    def close(self) -> None:
        """Close every socket of the link (its riders are let go, down)."""
        if self.carrier is not None:
            self.carrier.riders.pop(self.system_id, None)
            self.carrier = None
        for rider in self.riders.values():
            rider.carrier, rider.up = None, False
        self.riders = {}
        for s in (self._conn, self._listener, self._udp):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self._conn = self._listener = self._udp = None
        self.sockets = []
        self.up = False

    @property
    def connected(self) -> bool:
        """A TCP connection exists or a UDP peer is known (HEARTBEAT or not), or the link rides on
        another's connection."""
        return self._conn is not None or self._peer is not None or self.carrier is not None

    def _drop_connection(self, why: str) -> None:
        if self._conn is None:
            return
        with contextlib.suppress(OSError):
            self._conn.close()
        self._conn = None
        self._backlog = bytearray()
        was_up = self.up
        self.up = False
        self.counters.disconnects += 1
        self.sockets = [self._listener] if self._listener is not None else []
        self._on_change()
        self._log(f"{self.name}: controller {why}" + ("" if was_up else " (before its HEARTBEAT)"))
        for rider in self.riders.values():
            rider._detach(f"{why} (it shared {self.name}'s connection)")
        self.riders = {}
        self.mav.srcComponent = WORLD_COMPONENT_ID

    def _detach(self, why: str) -> None:
        """Stop riding on the carrier's connection (it was lost, or this link got its own)."""
        self.carrier = None
        self.mav.srcComponent = WORLD_COMPONENT_ID
        was_up, self.up = self.up, False
        self.counters.disconnects += 1
        self._log(f"{self.name}: controller {why}" + ("" if was_up else " (before its HEARTBEAT)"))

    def _adopt(self, system_id: int) -> HilLink | None:
        """Let another participant's link ride on this link's connection (its HEARTBEAT came here)."""
        link = self._resolve(system_id)
        if link is None or link is self or link.connected:
            return None
        link.carrier = self
        link.off = set()
        self.riders[system_id] = link
        link.mav.srcComponent = link.system_id  # from now on the frames on the connection say whose they are
        self.mav.srcComponent = self.system_id
        link.counters.connects += 1
        self._log(f"{link.name}: controller connected on {self.name}'s connection (shared)")
        return link

    def on_readable(self, sock: socket.socket) -> None:
        """Handle a readable socket of this link (accept, receive, parse); never raises."""
        try:
            if sock is self._listener:
                self._accept()
            elif sock is self._conn:
                try:
                    data = sock.recv(65536)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError as exc:
                    self._drop_connection(f"connection lost ({exc.strerror or exc})")
                    return
                if not data:
                    self._drop_connection("disconnected")
                    return
                self.counters.rx_bytes += len(data)
                self._handle(self._reader.feed(data), None)
            elif sock is self._udp:
                for _ in range(64):
                    try:
                        data, addr = sock.recvfrom(65536)
                    except (BlockingIOError, InterruptedError):
                        return
                    except OSError:  # e.g. ICMP port unreachable of an earlier send
                        continue
                    self.counters.rx_bytes += len(data)
                    self._handle(self._reader.feed(data, datagram=True), addr)
        except Exception as exc:
            self.counters.malformed += 1
            self._log(f"{self.name}: dropped input after an internal error: {exc!r}")

    def _accept(self) -> None:
        try:
            conn, addr = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self._conn is not None:
            self._drop_connection("replaced by a new connection")
        if self.carrier is not None:
            self.carrier.riders.pop(self.system_id, None)
            self._detach("moved to a connection of its own")
        self._conn = conn
        self._reader.reset()
        self.off = set()
        self.counters.connects += 1
        self.sockets = [self._listener, conn]
        self._on_change()
        self._log(f"{self.name}: controller connected from {addr[0]}:{addr[1]}")

    def _handle(self, frames: list[tuple[int, int, int, bytes]], addr: tuple | None) -> None:
        for msgid, sysid, _compid, payload in frames:
            if sysid != self.system_id and addr is None:  # a rider's frame, on a shared connection?
                rider = self.riders.get(sysid)
                if rider is None and msgid == MSG_HEARTBEAT:
                    rider = self._adopt(sysid)
                if rider is not None:
                    rider._frame(msgid, sysid, payload, None)
                    continue
            self._frame(msgid, sysid, payload, addr)

    def _frame(self, msgid: int, sysid: int, payload: bytes, addr: tuple | None) -> None:
        c = self.counters
        if msgid == MSG_HIL_ACTUATOR_CONTROLS:
            if not self.up or (addr is not None and addr != self._peer):
                c.before_heartbeat += 1
                return
            if sysid != self.system_id:
                self._wrong_sysid(sysid)
            t_us, controls, _mode, _flags = decode_actuator_controls(payload)
            self._accept_controls(t_us, controls)
        elif msgid == MSG_HEARTBEAT:
            c.heartbeats += 1
            if sysid != self.system_id:
                self._wrong_sysid(sysid)
            if addr is not None and addr != self._peer:
                if self._peer is not None:
                    self._log(f"{self.name}: controller now at {addr[0]}:{addr[1]}")
                self._peer = addr
                self.up = False
                self.off = set()
                c.connects += 1
            if not self.up:
                self.up = True
                self._on_up(self)
        elif msgid == MSG_COMMAND_LONG and self.up and (addr is None or addr == self._peer):
            self._command(payload)
        else:
            c.ignored += 1

    def _command(self, payload: bytes) -> None:
        """A ``COMMAND_LONG`` from the controller: answered with a ``COMMAND_ACK`` (a refusal with a
        ``STATUSTEXT`` first, saying why); one for another system is ignored."""
        command, params, target_system, _target_component = decode_command_long(payload)
        if target_system not in (0, WORLD_SYSTEM_ID):
            self.counters.ignored += 1
            return
        self.counters.commands += 1
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, reason = self._set_interval(params[0], params[1])
        else:
            result, reason = mavlink.MAV_RESULT_UNSUPPORTED, f"HIL link: command {command} not supported"
        if reason:
            self.counters.commands_refused += 1
            self.statustext(mavlink.MAV_SEVERITY_WARNING, reason)
        ack = self.mav.command_ack_encode(command, result, 0, 0, self.system_id, 0)
        self.send(pack_message(self.mav, ack))

    def _set_interval(self, msg_id: float, interval_us: float) -> tuple[int, str]:
        """Turn an optional message off (-1) or on (0) on this link: (MAV_RESULT, reason of a refusal)."""
        name = OPTIONAL_MESSAGES.get(int(msg_id)) if math.isfinite(msg_id) and msg_id == int(msg_id) else None
        if name is None:
            return mavlink.MAV_RESULT_DENIED, "HIL: only messages 107, 113, 115 can be set"
        if interval_us not in (-1.0, 0.0):
            return mavlink.MAV_RESULT_DENIED, f"HIL: {name} interval must be -1 or 0"
        off = interval_us == -1.0
        if off != (int(msg_id) in self.off):
            (self.off.add if off else self.off.discard)(int(msg_id))
            self._log(f"{self.name}: {name} {'off' if off else 'on'} at the controller's request")
        return mavlink.MAV_RESULT_ACCEPTED, ""

    def sends(self, msg_id: int) -> bool:
        """The controller has not turned ``msg_id`` (an optional message) off."""
        return msg_id not in self.off

    def _accept_controls(self, t_us: int, controls: tuple[float, ...]) -> None:
        c = self.counters
        if self.expect_us is not None:
            if t_us != self.expect_us:
                c.stale += 1
                return
            if self.answered:
                c.duplicate += 1
                return
            self.answered = True
        c.controls += 1
        finite = math.isfinite(controls[0] + controls[1] + controls[2] + controls[3])
        if not finite:
            c.nan_controls += 1
        self.controls = controls
        self.controls_us = t_us
        self.controls_finite = finite

    def _wrong_sysid(self, sysid: int) -> None:
        self.counters.wrong_sysid += 1
        if not self._warned_sysid:
            self._warned_sysid = True
            self._log(f"{self.name}: the controller on this link says it is system {sysid}")

    # -- sending ---------------------------------------------------------------------------------
    def expect(self, t_us: int | None) -> None:
        """Await ``HIL_ACTUATOR_CONTROLS`` for ``t_us`` (lockstep); None accepts any (realtime)."""
        self.expect_us = t_us
        self.answered = False

    @property
    def has_backlog(self) -> bool:
        """Bytes wait for a slow TCP reader (on the connection this link uses)."""
        return bool((self.carrier or self)._backlog)

    def flush(self) -> None:
        """Send what waits in the backlog, as far as the socket takes it."""
        if self.carrier is not None:
            self.carrier.flush()
            return
        if self._backlog and self._conn is not None:
            try:
                sent = self._conn.send(self._backlog)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._drop_connection(f"connection lost ({exc.strerror or exc})")
                return
            del self._backlog[:sent]

    def send(self, data: bytes, frames: int = 1) -> bool:
        """Send bytes to the controller; False when there is none (or they were dropped).

        Parameters
        ----------
        data : bytes
            Whole MAVLink frames.
        frames : int
            How many frames ``data`` holds (for the counters).
        """
        c = self.counters
        if self.transport == "udp":
            if self._peer is None or self._udp is None:
                return False
            try:
                self._udp.sendto(data, self._peer)
            except OSError:
                c.tx_dropped += frames
                return False
        else:
            owner = self.carrier or self
            if owner._conn is None:
                return False
            if owner._corked is not None:
                owner._corked += data
            elif not owner._write(data):
                c.tx_dropped += frames
                return False
        c.tx_frames += frames
        c.tx_bytes += len(data)
        return True

    def _write(self, data: bytes) -> bool:
        """Write to this link's connection, queueing what the socket does not take; False: dropped."""
        conn = self._conn
        if conn is None:
            return False
        if self._backlog:
            self.flush()
        if self._backlog:
            if len(self._backlog) > _MAX_BACKLOG:
                return False
            self._backlog += data
            return True
        try:
            sent = conn.send(data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self._drop_connection(f"connection lost ({exc.strerror or exc})")
            return False
        if sent < len(data):
            self._backlog += data[sent:]
        return True

    def cork(self) -> None:
        """Hold what is sent on this link's connection until :meth:`uncork` (one write for a tick).

        Only a shared connection is held: on a link's own, a tick is one write already."""
        owner = self.carrier or self
        if owner._corked is None and owner.riders:
            owner._corked = bytearray()

    def uncork(self) -> None:
        """Write what :meth:`cork` held (nothing if another link of the connection did already)."""
        owner = self.carrier or self
        data, owner._corked = owner._corked, None
        if data and not owner._write(bytes(data)):
            owner.counters.tx_dropped += 1

    def tick(self, t_us: int, x: Sequence[float], a_ned: Sequence[float] | None = None, *,
             sensor: bool = False, gps: bool = False, state: bool = False) -> bytes:
        """Send one exchange's messages for simulated time ``t_us``; return the bytes sent.

        Parameters
        ----------
        t_us : int
            Simulated time, us (``time_usec`` of every message).
        x : (12,) float
            The vehicle's state.
        a_ned : (3,) float, optional
            True acceleration, m/s^2, NED; needed for ``sensor`` and ``state``.
        sensor, gps, state : bool
            Also send ``HIL_SENSOR``, ``HIL_GPS``, ``HIL_STATE_QUATERNION`` (before ``ODOMETRY``),
            unless the controller turned them off (:attr:`off`).
        """
        mav = self.mav
        off = self.off
        if off:
            sensor = sensor and MSG_HIL_SENSOR not in off
            gps = gps and MSG_HIL_GPS not in off
            state = state and MSG_HIL_STATE_QUATERNION not in off
        if not (sensor or gps or state):
            data = encode_odometry(mav, t_us, x)
            self.send(data)
            return data
        parts = []
        if sensor:
            parts.append(encode_hil_sensor(mav, t_us, x, a_ned, self.home, self.g, self._scratch))
        if gps:
            parts.append(encode_hil_gps(mav, t_us, x, self.home))
        if state:
            parts.append(encode_hil_state_quaternion(mav, t_us, x, a_ned, self.home, self.g, self._scratch))
        parts.append(encode_odometry(mav, t_us, x))
        data = parts[0] if len(parts) == 1 else b"".join(parts)
        self.send(data, len(parts))
        return data

    def statustext(self, severity: int, text: str) -> bytes:
        """Send a ``STATUSTEXT`` (text cut to 50 characters); return its bytes."""
        data = pack_message(self.mav, self.mav.statustext_encode(severity, text[:50].encode("ascii", "replace")))
        self.send(data)
        return data
