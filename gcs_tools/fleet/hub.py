"""The ground-station hub: a MAVLink telemetry recorder (one ``.tlog`` per system) and relay.

Every node of a fleet streams MAVLink to the ``[gcs] endpoints`` of its fleet file. The hub
listens on one of them and

- **records** every frame it receives into ``OUT/<who>.tlog``: ``vehicle_<I>``, ``leader_<S>``,
  ``world_<S>`` for the fleet's own systems, ``gcs_<S>`` for what ground-station clients sent.
  The format is the standard telemetry log (what MAVProxy and QGroundControl write and
  ``pymavlink.mavutil.mavlink_connection(path)`` reads): for each frame, the wall-clock receive
  time as an 8-byte big-endian count of microseconds since the Unix epoch, then the frame's
  bytes. Each datagram is one unbuffered ``write`` per file, so a log is complete up to the last
  datagram even when the hub (or anything else) is killed with SIGKILL;
- **relays** (unless ``--no-relay``): a client's frames go to the node named by their
  ``target_system`` (to every node when it is 0 or unknown), and the fleet's frames go to every
  client that keeps sending HEARTBEATs, as a vehicle's own GCS socket does (the bounded peer
  table of :mod:`fcs.gcs_peers`: subscribed after two HEARTBEATs, forgotten after 5 s of silence,
  at most 64 clients, a rate per source, and what a client is sent paid from the credit its own
  bytes earn, :data:`CREDIT_PER_BYTE_PER_SYSTEM` bytes per byte and relayed system). A datagram
  from a forged source address therefore buys a bounded reply, never a stream. So a ground
  station reaches the whole fleet through one published port, which is what the compose
  deployment's ``gcs`` service does (``docs/deploy.md``).

A node answers whoever talked to it as well as its endpoints, so after a client has commanded
it, it sends each frame to the hub twice (to the endpoint's host name and to the hub's address):
the repeat, byte for byte the same frame within a system's last 64 frames, is dropped and counted.
Frames are split by their MAVLink 1/2 headers without a CRC check (a log keeps what arrived);
any dialect passes through.

Usage::

    python -m gcs_tools.fleet.hub --listen udp:0.0.0.0:14550 --out DIR [--fleet FLEET.toml] [--no-relay]
        [--summary FILE]

It prints one line starting with ``ready`` once it listens, runs until SIGINT or SIGTERM, then
writes its summary (JSON: frames, bytes and duplicates per log, clients) and exits 0 (1 if it
cannot listen, 2 on a bad fleet file).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import select
import signal
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from fcs.gcs_peers import CREDIT_CAP, CREDIT_PER_BYTE, PeerTable
from gcs_tools.sim.tlog import STAMP as _STAMP
from gcs_tools.sim.tlog import split_frames
from heliform.fleet import parse_udp_endpoint
from heliform.protocol import WORLD_SYSTEM_ID

__all__ = ["Hub", "HubSystems", "main", "tlog_name"]

DEDUP_DEPTH = 64
#: Credit a client earns per byte it sends, per system the hub relays (a vehicle's own socket earns
#: fcs.gcs_peers.CREDIT_PER_BYTE for its one system).
CREDIT_PER_BYTE_PER_SYSTEM = CREDIT_PER_BYTE


@dataclass(frozen=True)
class HubSystems:
    """Which system ids are the fleet's own (everything else is a ground-station client).

    Attributes
    ----------
    followers : frozenset of int
    leader : int or None
    world : int
    """

    followers: frozenset[int] = frozenset()
    leader: int | None = None
    world: int = WORLD_SYSTEM_ID

    @classmethod
    def from_fleet(cls, path: str | Path) -> HubSystems:
        """The systems of a fleet file (:func:`heliform.fleet.load_fleet`)."""
        from heliform.fleet import load_fleet

        fleet = load_fleet(path)
        return cls(frozenset(fleet.system_ids), fleet.leader_system_id)

    def is_fleet(self, system_id: int) -> bool:
        return system_id in self.followers or system_id in (self.leader, self.world)

    def label(self, system_id: int) -> str:
        return tlog_name(system_id, self)


def _is_heartbeat(frame: bytes) -> bool:
    """Whether a MAVLink 1 or 2 frame (as :func:`split_frames` cuts them) carries a HEARTBEAT (id 0)."""
    if frame[0] == 0xFD:
        return frame[7] == 0 and frame[8] == 0 and frame[9] == 0
    return frame[5] == 0


def tlog_name(system_id: int, systems: HubSystems) -> str:
    """File stem of a system's log: ``vehicle_3``, ``leader_100``, ``world_250``, ``gcs_255``.

    Without a fleet file every system but the world's counts as a vehicle.
    """
    if system_id == systems.world:
        return f"world_{system_id}"
    if system_id == systems.leader:
        return f"leader_{system_id}"
    if system_id in systems.followers or (not systems.followers and systems.leader is None):
        return f"vehicle_{system_id}"
    return f"gcs_{system_id}"


@dataclass
class _Log:
    fd: int
    frames: int = 0
    bytes: int = 0
    duplicates: int = 0
    recent: collections.deque = field(default_factory=lambda: collections.deque(maxlen=DEDUP_DEPTH))
    recent_set: set = field(default_factory=set)

    def seen(self, frame: bytes) -> bool:
        """True when ``frame`` is a repeat of one of the last frames; remembers it otherwise."""
        if frame in self.recent_set:
            self.duplicates += 1
            return True
        if len(self.recent) == self.recent.maxlen:
            self.recent_set.discard(self.recent[0])
        self.recent.append(frame)
        self.recent_set.add(frame)
        return False


class Hub:
    """The recorder and relay on one bound UDP socket (``with Hub(...) as hub: hub.serve(...)``).

    Parameters
    ----------
    listen : (str, int)
        Address and port to bind.
    out_dir : Path
        Where the ``.tlog`` files go (created).
    systems : HubSystems
        The fleet's system ids.
    relay : bool
        Forward between the fleet and its clients.
    """

    def __init__(self, listen: tuple[str, int], out_dir: Path, systems: HubSystems, relay: bool = True) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.systems = systems
        self.relay = relay
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(listen)
        self.sock.setblocking(False)
        self.listen = self.sock.getsockname()
        self.logs: dict[str, _Log] = {}
        self.nodes: dict[int, tuple[str, int]] = {}  # fleet system id -> where it streams from
        relayed = max(1, len(systems.followers) + (systems.leader is not None) + 1)
        #: the clients: bounded, subscribed by their HEARTBEATs, paid by their own bytes
        self.peers = PeerTable(time.monotonic, lambda: None, credit_per_byte=CREDIT_PER_BYTE_PER_SYSTEM * relayed,
                               credit_cap=CREDIT_CAP * relayed)
        self.forwarded = 0
        self.send_errors = 0
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._stop = False

    def __enter__(self) -> Hub:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _log(self, system_id: int) -> _Log:
        name = self.systems.label(system_id)
        log = self.logs.get(name)
        if log is None:
            fd = os.open(self.out_dir / f"{name}.tlog", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            log = self.logs[name] = _Log(fd)
        return log

    def handle(self, data: bytes, address: tuple[str, int], now_us: int | None = None) -> None:
        """Record one datagram and relay what is new in it (a client's datagram over its rate is
        dropped unrecorded and counted)."""
        frames = list(split_frames(data))
        if not frames:
            return
        from_fleet = self.systems.is_fleet(frames[0][0])
        if not from_fleet:
            peer = self.peers.admit(address)
            if peer is None:
                return
            self.peers.credit(peer, sum(len(f) for _, f in frames), sum(_is_heartbeat(f) for _, f in frames))
        stamp = _STAMP.pack(now_us if now_us is not None else time.time_ns() // 1000)
        chunks: dict[str, list[bytes]] = {}
        fresh: list[tuple[int, bytes]] = []
        for system_id, frame in frames:
            log = self._log(system_id)
            if self.systems.is_fleet(system_id):
                self.nodes[system_id] = address
                if log.seen(frame):
                    continue
            fresh.append((system_id, frame))
            chunks.setdefault(self.systems.label(system_id), []).extend((stamp, frame))
            log.frames += 1
            log.bytes += len(frame)
        for name, parts in chunks.items():
            os.write(self.logs[name].fd, b"".join(parts))
        if not self.relay or not fresh:
            return
        if from_fleet:
            payload = b"".join(frame for _, frame in fresh)
            for target in self.peers.subscribers():
                if self.peers.spend(target, len(payload)):
                    self._send(payload, target)
            return
        for _, frame in fresh:
            for target in self._route(frame):
                self._send(frame, target)

    def _route(self, frame: bytes) -> list[tuple[str, int]]:
        """Where a client's frame goes: its target system's node, or every node but the world."""
        target = 0
        try:
            messages = self._parser.parse_buffer(frame) or []
        except Exception:  # an unknown dialect or a broken frame: broadcast it
            messages = []
        for msg in messages:
            target = int(getattr(msg, "target_system", 0) or 0)
        if target in self.nodes:
            return [self.nodes[target]]
        return list(dict.fromkeys(a for s, a in self.nodes.items() if s != self.systems.world))

    def _send(self, payload: bytes, target: tuple[str, int]) -> None:
        try:
            self.sock.sendto(payload, target)
            self.forwarded += 1
        except OSError:
            self.send_errors += 1

    def stop(self) -> None:
        """Make :meth:`serve` return (callable from a signal handler)."""
        self._stop = True

    def serve(self, duration_s: float | None = None) -> None:
        """Receive until :meth:`stop` or ``duration_s`` wall seconds."""
        end = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop and (end is None or time.monotonic() < end):
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.2)
            except InterruptedError:
                continue
            if not ready:
                continue
            while True:
                try:
                    data, address = self.sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # an ICMP error reported on this call
                    continue
                self.handle(data, address)

    def summary(self) -> dict:
        """Frames, bytes and duplicates per log; clients subscribed now; relay and peer-table counters."""
        return {
            "listen": f"{self.listen[0]}:{self.listen[1]}",
            "logs": {name: {"file": f"{name}.tlog", "frames": log.frames, "bytes": log.bytes,
                            "duplicates": log.duplicates} for name, log in sorted(self.logs.items())},
            "clients": sorted(f"{h}:{p}" for h, p in self.peers.subscribers()),
            "clients_rate_limited": self.peers.counters.rate_limited,
            "clients_withheld": self.peers.counters.withheld,
            "clients_evicted": self.peers.counters.evicted,
            "forwarded": self.forwarded,
            "send_errors": self.send_errors,
        }

    def close(self) -> None:
        """Close the socket and every log (idempotent)."""
        for log in self.logs.values():
            if log.fd >= 0:
                os.close(log.fd)
                log.fd = -1
        self.sock.close()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gcs_tools.fleet.hub``: record (and relay) until SIGINT/SIGTERM."""
    parser = argparse.ArgumentParser(prog="python -m gcs_tools.fleet.hub", description=__doc__.split("\n")[0])
    parser.add_argument("--listen", default="udp:0.0.0.0:14550", help="udp:HOST:PORT to bind")
    parser.add_argument("--out", required=True, type=Path, help="folder for the .tlog files")
    parser.add_argument("--fleet", help="fleet file: which system ids are the fleet's (default: all but clients)")
    parser.add_argument("--no-relay", action="store_true", help="record only")
    parser.add_argument("--summary", type=Path, help="write the JSON summary here (default: OUT/hub_summary.json)")
    parser.add_argument("--duration", type=float, help="stop after this many wall seconds")
    args = parser.parse_args(argv)
    try:
        listen = parse_udp_endpoint(args.listen)
    except ValueError as exc:
        print(f"hub: --listen {exc}", file=sys.stderr)
        return 2
    systems = HubSystems()
    if args.fleet:
        from heliform.config import ConfigError

        try:
            systems = HubSystems.from_fleet(args.fleet)
        except (ConfigError, OSError) as exc:
            print(f"hub: {exc}", file=sys.stderr)
            return 2
    try:
        hub = Hub(listen, args.out, systems, relay=not args.no_relay)
    except OSError as exc:
        print(f"hub: cannot listen on {args.listen}: {exc.strerror or exc}", file=sys.stderr)
        return 1

    def on_signal(signum: int, _frame: object) -> None:
        print(f"hub: stopped by {signal.Signals(signum).name}", file=sys.stderr, flush=True)
        hub.stop()

    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, on_signal)
    print(f"ready: hub on udp {hub.listen[0]}:{hub.listen[1]}, logs in {args.out}"
          f"{'' if hub.relay else ' (record only)'}", flush=True)
    try:
        hub.serve(args.duration)
    finally:
        summary = hub.summary()
        hub.close()
        (args.summary or args.out / "hub_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
