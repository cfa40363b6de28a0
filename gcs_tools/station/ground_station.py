"""A MAVLink 2 ground station for a heliform fleet (the client of ``docs/protocol.md``).

Like QGroundControl it binds the fleet's GCS port (UDP 14550 by default) and listens: every node
streams to it, and it answers each node at the address that node streams from. With
``connect=("host", port)`` it instead sends its own HEARTBEAT to one address (a node, or a MAVLink
router) and talks to whoever answers.

The class keeps the latest state of every node it hears (:class:`VehicleState`), sends commands
with retries (COMMAND_LONG until a COMMAND_ACK comes, as GCSs do) and runs the formation
protocol of the heliform dialect (rows, commit, acknowledgements, cancel on any refusal).
``heli-gcs`` is a command line over this class; the demo mission and the web view import it.
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from fcs.control.graph import CommGraph
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import DEFAULT_LEADER_SYSTEM_ID, Mode

__all__ = [
    "Answer",
    "FleetUnreachableError",
    "GroundStation",
    "VehicleState",
    "parse_endpoint",
]

M = mavlink
LEADER_SYSTEM_ID = DEFAULT_LEADER_SYSTEM_ID
HEARTBEAT_LOST_S = 4.5
"""A node is lost after this many wall seconds without a heartbeat (4-5 missed beats at 1 Hz)."""
RECEIVE_BUFFER_BYTES = 1 << 20
"""The station's socket buffer (the kernel caps it at ``net.core.rmem_max``)."""
DRAIN_LIMIT = 10_000
"""At most this many waiting datagrams are handled before a request (:meth:`GroundStation.drain`)."""


class FleetUnreachableError(RuntimeError):
    """No node (or not the one asked for) was heard."""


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


@dataclass
class VehicleState:
    """What the ground station knows of one node (latest values; wall times from ``time.monotonic``).

    Attributes
    ----------
    system_id : int
        MAVLink system id.
    heartbeat : message or None
        Latest HEARTBEAT.
    position_ned_m, velocity_ned_mps : (3,) float or None
        From LOCAL_POSITION_NED, m and m/s, NED from home.
    attitude_rad : (3,) float or None
        Roll, pitch, yaw from ATTITUDE, rad.
    sys_status, formation : message or None
        Latest SYS_STATUS and HELIFORM_FORMATION_STATUS.
    link_time_us : int
        Newest link-clock time seen from this node, us.
    """

    system_id: int
    address: tuple[str, int] | None = None
    heartbeat: object | None = None
    heartbeat_wall: float = 0.0
    last_wall: float = 0.0
    position_ned_m: list[float] | None = None
    velocity_ned_mps: list[float] | None = None
    attitude_rad: list[float] | None = None
    sys_status: object | None = None
    formation: object | None = None
    link_time_us: int = 0
    link_time_wall: float = 0.0
    texts: list[tuple[float, int, int, str]] = field(default_factory=list)  # wall, id, chunk_seq, text

    @property
    def is_world(self) -> bool:
        """The world process (autopilot INVALID), not a vehicle."""
        return self.heartbeat is not None and self.heartbeat.autopilot == M.MAV_AUTOPILOT_INVALID

    @property
    def is_follower(self) -> bool:
        """A helicopter of the fleet."""
        return self.heartbeat is not None and self.heartbeat.type == M.MAV_TYPE_HELICOPTER

    @property
    def is_leader(self) -> bool:
        return self.system_id == LEADER_SYSTEM_ID and not self.is_world

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        """Flight mode name (custom_mode), ``LEADER`` for the virtual leader, ``?`` before a heartbeat."""
        if self.heartbeat is None:
            return "?"
        if self.is_leader:
            return "LEADER"
        value = self.heartbeat.custom_mode
        return Mode(value).name if value in Mode._value2member_map_ else f"MODE_{value}"

    def heartbeat_age_s(self, now: float | None = None) -> float:
        """Wall seconds since the last heartbeat (inf if none)."""
        if self.heartbeat is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self.heartbeat_wall

    def snapshot(self, now: float | None = None) -> dict:
        """The JSON-able view of ``heli-gcs status --json`` (keys documented in docs/protocol.md)."""
        f, s = self.formation, self.sys_status
        age = self.heartbeat_age_s(now)

        def number(value) -> float | None:
            return None if value is None or not math.isfinite(value) else round(float(value), 4)

        return {
            "id": self.system_id,
            "kind": "leader" if self.is_leader else "follower" if self.is_follower else "other",
            "mode": self.mode,
            "armed": self.armed,
            "system_status": None if self.heartbeat is None else int(self.heartbeat.system_status),
            "position_ned_m": None if self.position_ned_m is None else [round(v, 3) for v in self.position_ned_m],
            "velocity_ned_mps": None if self.velocity_ned_mps is None else [round(v, 3) for v in self.velocity_ned_mps],
            "attitude_rad": None if self.attitude_rad is None else [round(v, 4) for v in self.attitude_rad],
            "formation_id": None if f is None else int(f.formation_id),
            "pending_formation_id": None if f is None or not f.pending_id else int(f.pending_id),
            "formation_error_m": None if f is None else number(f.formation_error),
            "consensus_error_m": None if f is None else number(f.consensus_error),
            "outer_disturbance_mps2": None if f is None else number(f.outer_disturbance),
            "inner_disturbance_radps2": None if f is None else number(f.inner_disturbance),
            "slot_ned_m": None if f is None else [round(v, 3) for v in (f.slot_north, f.slot_east, f.slot_down)],
            "neighbours": None if f is None else int(f.neighbours),
            "in_neighbours": None if f is None else [j + 1 for j in range(32) if f.in_neighbours >> j & 1],
            "leader_link": None if f is None else bool(f.leader_link),
            "neighbour_age_max_ms": None if f is None else int(f.neighbour_age_max),
            "formation_flags": None if f is None else int(f.flags),
            "link": {"heartbeat_age_s": None if math.isinf(age) else round(age, 3), "lost": age > HEARTBEAT_LOST_S,
                     "last_message_age_s": round((time.monotonic() if now is None else now) - self.last_wall, 3)},
            "loop_overruns": None if s is None else int(s.errors_count1),
            "load_permille": None if s is None else int(s.load),
            "neighbour_waits_failed": None if s is None else int(s.errors_count2),
            "link_time_s": round(self.link_time_us * 1e-6, 3),
        }


@dataclass(frozen=True)
class Answer:
    """One vehicle's answer to a request: ``accepted``, a MAV_RESULT, and the reason in words."""

    system_id: int
    accepted: bool
    result: int | None  # None: no answer
    text: str = ""
    reason: int = 0
    detail: int = 0

    def describe(self) -> str:
        if self.result is None:
            return f"vehicle {self.system_id}: no answer"
        name = M.enums["MAV_RESULT"][self.result].name.removeprefix("MAV_RESULT_") \
            if self.result in M.enums["MAV_RESULT"] else str(self.result)
        return f"vehicle {self.system_id}: {name}" + (f": {self.text}" if self.text else "")


class GroundStation:
    """A MAVLink 2 ground station on one UDP socket.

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
        self._parsers: dict[tuple[str, int], M.MAVLink] = {}
        self.vehicles: dict[int, VehicleState] = {}
        self.listeners: list[Callable[[object], None]] = []
        self.malformed = 0
        self._next_heartbeat = 0.0
        self.last_formation_id = 0
        self._link_time_floor_us = 0  # link_time_us never goes back

    # -- lifecycle -------------------------------------------------------------------------
    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- receiving -------------------------------------------------------------------------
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

        Called before a request goes out (:meth:`_request_start`): its answers must not arrive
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

    def _request_start(self) -> float:
        """Before a request goes out: :meth:`drain` what waited, then the wall time its answers count from."""
        self.drain()
        return time.monotonic()

    def _handle(self, data: bytes, address: tuple[str, int]) -> None:
        parser = self._parsers.get(address)
        if parser is None:
            parser = self._parsers[address] = M.MAVLink(None)
            parser.robust_parsing = True
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:
            self.malformed += 1
            return
        now = time.monotonic()
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.malformed += 1
                continue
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
    def discover(self, timeout_s: float = 3.0, settle_s: float = 0.5) -> list[int]:
        """Listen until every node heard has sent a heartbeat (asked for with MAV_CMD_REQUEST_MESSAGE)
        and ``settle_s`` passed; return the followers' system ids, sorted.

        Raises
        ------
        FleetUnreachableError
            Nothing was heard within ``timeout_s``.
        """
        start = time.monotonic()
        asked: set[int] = set()
        while time.monotonic() - start < timeout_s:
            self.pump(0.05)
            for sysid, v in self.vehicles.items():
                if v.heartbeat is None and sysid not in asked and v.address is not None:
                    asked.add(sysid)
                    self.send_command(sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
            known = all(v.heartbeat is not None for v in self.vehicles.values()) and self.followers()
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
        """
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
            self.sock.sendto(msg.pack(self.mav), address)

    def send(self, system_id: int, msg) -> None:
        """Send ``msg`` to the address ``system_id`` streams from."""
        self.require([system_id])
        self._sendto(msg, self.vehicles[system_id].address)

    def send_command(self, system_id: int, command: int, *params: float) -> None:
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        self.send(system_id, M.MAVLink_command_long_message(system_id, 1, command, 0, *values))

    def texts_since(self, system_id: int, since: float) -> list[str]:
        """STATUSTEXTs of ``system_id`` received after wall time ``since`` (chunks joined)."""
        v = self.vehicles.get(system_id)
        return [] if v is None else _join_chunks([entry for entry in v.texts if entry[0] >= since])

    def _reason(self, system_id: int, since: float) -> str:
        self.pump(0.05)  # the STATUSTEXT follows its answer
        texts = self.texts_since(system_id, since)
        return "; ".join(texts[-2:])

    def command(self, system_ids: Sequence[int], command: int, *params: float, retries: int = 3,
                timeout_s: float = 1.0) -> list[Answer]:
        """COMMAND_LONG to each vehicle, resent until its COMMAND_ACK arrives (``retries`` tries of
        ``timeout_s`` each); return every vehicle's answer, with the STATUSTEXT reason on refusal."""
        ids = self.require(system_ids)
        since = self._request_start()
        acks = self._exchange(
            ids, lambda msg: msg.get_type() == "COMMAND_ACK" and msg.command == command,
            lambda sysid: self.send_command(sysid, command, *params), retries, timeout_s)
        answers = []
        for sysid in ids:
            ack = acks.get(sysid)
            if ack is None:
                answers.append(Answer(sysid, False, None))
            elif ack.result == M.MAV_RESULT_ACCEPTED:
                answers.append(Answer(sysid, True, ack.result))
            else:
                answers.append(Answer(sysid, False, ack.result, self._reason(sysid, since)))
        return answers

    def request(self, system_ids: Sequence[int], message_ids: Sequence[int], timeout_s: float = 1.0) -> None:
        """Ask every vehicle for one of each message now (MAV_CMD_REQUEST_MESSAGE); wait for the acks."""
        for msg_id in message_ids:
            self.command(system_ids, M.MAV_CMD_REQUEST_MESSAGE, msg_id, retries=2, timeout_s=timeout_s / 2)
        self.pump(0.05)

    # -- parameters ------------------------------------------------------------------------
    def param_list(self, system_id: int, timeout_s: float = 3.0) -> dict[str, float]:
        """Every parameter of a vehicle (PARAM_REQUEST_LIST, missing indices re-read one by one).

        Raises
        ------
        FleetUnreachableError
            The list did not complete.
        """
        values: dict[int, tuple[str, float]] = {}
        count = [None]

        def listener(msg) -> None:
            if msg.get_type() == "PARAM_VALUE" and msg.get_srcSystem() == system_id:
                values[msg.param_index] = (msg.param_id, float(msg.param_value))
                count[0] = msg.param_count

        self.listeners.append(listener)
        try:
            self.send(system_id, M.MAVLink_param_request_list_message(system_id, 1))
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and (count[0] is None or len(values) < count[0]):
                self.pump(0.05)
                if count[0] is not None and time.monotonic() > end - timeout_s / 2:
                    for index in set(range(count[0])) - set(values):
                        self.send(system_id, M.MAVLink_param_request_read_message(system_id, 1, b"", index))
        finally:
            self.listeners.remove(listener)
        if count[0] is None or len(values) < count[0]:
            raise FleetUnreachableError(f"vehicle {system_id}: parameter list incomplete "
                                        f"({len(values)} of {count[0] or '?'})")
        return {name: value for name, value in (values[i] for i in sorted(values))}

    def param_get(self, system_id: int, name: str, timeout_s: float = 2.0) -> float | None:
        """One parameter (PARAM_REQUEST_READ by id, retried); None when the vehicle does not answer."""
        def match(m) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == system_id and m.param_id == name

        for _ in range(3):
            self.send(system_id, M.MAVLink_param_request_read_message(system_id, 1, name.encode(), -1))
            reply = self.wait_for(match, timeout_s / 3)
            if reply is not None:
                return float(reply.param_value)
        return None

    def param_set(self, system_id: int, name: str, value: float, timeout_s: float = 2.0) -> Answer:
        """PARAM_SET (retried until the PARAM_VALUE answer); accepted when the value read back is ``value``."""
        since = self._request_start()

        def match(m) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == system_id and m.param_id == name

        for _ in range(3):
            self.send(system_id, M.MAVLink_param_set_message(system_id, 1, name.encode(), value,
                                                               M.MAV_PARAM_TYPE_REAL32))
            reply = self.wait_for(match, timeout_s / 3)
            if reply is not None:
                if np.float32(reply.param_value) == np.float32(value):
                    return Answer(system_id, True, M.MAV_RESULT_ACCEPTED)
                return Answer(system_id, False, M.MAV_RESULT_DENIED,
                              self._reason(system_id, since) or f"value stays {reply.param_value:g}")
        reason = self._reason(system_id, since)
        return Answer(system_id, False, M.MAV_RESULT_DENIED if reason else None, reason)

    # -- the formation protocol ------------------------------------------------------------
    def next_formation_id(self) -> int:
        """An id no follower has in force or pending (1..65535)."""
        used = {0}
        for v in self.vehicles.values():
            if v.formation is not None:
                used |= {int(v.formation.formation_id), int(v.formation.pending_id)}
        return max(used) % 65535 + 1

    def current_graph(self, followers: Sequence[int]) -> CommGraph | None:
        """The graph in force, from the followers' HELIFORM_FORMATION_STATUS (None if one is missing)."""
        n = len(followers)
        adjacency, leader = np.zeros((n, n)), np.zeros(n)
        for row, sysid in enumerate(followers):
            status = self.vehicles[sysid].formation if sysid in self.vehicles else None
            if status is None:
                return None
            adjacency[row] = [(status.in_neighbours >> (j - 1)) & 1 for j in followers]
            leader[row] = float(status.leader_link)
        return CommGraph(adjacency, leader)

    def set_formation(self, followers: Sequence[int], slots_ned_m: np.ndarray, in_neighbours: Sequence[int],
                      leader_links: Sequence[bool], activation_us: int, transition_s: float,
                      formation_id: int | None = None, retries: int = 3, timeout_s: float = 0.6) -> list[Answer]:
        """Send a formation to every follower and collect their HELIFORM_FORMATION_ACKs.

        Every follower receives every row (its slot and in-neighbour mask), then the commit; rows
        and commit are resent to those that have not answered. When any follower refuses or does
        not answer, the formation is cancelled on those that accepted it, so none switches.

        Parameters
        ----------
        followers : sequence of int
            System ids 1..n, in order; row k belongs to ``followers[k]``.
        slots_ned_m : (n, 3) float
            Offsets from the leader, m, NED.
        in_neighbours : (n,) int
            Bitmask per row: bit j - 1 = receives from system id j.
        leader_links : (n,) bool
            Whether each row receives the leader.
        activation_us : int
            Link-clock activation time, us.
        transition_s : float
            Reshape duration, s.

        Returns
        -------
        list of Answer
            One per follower; ``reason``/``detail`` from its ack.
        """
        ids = self.require(followers)
        formation_id = self.next_formation_id() if formation_id is None else formation_id
        n = len(ids)
        rows = [M.MAVLink_heliform_formation_slot_message(0, 1, formation_id, ids[k], n, *map(float, slots_ned_m[k]),
                                                           int(in_neighbours[k]), int(bool(leader_links[k])))
                for k in range(n)]
        since = self._request_start()
        acks = self._formation_exchange(
            ids, formation_id, M.HELIFORM_FORMATION_OP_COMMIT, retries, timeout_s,
            lambda sysid: [*rows, M.MAVLink_heliform_formation_commit_message(
                sysid, 1, formation_id, n, LEADER_SYSTEM_ID, int(activation_us), float(transition_s))])
        answers = [self._formation_answer(sysid, acks.get(sysid), since) for sysid in ids]
        if not all(a.accepted for a in answers):
            accepted = [a.system_id for a in answers if a.accepted]
            if accepted:
                self.cancel_formation(accepted, formation_id)
        self.last_formation_id = formation_id
        return answers

    def cancel_formation(self, followers: Sequence[int], formation_id: int, retries: int = 3,
                         timeout_s: float = 0.5) -> list[Answer]:
        """HELIFORM_FORMATION_CANCEL to each follower (retried); their answers."""
        since = self._request_start()
        acks = self._formation_exchange(
            list(followers), formation_id, M.HELIFORM_FORMATION_OP_CANCEL, retries, timeout_s,
            lambda sysid: [M.MAVLink_heliform_formation_cancel_message(sysid, 1, formation_id)])
        return [self._formation_answer(sysid, acks.get(sysid), since) for sysid in followers]

    def _exchange(self, ids: Sequence[int], is_answer: Callable[[object], bool], send: Callable[[int], None],
                  retries: int, timeout_s: float) -> dict[int, object]:
        """Send to each vehicle, again to those that have not answered (``retries`` rounds of
        ``timeout_s``); return the first answer (``is_answer``) of each vehicle that gave one."""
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
                    self.pump(0.02)
                if len(acks) == len(ids):
                    break
        finally:
            self.listeners.remove(listener)
        return acks

    def _formation_exchange(self, ids: list[int], formation_id: int, op: int, retries: int, timeout_s: float,
                            messages: Callable[[int], list]) -> dict[int, object]:
        def send(sysid: int) -> None:
            for msg in messages(sysid):
                self.send(sysid, msg)

        return self._exchange(
            ids, lambda msg: (msg.get_type() == "HELIFORM_FORMATION_ACK" and msg.formation_id == formation_id
                              and msg.op == op), send, retries, timeout_s)

    def _formation_answer(self, sysid: int, ack, since: float) -> Answer:
        if ack is None:
            return Answer(sysid, False, None)
        if ack.result == M.MAV_RESULT_ACCEPTED:
            return Answer(sysid, True, ack.result)
        reason_name = M.enums["HELIFORM_FORMATION_REASON"][ack.reason].name.removeprefix("HELIFORM_FORMATION_REASON_") \
            if ack.reason in M.enums["HELIFORM_FORMATION_REASON"] else str(ack.reason)
        text = self._reason(sysid, since)
        return Answer(sysid, False, ack.result, f"{reason_name}: {text}" if text else reason_name, ack.reason,
                      ack.detail)

    # -- the virtual leader ----------------------------------------------------------------
    def leader_goto(self, target_ned_m: Sequence[float], timeout_s: float = 2.0) -> Answer:
        """SET_POSITION_TARGET_LOCAL_NED to the leader; accepted when it echoes POSITION_TARGET_LOCAL_NED."""
        leader = self.leader().system_id
        since = self._request_start()
        msg = M.MAVLink_set_position_target_local_ned_message(
            0, leader, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, *map(float, target_ned_m), 0, 0, 0, 0, 0, 0, 0, 0)

        def echo(m) -> bool:
            return (m.get_type() == "POSITION_TARGET_LOCAL_NED" and m.get_srcSystem() == leader
                    and np.allclose([m.x, m.y, m.z], target_ned_m, atol=1e-3))

        for _ in range(3):
            self.send(leader, msg)
            if self.wait_for(echo, timeout_s / 3) is not None:
                return Answer(leader, True, M.MAV_RESULT_ACCEPTED)
        reason = self._reason(leader, since)
        return Answer(leader, False, M.MAV_RESULT_DENIED if reason else None, reason)

    def upload_path(self, waypoints_ned_m: np.ndarray, timeout_s: float = 1.0, retries: int = 3) -> Answer:
        """Upload waypoints (m, NED) to the leader with the mission protocol (MISSION_COUNT, then one
        MISSION_ITEM_INT per MISSION_REQUEST_INT, until MISSION_ACK); retried when the leader falls silent."""
        leader = self.leader().system_id
        since = self._request_start()
        points = np.asarray(waypoints_ned_m, dtype=float)
        inbox: list = []

        def listener(msg) -> None:
            if msg.get_srcSystem() == leader and msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                                        "MISSION_ACK"):
                inbox.append(msg)

        def item(seq: int):
            n, e, d = points[seq]
            return M.MAVLink_mission_item_int_message(leader, 1, seq, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT,
                                                      int(seq == 0), 1, 0, 0, 0, 0, round(n * 1e4), round(e * 1e4),
                                                      float(d))

        self.listeners.append(listener)
        try:
            last_sent = None
            silent = 0
            self.send(leader, M.MAVLink_mission_count_message(leader, 1, len(points)))
            while silent < retries:
                end = time.monotonic() + timeout_s
                while not inbox and time.monotonic() < end:
                    self.pump(0.02)
                if not inbox:
                    silent += 1
                    if last_sent is None:
                        self.send(leader, M.MAVLink_mission_count_message(leader, 1, len(points)))
                    else:
                        self.send(leader, item(last_sent))
                    continue
                msg = inbox.pop(0)
                silent = 0
                if msg.get_type() == "MISSION_ACK":
                    if msg.type == M.MAV_MISSION_ACCEPTED:
                        return Answer(leader, True, M.MAV_RESULT_ACCEPTED)
                    name = M.enums["MAV_MISSION_RESULT"][msg.type].name if msg.type in M.enums["MAV_MISSION_RESULT"] \
                        else str(msg.type)
                    reason = self._reason(leader, since)
                    return Answer(leader, False, M.MAV_RESULT_DENIED, f"{name}: {reason}" if reason else name)
                if 0 <= msg.seq < len(points):
                    last_sent = msg.seq
                    self.send(leader, item(msg.seq))
        finally:
            self.listeners.remove(listener)
        return Answer(leader, False, None)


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
