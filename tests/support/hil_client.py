"""A minimal test controller for the world's HIL links (tests and measurements only).

:class:`FakeController` speaks MAVLink 2 over a real socket like a flight controller would:
it connects (TCP) or sends (UDP) to the world's port, sends a HEARTBEAT first, and answers
every ``ODOMETRY`` with a ``HIL_ACTUATOR_CONTROLS`` of the same ``time_usec``, by default the
hover trim of the true airframe normalised with :func:`heliform.hil.inputs_to_controls`.
It parses with pymavlink's own parser, independently of ``sitl.hil_link``.

:class:`FakeFleet` runs one per participant of a fleet in one background thread. As a script it
is the fake side of the world benchmark::

    heli-sitl serve --config FLEET.toml --duration 10 &
    python -m tests.support.hil_client --config FLEET.toml
"""

from __future__ import annotations

import argparse
import random
import select
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from heliform.fleet import Fleet, load_fleet
from heliform.hil import HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP, MAV_MODE_FLAG_SAFETY_ARMED, inputs_to_controls
from heliform.link.counters import LinkCounters
from heliform.link.frames import FrameReader
from sitl.trim import hover_trim

#: policy(t_us) -> (controls or None to stay silent, delay_s before answering)
Policy = Callable[[int], tuple[list[float] | None, float]]
_ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY


class _TimeOnly:
    """What the lean client keeps of an ODOMETRY: its time."""

    def __init__(self, time_usec: int) -> None:
        self.time_usec = time_usec


def trim_controls(fleet: Fleet, thrust_factor: float = 1.0) -> list[float]:
    """Hover trim of the fleet's true airframe as the 16 normalised channels."""
    a = fleet.scenario.true_airframe
    u = list(hover_trim(a).inputs())
    u[0] *= thrust_factor
    return inputs_to_controls(u, a) + [0.0] * 12


class FakeController:
    """One fake controller on one link.

    Parameters
    ----------
    host, port : str, int
        The world's address for this participant.
    system_id : int
        Sent in every header.
    controls : list of 16 float
        What to answer.
    transport : {"tcp", "udp"}
    policy : callable, optional
        ``policy(t_us) -> (controls or None, delay_s)``; overrides ``controls``.
    decode : bool
        Decode every message with pymavlink's parser (default). False: split frames with
        :class:`heliform.link.frames.FrameReader` and read only the ODOMETRY ``time_usec`` (the lean
        client of the benchmark).
    noise : callable, optional
        ``noise(t_us) -> bytes`` sent just before the answer for ``t_us`` (malformed input tests).

    Attributes
    ----------
    odometry_us, odometry_wall : list
        ``time_usec`` of every ODOMETRY received and the ``time.monotonic()`` of its arrival.
    answers : list of (int, float)
        ``(time_usec, time.monotonic())`` of every answer sent.
    """

    def __init__(self, host: str, port: int, system_id: int, controls: list[float], transport: str = "tcp",
                 policy: Policy | None = None, decode: bool = True,
                 noise: Callable[[int], bytes] | None = None) -> None:
        self.addr = (host, port)
        self.system_id = system_id
        self.controls = list(controls)
        self.transport = transport
        self.policy = policy
        self.mav = mavlink.MAVLink(None, system_id, 1)
        self.parser = mavlink.MAVLink(None)
        self.sock: socket.socket | None = None
        self.odometry_us: list[int] = []
        self.odometry_wall: list[float] = []
        self.answers: list[tuple[int, float]] = []
        self.noise = noise
        self.last_odometry = None
        self.counts: dict[str, int] = {}
        self.statustexts: list[str] = []
        self.pending: list[tuple[float, int, bytes]] = []
        self.paused = False
        self.decode = decode
        self.ended = False  # the world closed the connection
        self._frames = FrameReader(LinkCounters())

    def connect(self, timeout: float = 10.0) -> None:
        """Connect (retrying while the world is not listening yet) and send the HEARTBEAT."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                if self.transport == "tcp":
                    s = socket.create_connection(self.addr, timeout=1.0)
                    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                else:
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    s.connect(self.addr)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        s.setblocking(False)
        self.sock = s
        self.ended = False
        self.heartbeat()

    def heartbeat(self) -> None:
        """Send one HEARTBEAT (helicopter, generic autopilot, armed, active)."""
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_GENERIC,
                                            MAV_MODE_FLAG_SAFETY_ARMED, 0, mavlink.MAV_STATE_ACTIVE).pack(self.mav))

    def send(self, data: bytes) -> None:
        """Send raw bytes (blocking briefly only if the socket is full)."""
        sock = self.sock
        if sock is None:
            return
        try:
            sent = sock.send(data)
        except BlockingIOError:
            sent = 0
        except OSError:
            return
        if sent < len(data):
            sock.setblocking(True)
            try:
                sock.sendall(data[sent:])
            except OSError:
                pass
            finally:
                sock.setblocking(False)

    def reply(self, t_us: int, controls: list[float]) -> bytes:
        """The HIL_ACTUATOR_CONTROLS answer for ``t_us``."""
        return self.mav.hil_actuator_controls_encode(
            t_us, controls, MAV_MODE_FLAG_SAFETY_ARMED, HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP).pack(self.mav)

    def on_readable(self) -> bool:
        """Read and answer; False when the world closed the connection."""
        try:
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:
            return False
        if not data:
            return False
        out = []
        now = time.monotonic()
        if self.decode:
            messages = [(m.get_type(), m) for m in self.parser.parse_buffer(data) or []]
        else:
            messages = [("ODOMETRY", _TimeOnly(int.from_bytes(p[:8], "little"))) if i == _ODOMETRY else ("", None)
                        for i, _, _, p in self._frames.feed(data)]
        for kind, msg in messages:
            self.counts[kind] = self.counts.get(kind, 0) + 1
            if kind == "ODOMETRY":
                t_us = msg.time_usec
                self.odometry_us.append(t_us)
                self.odometry_wall.append(now)
                self.last_odometry = msg
                if self.paused:
                    continue
                controls, delay = (self.controls, 0.0) if self.policy is None else self.policy(t_us)
                if controls is None:
                    continue
                frame = self.reply(t_us, controls)
                if self.noise is not None:
                    frame = self.noise(t_us) + frame
                if delay > 0.0:
                    self.pending.append((now + delay, t_us, frame))
                else:
                    out.append(frame)
                    self.answers.append((t_us, now))
            elif kind == "STATUSTEXT":
                self.statustexts.append(msg.text)
        if out:
            self.send(b"".join(out))
        return True

    def due(self, now: float) -> float | None:
        """Send delayed answers that are due; return the next due time."""
        keep = []
        for item in self.pending:
            when, t_us, frame = item
            if when <= now:
                self.answers.append((t_us, time.monotonic()))
                self.send(frame)
            else:
                keep.append(item)
        self.pending = keep
        return min((item[0] for item in keep), default=None)

    def close(self) -> None:
        """Close the socket."""
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class FakeFleet:
    """Fake controllers for every participant of a fleet, served by one thread.

    Parameters
    ----------
    fleet : Fleet
    controls : list of 16 float, optional
        Answer of every follower (default: the true airframe's hover trim); the leader answers zeros.
    policies : dict of int to Policy, optional
        Per system id.
    only : list of int, optional
        System ids to run (default: every follower and the leader).
    decode : bool
        Full pymavlink decoding (see :class:`FakeController`).
    noises : dict of int to callable, optional
        Per system id, see :class:`FakeController`.
    """

    def __init__(self, fleet: Fleet, controls: list[float] | None = None,
                 policies: dict[int, Policy] | None = None, only: list[int] | None = None,
                 decode: bool = True, noises: dict[int, Callable[[int], bytes]] | None = None) -> None:
        controls = controls if controls is not None else trim_controls(fleet)
        policies = policies or {}
        noises = noises or {}
        ids = only if only is not None else [*fleet.system_ids, fleet.leader_system_id]
        self.clients = {
            sid: FakeController(fleet.world_host, fleet.plant_port(sid), sid,
                                [0.0] * 16 if sid == fleet.leader_system_id else controls,
                                fleet.transport, policies.get(sid), decode, noises.get(sid))
            for sid in ids
        }
        self._stop = False
        self._thread: threading.Thread | None = None

    def __getitem__(self, system_id: int) -> FakeController:
        return self.clients[system_id]

    def start(self, timeout: float = 10.0) -> FakeFleet:
        """Connect every client, then serve them in a background thread."""
        for c in self.clients.values():
            c.connect(timeout)
        self._thread = threading.Thread(target=self.serve, daemon=True)
        self._thread.start()
        return self

    def serve(self, idle_exit_s: float | None = None) -> None:
        """Answer until :meth:`stop`, until every world connection closed, or (UDP has no end of
        stream) until nothing arrived for ``idle_exit_s`` seconds after the first message.

        The set of sockets is rebuilt every round, so a test may reconnect a client
        (:meth:`FakeController.connect`) while this runs.
        """
        last_rx = None
        while not self._stop:
            live = {c.sock: c for c in self.clients.values() if c.sock is not None and not c.ended}
            if not live:
                break
            now = time.monotonic()
            if idle_exit_s is not None and last_rx is not None and now - last_rx > idle_exit_s:
                break
            nexts = [t for c in live.values() if (t := c.due(now)) is not None]
            timeout = 0.05 if not nexts else max(0.0, min(min(nexts) - now, 0.05))
            try:
                ready, _, _ = select.select(list(live), [], [], timeout)
            except (OSError, ValueError):  # a socket was closed under us
                continue
            if ready:
                last_rx = now
            for s in ready:
                c = live[s]
                if c.sock is s and not c.on_readable():
                    c.ended = True

    def stop(self) -> None:
        """Stop serving, read what is still in the sockets (the world's last messages, sent just
        before it ended), and close every socket."""
        self._stop = True
        if self._thread is not None:
            self._thread.join(5.0)
        for c in self.clients.values():
            while c.sock is not None and not c.ended and select.select([c.sock], [], [], 0.05)[0]:
                if not c.on_readable():
                    break
            c.close()

    def __enter__(self) -> FakeFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def free_base_port(leader_id: int = 100, n: int = 4, seed: int | None = None) -> int:
    """A base port with ``base .. base + n - 1`` and ``base + leader_id - 1`` free for TCP and UDP."""
    rng = random.Random(seed)
    for _ in range(200):
        base = rng.randrange(20000, 32000 - leader_id)
        ports = [base + i for i in range(n)] + [base + leader_id - 1]
        try:
            for port in ports:
                for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
                    with socket.socket(socket.AF_INET, kind) as s:
                        s.bind(("127.0.0.1", port))
        except OSError:
            continue
        return base
    raise RuntimeError("no free port range found")


def write_fleet(folder: Path, *, scenario: str = "paper", clock: str = "lockstep", speed: float = 0.0,
                transport: str = "tcp", step_timeout_s: float = 2.0, on_timeout: str = "fail",
                gcs_port: int | None = None, base_port: int | None = None, extra: str = "",
                exchange: str = "every_step") -> Path:
    """Write a FLEET.toml on free loopback ports; return its path (states exchanged at every step
    unless ``exchange = "due"``, so the fake controllers see the whole clock)."""
    base = base_port if base_port is not None else free_base_port()
    gcs = f'endpoints = ["udp:127.0.0.1:{gcs_port}"]' if gcs_port else "endpoints = []"
    text = (f'[fleet]\nscenario = "{scenario}"\nclock = "{clock}"\nspeed = {speed}\n\n'
            f'[world]\nhost = "127.0.0.1"\ntransport = "{transport}"\nbase_port = {base}\n'
            f'step_timeout_s = {step_timeout_s}\non_timeout = "{on_timeout}"\nexchange = "{exchange}"\n\n'
            f'[gcs]\n{gcs}\n{extra}')
    path = Path(folder) / "FLEET.toml"
    path.write_text(text, encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    """Serve fake controllers for a fleet until the world closes the links (or, UDP, goes quiet for 3 s)."""
    parser = argparse.ArgumentParser(prog="python -m tests.support.hil_client", description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="fleet file")
    parser.add_argument("--connect-timeout", type=float, default=30.0)
    parser.add_argument("--decode", action="store_true", help="decode every message with pymavlink (slower)")
    args = parser.parse_args(argv)
    fleet = load_fleet(args.config)
    fake = FakeFleet(fleet, decode=args.decode)
    for c in fake.clients.values():
        c.connect(args.connect_timeout)
    start = time.perf_counter()
    fake.serve(idle_exit_s=3.0)
    wall = time.perf_counter() - start
    n = max(len(c.odometry_us) for c in fake.clients.values())
    print(f"answered {n} exchanges on {len(fake.clients)} links in {wall:.3f} s", file=sys.stderr)
    fake.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
