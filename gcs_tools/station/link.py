"""The ground station's link: one UDP socket, the receive loop and the state table of every node heard.

Like QGroundControl it binds the fleet's GCS port (UDP 14550 by default) and listens: every node
streams to it, and it answers each node at the address that node streams from. With
``connect=("host", port)`` it instead sends its own HEARTBEAT to one address (a node, or a MAVLink
router) and talks to whoever answers. The requests of :class:`gcs_tools.station.ground_station.GroundStation`
(commands, parameters, formations, the leader's path) are built on the primitives here.
"""

from __future__ import annotations

import contextlib
import random
import socket
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Self

from gcs_tools.station.vehicle_state import LEADER_SYSTEM_ID, FleetUnreachableError, VehicleState
from heliform.link.datagrams import DatagramParsers
from heliform.link.frames import pack_message
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["DRAIN_LIMIT", "RECEIVE_BUFFER_BYTES", "StationLink", "parse_endpoint"]

M = mavlink
RECEIVE_BUFFER_BYTES = 1 << 20
"""The station's socket buffer (the kernel caps it at ``net.core.rmem_max``)."""
DRAIN_LIMIT = 10_000
"""At most this many waiting datagrams are handled before a request (:meth:`StationLink.drain`)."""


def parse_endpoint(text: str) -> tuple[str, int]:
    """``udp:HOST:PORT``, ``udpin:HOST:PORT`` or ``HOST:PORT`` -> (host, port).

    Raises
    ------
    ValueError
        Not of that form, or the port is outside 1..65535.
    """
    parts = text.split(":")
    if len(parts) == 3 and parts[0] in ("udp", "udpin", "udpout"):
        parts = parts[1:]
    if len(parts) != 2 or not parts[0]:
        raise ValueError(f"{text!r}: expected udp:HOST:PORT")
    try:
        port = int(parts[1])
    except ValueError:
        raise ValueError(f"{text!r}: port {parts[1]!r} is not a number") from None
    if not 1 <= port <= 65535:
        raise ValueError(f"{text!r}: port outside 1..65535")
    return parts[0], port


class StationLink:
    """The ground station's UDP socket, its receive loop and the table of the nodes it hears.

    Everything else of the station (:mod:`.action`, :mod:`.params`, :mod:`.formation_protocol`,
    :mod:`.leader_path`) is a request over this: :meth:`request_start`, :meth:`send`,
    :meth:`exchange` or :meth:`wait_for`, then :meth:`reason` for the words of a refusal.

    Parameters
    ----------
    listen : (host, port), optional
        Address to bind and listen on (default ``("127.0.0.1", 14550)``, the fleet's GCS port).
    connect : (host, port), optional
        Instead of listening on a known port: bind an ephemeral port and send a HEARTBEAT to this
        address every second, so the node there answers us.
    system_id, component_id : int
        This ground station's ids (255/190, as QGroundControl).
    signing_key : bytes, optional
        Sign every frame sent with this 32-byte key (a fleet with ``[gcs] signing_key_file``
        refuses anything else; :mod:`heliform.signing`).

    Raises
    ------
    OSError
        The listen address is in use or invalid.
    """

    def __init__(self, listen: tuple[str, int] | None = None, connect: tuple[str, int] | None = None,
                 system_id: int = 255, component_id: int = 190, signing_key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):  # a fleet's telemetry while nobody reads: about 1 s in the default buffer
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self.connect = connect
        if connect is None:
            self.sock.bind(listen or ("127.0.0.1", 14550))
        else:
            self.sock.bind(("0.0.0.0", 0))
        self.sock.settimeout(0.02)
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._signing = signing_key is not None
        if signing_key is not None:  # MAVLink 2 signing: everything this station sends is signed
            from heliform.signing import sender_signing

            # a link id of its own, so two stations with the same ids are two streams, not one replaying
            sender_signing(self.mav, signing_key, link_id=random.randrange(1, 256))
        self.system_id = system_id
        self._parsers = DatagramParsers()
        self.vehicles: dict[int, VehicleState] = {}
        self.listeners: list[Callable[[object], None]] = []
        self._next_heartbeat = 0.0
        self._link_time_floor_us = 0  # link_time_us never goes back
        #: the simulated time a gated lockstep world holds at, us (gcs_tools.missions.world_gate), or
        #: None: :meth:`link_time_us` is then estimated from the stamps heard
        self.held_time_us: int | None = None

    # -- lifecycle -------------------------------------------------------------------------
    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- receiving -------------------------------------------------------------------------
    @property
    def malformed(self) -> int:
        """Datagrams and frames heard that did not parse (``heliform.link.datagrams``)."""
        return self._parsers.malformed

    def pump(self, seconds: float = 0.0) -> None:
        """Receive and handle everything that arrives within ``seconds`` of wall time (at least one poll)."""
        end = time.monotonic() + seconds
        while True:
            self._send_heartbeat_if_due()
            try:
                data, address = self.sock.recvfrom(65536)
            except TimeoutError:
                data = None
            except OSError:
                data = None
            if data is not None:
                self._handle(data, address)
            if time.monotonic() >= end:
                break

    def drain(self) -> int:
        """Handle every datagram already waiting, without waiting for more; how many there were.

        Called before a request goes out (:meth:`request_start`): its answers must not arrive
        into a buffer still full of telemetry nobody read, where the kernel drops them (or one
        chunk of a reason text), and nothing that waited counts as an answer.
        """
        count = 0
        timeout = self.sock.gettimeout()
        self.sock.setblocking(False)
        try:
            while count < DRAIN_LIMIT:  # a flood faster than the handling must not hold the request forever
                try:
                    data, address = self.sock.recvfrom(65536)
                except OSError:  # nothing left (BlockingIOError), or an ICMP error reported late
                    break
                self._handle(data, address)
                count += 1
        finally:
            self.sock.settimeout(timeout)
        return count

    def request_start(self) -> float:
        """Before a request goes out: :meth:`drain` what waited, then the wall time its answers count from."""
        self.drain()
        return time.monotonic()

    def _handle(self, data: bytes, address: tuple[str, int]) -> None:
        now = time.monotonic()
        for msg in self._parsers.parse(data, address):
            kind = msg.get_type()
            sysid = msg.get_srcSystem()
            v = self.vehicles.get(sysid)
            if v is None:
                v = self.vehicles[sysid] = VehicleState(sysid)
            v.address, v.last_wall = address, now
            if kind == "HEARTBEAT":
                v.heartbeat, v.heartbeat_wall = msg, now
            elif kind == "LOCAL_POSITION_NED":
                v.position_ned_m, v.velocity_ned_mps = [msg.x, msg.y, msg.z], [msg.vx, msg.vy, msg.vz]
                self._link_time(v, msg.time_boot_ms * 1000, now)
            elif kind == "ATTITUDE":
                v.attitude_rad = [msg.roll, msg.pitch, msg.yaw]
                self._link_time(v, msg.time_boot_ms * 1000, now)
            elif kind == "SYS_STATUS":
                v.sys_status = msg
            elif kind == "HELIFORM_FORMATION_STATUS":
                v.formation = msg
                self._link_time(v, msg.time_usec, now)
            elif kind == "PARAM_VALUE":
                v.params[str(msg.param_id).rstrip("\x00")] = float(msg.param_value)
            elif kind == "STATUSTEXT":
                v.texts.append((now, int(msg.id), int(msg.chunk_seq), msg.text))
                del v.texts[:-200]
            for listener in self.listeners:
                listener(msg)

    @staticmethod
    def _link_time(v: VehicleState, t_us: int, now: float) -> None:
        if t_us >= v.link_time_us:
            v.link_time_us, v.link_time_wall = int(t_us), now

    def _send_heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if now < self._next_heartbeat:
            return
        self._next_heartbeat = now + 1.0
        beat = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3)
        targets = {v.address for v in self.vehicles.values() if v.address is not None}
        if self.connect is not None:
            targets.add(self.connect)
        for address in targets:
            self._sendto(beat, address)

    def wait_for(self, predicate: Callable[[object], bool], timeout_s: float):
        """Pump until a message satisfies ``predicate``; return it, or None after ``timeout_s``."""
        found: list = []

        def listener(msg) -> None:
            if not found and predicate(msg):
                found.append(msg)

        self.listeners.append(listener)
        try:
            end = time.monotonic() + timeout_s
            while not found and time.monotonic() < end:
                self.pump(0.02)
        finally:
            self.listeners.remove(listener)
        return found[0] if found else None

    # -- discovery -------------------------------------------------------------------------
    def discover(self, timeout_s: float = 3.0, settle_s: float = 0.5,
                 expected: Iterable[int] | None = None) -> list[int]:
        """Listen for the fleet; return the followers' system ids heard, sorted.

        Every node heard without a heartbeat yet is asked for one (MAV_CMD_REQUEST_MESSAGE).
        With ``expected`` (the fleet's followers, from its fleet file, or the ones a command
        names) it listens until each of them has sent a heartbeat, or ``timeout_s``. Without, until
        every node heard has sent one, the followers heard are 1..the highest heard (followers
        are numbered 1..n: a gap is a vehicle still to come) and ``settle_s`` passed since the
        start (more than a heartbeat period, 1 s, lets every live node be heard), or ``timeout_s``.
        Who did not answer is the caller's to check: the list holds only the heard.

        Raises
        ------
        FleetUnreachableError
            Nothing was heard within ``timeout_s``.
        """
        start = time.monotonic()
        asked: set[int] = set()
        wanted = None if expected is None else set(expected)
        while time.monotonic() - start < timeout_s:
            self.pump(0.05)
            for sysid, v in self.vehicles.items():
                if v.heartbeat is None and sysid not in asked and v.address is not None and not v.is_world:
                    asked.add(sysid)
                    self.send_command(sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
            # the world sends no heartbeat to ground stations (only its announcements): nothing to wait for
            beating = {s for s, v in self.vehicles.items() if v.heartbeat is not None or v.is_world}
            if wanted is not None:
                if wanted <= beating:
                    break
                continue
            followers = self.followers()
            known = beating == set(self.vehicles) and followers and followers == list(range(1, followers[-1] + 1))
            if known and time.monotonic() - start >= settle_s:
                break
        if not self.vehicles:
            where = self.connect or self.sock.getsockname()
            raise FleetUnreachableError(f"no MAVLink node heard on {where[0]}:{where[1]} within {timeout_s:g} s")
        return self.followers()

    def snapshot(self, now: float | None = None) -> list[dict]:
        """:meth:`VehicleState.snapshot` of every follower and the leader heard, by system id (the
        world and other nodes left out): what ``heli-gcs status`` prints and the web view shows.

        Parameters
        ----------
        now : float, optional
            Wall time the heartbeat ages are measured at, s of ``time.monotonic`` (default: now).
        """
        now = time.monotonic() if now is None else now
        return [v.snapshot(now) for _, v in sorted(self.vehicles.items()) if v.is_follower or v.is_leader]

    def followers(self) -> list[int]:
        """System ids of the helicopters heard, sorted."""
        return sorted(s for s, v in self.vehicles.items() if v.is_follower)

    def leader(self) -> VehicleState:
        """The virtual leader.

        Raises
        ------
        FleetUnreachableError
            Not heard.
        """
        v = self.vehicles.get(LEADER_SYSTEM_ID)
        if v is None or v.address is None:
            raise FleetUnreachableError(f"the virtual leader (system {LEADER_SYSTEM_ID}) is not heard")
        return v

    def require(self, system_ids: Iterable[int]) -> list[int]:
        """The ids, checked to be heard.

        Raises
        ------
        FleetUnreachableError
            Naming the ones not heard.
        """
        ids = list(system_ids)
        missing = [s for s in ids if s not in self.vehicles or self.vehicles[s].address is None]
        if missing:
            raise FleetUnreachableError(f"not heard: system id(s) {', '.join(map(str, missing))}")
        return ids

    def link_time_us(self) -> int:
        """The fleet's link clock now, estimated from the newest stamp of any node, us.

        The stamp is advanced by the wall time since it arrived (exact at 1x real time; lockstep at
        other speeds drifts by the speed ratio over that short interval). The estimate never goes
        back: slower than real time, a new stamp can be earlier than the last estimate, which then
        holds until the link clock passes it (a clock more than 5 s behind it is a new run: taken).
        A world held at a mission gate (:attr:`held_time_us` set) is exactly at that time.
        """
        if self.held_time_us is not None:
            return self.held_time_us
        best = 0
        for v in self.vehicles.values():
            if v.link_time_us and not v.is_world:
                best = max(best, v.link_time_us + int((time.monotonic() - v.link_time_wall) * 1e6))
        if best > self._link_time_floor_us - 5_000_000:
            best = max(best, self._link_time_floor_us)
        self._link_time_floor_us = best
        return best

    # -- sending ---------------------------------------------------------------------------
    def _sendto(self, msg, address: tuple[str, int]) -> None:
        if self._signing:  # signing time follows the wall clock (MAVLink 2 signing's rule), not only +1
            from heliform.signing import signing_timestamp

            self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp())
        with contextlib.suppress(OSError):  # an unreachable node shows as "no answer"
            self.sock.sendto(pack_message(self.mav, msg), address)

    def send(self, system_id: int, msg) -> None:
        """Send ``msg`` to the address ``system_id`` streams from."""
        self.require([system_id])
        self._sendto(msg, self.vehicles[system_id].address)

    def send_command(self, system_id: int, command: int, *params: float) -> None:
        """One COMMAND_LONG to ``system_id`` (parameters padded with 0 to seven), no retry."""
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        self.send(system_id, M.MAVLink_command_long_message(system_id, 1, command, 0, *values))

    def texts_since(self, system_id: int, since: float) -> list[str]:
        """STATUSTEXTs of ``system_id`` received after wall time ``since`` (chunks joined)."""
        v = self.vehicles.get(system_id)
        return [] if v is None else _join_chunks([entry for entry in v.texts if entry[0] >= since])

    def reason(self, system_id: int, since: float) -> str:
        """The last two STATUSTEXTs of ``system_id`` since wall time ``since``, joined: why it refused."""
        self.pump(0.05)  # the STATUSTEXT follows its answer
        texts = self.texts_since(system_id, since)
        return "; ".join(texts[-2:])

    def exchange(self, ids: Sequence[int], is_answer: Callable[[object], bool], send: Callable[[int], None],
                 retries: int, timeout_s: float, poll_s: float = 0.02) -> dict[int, object]:
        """Send to each vehicle, again to those that have not answered (``retries`` rounds of
        ``timeout_s``); return the first answer (``is_answer``) of each vehicle that gave one.
        ``poll_s``: the wall seconds of each :meth:`pump` (0: return as soon as the last answer came)."""
        acks: dict[int, object] = {}

        def listener(msg) -> None:
            if msg.get_srcSystem() in ids and is_answer(msg):
                acks.setdefault(msg.get_srcSystem(), msg)

        self.listeners.append(listener)
        try:
            for _ in range(retries):
                for sysid in ids:
                    if sysid not in acks:
                        send(sysid)
                end = time.monotonic() + timeout_s
                while len(acks) < len(ids) and time.monotonic() < end:
                    self.pump(poll_s)
                if len(acks) == len(ids):
                    break
        finally:
            self.listeners.remove(listener)
        return acks


def _join_chunks(entries: list[tuple[float, int, int, str]]) -> list[str]:
    """Texts in arrival order; chunked ones (same non-zero id) joined in chunk order."""
    out: list[str] = []
    chunks: dict[int, dict[int, str]] = {}
    for _, text_id, seq, text in entries:
        if text_id == 0:
            out.append(text)
        else:
            if text_id not in chunks:
                chunks[text_id] = {}
                out.append(f"\0{text_id}")
            chunks[text_id][seq] = text
    return ["".join(chunks[int(t[1:])][k] for k in sorted(chunks[int(t[1:])])) if t.startswith("\0") else t
            for t in out]
