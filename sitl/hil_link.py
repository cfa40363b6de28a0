"""The MAVLink HIL link of one vehicle: the world's server end (contract: :mod:`heliform.hil`).

PX4's convention: the simulator is the server, the flight controller the client; the controller
sends a ``HEARTBEAT`` first and the link counts as *up* once the world has seen one.

The link serves one endpoint (:mod:`heliform.link.endpoints`):

- :class:`~heliform.link.endpoints.TcpListen` (default): accept one controller; it holds the link until it is
  closed or declared dead, a second one meanwhile is refused (:mod:`sitl.hil_hold`).
- :class:`~heliform.link.endpoints.Udp` (bound): reply to the sender of a valid HEARTBEAT (another address takes
  over only from a silent or dead controller, :mod:`sitl.hil_hold`).
- :class:`~heliform.link.endpoints.SerialEndpoint` (hardware in the loop): the byte stream is
  handled like a TCP connection that exists from the start.

World -> controller (:meth:`HilLink.tick`, one ``send`` per exchange): ``HIL_SENSOR``, ``HIL_GPS`` and
``HIL_STATE_QUATERNION`` when due (:mod:`sitl.hil_messages`), then ``ODOMETRY`` (every exchange, last, so a
controller that steps on ``ODOMETRY`` has the sensors of the same instant).

Controller -> world: ``HIL_ACTUATOR_CONTROLS`` (decoded with the generated class's own
``struct`` layout and CRC extra), ``HEARTBEAT``, and ``COMMAND_LONG``
``MAV_CMD_SET_MESSAGE_INTERVAL`` to turn ``HIL_SENSOR``, ``HIL_GPS`` or ``HIL_STATE_QUATERNION``
off (-1) or on again (0) on this link (:data:`heliform.hil.OPTIONAL_MESSAGES`; every
``COMMAND_LONG`` gets a ``COMMAND_ACK``, a refusal a ``STATUSTEXT`` too), and the ``STATUSTEXT``
saying whom its answer waits for (:func:`heliform.hil.waiting_text`, kept in
:attr:`HilLink.waiting_for`). Anything else is counted and ignored.

A shared connection (a heli-fcs hosting several vehicles, :mod:`fcs.host`; ``docs/world.md``, "A shared
connection"): a ``HEARTBEAT`` from another participant's system id on a link's TCP connection (or serial line)
makes that participant's link ride on it (:class:`heliform.link.shared.Riders`, found in the ``peers`` mapping the
world hands the link); frames then carry the vehicle's system id as their component id, and :meth:`HilLink.cork`
/ :meth:`HilLink.uncork` send a tick for all of them in one write (:class:`heliform.link.shared.Cork`).

Bytes in are split into frames by :class:`heliform.link.frames.FrameReader`: a frame counts only
with a valid CRC; malformed bytes, bad CRCs, unknown ids and non-finite controls are counted in
:class:`HilCounters` and dropped; no exception leaves the link. Every frame advances the link's
sequence number.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from heliform.hil import (
    MSG_COMMAND_LONG,
    MSG_HIL_ACTUATOR_CONTROLS,
    MSG_STATUSTEXT,
    OPTIONAL_MESSAGES,
    decode_actuator_controls,
    decode_command_long,
    encode_odometry,
    parse_waiting,
)
from heliform.link.endpoints import Endpoint
from heliform.link.frames import FrameReader, pack_message
from heliform.link.shared import Cork, Riders
from heliform.protocol import WORLD_COMPONENT_ID, WORLD_SYSTEM_ID
from sitl.hil_hold import UDP_SILENT_S, HilCounters, RefusalLog, held
from sitl.hil_messages import (
    MSG_HIL_GPS,
    MSG_HIL_SENSOR,
    MSG_HIL_STATE_QUATERNION,
    Home,
    encode_hil_gps,
    encode_hil_sensor,
    encode_hil_state_quaternion,
    specific_force_body,
)

__all__ = [
    "MSG_HIL_SENSOR",
    "MSG_HIL_STATE_QUATERNION",
    "WORLD_COMPONENT_ID",
    "WORLD_SYSTEM_ID",
    "HilCounters",
    "HilLink",
    "Home",
    "specific_force_body",
]

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
_MAX_BACKLOG = 1 << 20  # bytes queued for a slow TCP reader before new data is dropped


class HilLink:
    """The world's end of one vehicle's (or the leader's) HIL link.

    Parameters
    ----------
    system_id : int
        MAVLink system id of the controller on this link (1..n, or the leader's).
    endpoint : Endpoint
        What to serve: :class:`~heliform.link.endpoints.TcpListen`, a bound
        :class:`~heliform.link.endpoints.Udp` or a :class:`~heliform.link.endpoints.SerialEndpoint`.
    home : Home
        Geodetic origin for ``HIL_GPS`` / ``HIL_STATE_QUATERNION`` and the barometer.
    g : float
        Gravity, m/s^2 (for the accelerometer).
    name : str, optional
        For messages, e.g. ``"vehicle 3"``.
    on_change, on_up : callable, optional
        ``on_change()``: the set of sockets to read changed; ``on_up(link)``: a first HEARTBEAT arrived on a new
        connection (or from a new UDP peer).
    log : callable, optional
        ``log(text)`` for connection events.
    peers : mapping of int to HilLink, optional
        The other participants' links by system id, which may ride on this link's connection
        (read when a HEARTBEAT of another system id arrives). None: no shared connections.
    port : int, optional
        The port to name in messages (default: the endpoint's; a serial link has none).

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
    counters : HilCounters
    sockets : list of socket
        What to read (listener and connection, or the UDP socket).
    carrier : HilLink or None
        The link whose connection this one rides on (shared connection).
    riders : Riders of HilLink
        The links riding on this link's connection, by system id.
    off : set of int
        The optional messages the controller turned off (message ids); empty on a new connection.
    """

    def __init__(
        self,
        system_id: int,
        endpoint: Endpoint,
        *,
        home: Home | None = None,
        g: float = 9.81,
        name: str | None = None,
        on_change: Callable[[], None] | None = None,
        on_up: Callable[[HilLink], None] | None = None,
        log: Callable[[str], None] | None = None,
        peers: Mapping[int, HilLink] | None = None,
        port: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.endpoint = endpoint
        self.system_id = int(system_id)
        self.port = port if port is not None else getattr(endpoint, "port", None)
        self.home = home or Home()
        self.g = float(g)
        self.name = name or f"system {system_id}"
        self._on_change = on_change or (lambda: None)
        self._on_up = on_up or (lambda link: None)
        self._log = log or (lambda text: None)
        self._peers: Mapping[int, HilLink] = peers if peers is not None else {}
        self.carrier: HilLink | None = None
        self.riders: Riders[HilLink] = Riders()
        self._cork = Cork()
        self.counters = HilCounters()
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
        #: ``(senders, t_us)``: the controller said its answer to ``t_us`` waits for these senders'
        #: neighbour states (:func:`heliform.hil.waiting_text`); cleared at every :meth:`expect`
        self.waiting_for: tuple[tuple[int, ...], int] | None = None
        self._clock = clock
        self._where: str | None = None  # the holding controller's address, for messages
        self._heard_at = -1e18  # wall time of the last valid frame from the controller
        self.released: str | None = None  # why the world declared the controller dead (then it may be replaced)
        self._refusals = RefusalLog(self.name, self._log, clock)

    # -- sockets ---------------------------------------------------------------------------------
    def open(self) -> None:
        """Bind (and for TCP listen), or open the serial line; raises OSError (e.g. the port is taken)."""
        self._listener, sock = self.endpoint.serve()
        if sock is None:
            self.sockets = [self._listener]
        else:
            if self.endpoint.datagram:
                self._udp = sock
            else:  # a connection that exists from the start (a serial line)
                self._conn = sock
                self._reader.reset()
                self._log(f"{self.name}: {self.endpoint.kind} link open on {self.endpoint}")
            self.sockets = [sock]
        self._on_change()

    def close(self) -> None:
        """Close every socket of the link (its riders are let go, down)."""
        if self.carrier is not None:
            self.carrier.riders.leave(self.system_id)
            self.carrier = None
        for rider in self.riders.release():
            rider.carrier, rider.up = None, False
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
        self._where = None
        self._backlog = bytearray()
        was_up = self.up
        self.up = False
        self.counters.disconnects += 1
        self.sockets = [self._listener] if self._listener is not None else []
        self._on_change()
        self._log(f"{self.name}: controller {why}" + ("" if was_up else " (before its HEARTBEAT)"))
        for rider in self.riders.release():
            rider._detach(f"{why} (it shared {self.name}'s connection)")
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
        link = self._peers.get(system_id)
        if link is None or link is self or link.connected:
            return None
        link.carrier = self
        link.off = set()
        self.riders.adopt(system_id, link)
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
        accepted = self.endpoint.accept(self._listener)
        if accepted is None:
            return
        conn, where = accepted
        if self._held():
            self._refuse(where, close=conn)
            return
        if self._conn is not None:
            dead = f" declared dead ({self.released})" if self.released is not None and self.up else ""
            self._drop_connection(f"at {self._where}{dead} replaced by a new connection from {where}")
        if self.carrier is not None:
            self.carrier.riders.leave(self.system_id)
            self._detach("moved to a connection of its own")
        self._conn = conn
        self._where = where
        self.released = None
        self._reader.reset()
        self.off = set()
        self.counters.connects += 1
        self.sockets = [self._listener, conn]
        self._on_change()
        self._log(f"{self.name}: controller connected from {where}")

    def release(self, why: str) -> None:
        """The world declares the controller dead (``why``: it timed out): a new connection may take over.

        Hearing from the controller again (a valid frame) makes it live again."""
        if self.released is None:
            self.released = why
            self._log(f"{self.name}: controller declared dead ({why}); a new connection may take the link over")

    def _held(self) -> bool:
        """Whether a live controller holds the link (:func:`sitl.hil_hold.held`)."""
        return held(self.up, self.released, self.carrier is not None, self._conn)

    def _refuse(self, where: str, close: socket.socket | None = None) -> None:
        if close is not None:
            with contextlib.suppress(OSError):
                close.close()
        self.counters.refused += 1
        holder = self._where or (f"{self.carrier.name}'s connection" if self.carrier is not None else "?")
        self._refusals.refused(where, holder)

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
            self._heard()
            self._accept_controls(t_us, controls)
        elif msgid == MSG_HEARTBEAT:
            c.heartbeats += 1
            if sysid != self.system_id:
                self._wrong_sysid(sysid)
            if addr is not None and addr != self._peer:
                if self._peer is not None and held(self.up, self.released, True, None) \
                        and self._clock() - self._heard_at < UDP_SILENT_S:
                    self._refuse(f"{addr[0]}:{addr[1]}")
                    return
                if self._peer is not None:
                    self._log(f"{self.name}: controller now at {addr[0]}:{addr[1]}")
                self._peer, self._where, self.released = addr, f"{addr[0]}:{addr[1]}", None
                self.up = False
                self.off = set()
                c.connects += 1
            self._heard()
            if not self.up:
                self.up = True
                self._on_up(self)
        elif msgid == MSG_COMMAND_LONG and self.up and (addr is None or addr == self._peer):
            self._command(payload)
        elif msgid == MSG_STATUSTEXT and self.up and (waiting := parse_waiting(payload)) is not None:
            self.waiting_for = waiting  # whom its answer waits for (sitl.world_stepping blames them)
        else:
            c.ignored += 1

    def _heard(self) -> None:
        """A valid frame from the controller: it is alive (a declaration of death is withdrawn)."""
        self._heard_at, self.released = self._clock(), None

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
        self.waiting_for = None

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
        if self._udp is not None:  # a datagram endpoint: to the peer
            if self._peer is None:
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
            held = owner._cork.held
            if held is not None:
                held += data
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
        if owner.riders:
            owner._cork.hold()

    def uncork(self) -> None:
        """Write what :meth:`cork` held (nothing if another link of the connection did already)."""
        owner = self.carrier or self
        data = owner._cork.release()
        if data and not owner._write(data):
            owner.counters.tx_dropped += 1

    def tick(self, t_us: int, x: Sequence[float], a_ned: Sequence[float] | None = None, *,
             sensor: bool = False, gps: bool = False, state: bool = False, before: Sequence[bytes] = ()) -> bytes:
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
        before : sequence of bytes
            Frames sent first (the modelled sensors' ``HIL_GPS``/``HIL_SENSOR``, ``sitl.world_hil``).
        """
        mav = self.mav
        off = self.off
        if off:
            sensor, gps = sensor and MSG_HIL_SENSOR not in off, gps and MSG_HIL_GPS not in off
            state = state and MSG_HIL_STATE_QUATERNION not in off
        if not (sensor or gps or state or before):
            data = encode_odometry(mav, t_us, x)
            self.send(data)
            return data
        parts = list(before)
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
