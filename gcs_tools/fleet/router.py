"""The fleet's embedded Zenoh router.

There is no ``zenohd`` binary on PyPI or in Debian, so a Python session opened in router mode
(``eclipse-zenoh``, already a dependency) is the router: every heli-fcs process and the leader
connect to it as clients. In a container deployment the official router image
(``eclipse/zenoh``, port 7447/tcp) can take its place; nothing else changes.

Usage::

    python -m gcs_tools.fleet.router --listen tcp/127.0.0.1:7447 [--listen ...] [--connect tcp/HOST:7447]
        [--lease-ms 1000]
    python -m gcs_tools.fleet.router --fleet FLEET.toml   # the fleet file's [zenoh] router_listen, router_connect

It prints one line starting with ``ready`` to stdout once it listens, runs until SIGINT or
SIGTERM, then closes the session and exits 0 (1 with a message on stderr if it cannot listen).
Scouting is off and the listen endpoints are explicit (never every interface by default).
In process (tests, the launcher): :func:`start_router`.

With the fleet file's ``[zenoh.security]`` (``docs/security.md``) the router checks every
client's user and password against the fleet's ``users.txt``, serves TLS on its ``tls/``
endpoints, and enforces the fleet's access control (:func:`heliform.zenoh_security.access_control`).
Zenoh drops a denied message silently; with ``audit`` on (the default with ``acl``) this
process reads Zenoh's trace of its access control (target ``zenoh::net::routing::interceptor::
access_control``, the only place a denial shows) and prints, to stdout::

    router: session 1a2b3c4d is vehicle5 (tcp, lo)                          # once per session
    router: denied put (ingress) on heliform/demo/vehicle/2/state by vehicle5 (session 1a2b3c4d), 1 so far
    router: access control denied 7 messages: 7 put on heliform/demo/vehicle/2/state by vehicle5   # on stop

(a denial line for each of the first 10 of a kind, then at 100, 1000, ...), see :class:`AclAudit`.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import sys
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TextIO

import zenoh

from heliform.zenoh_config import DEFAULT_LEASE_MS, zenoh_config

if TYPE_CHECKING:
    from heliform.zenoh_security import SessionSecurity

__all__ = ["ACL_LOG_TARGET", "DEFAULT_LISTEN", "AclAudit", "Router", "main", "start_router"]

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


class Router:
    """A running router-mode Zenoh session (close it, or use it as a context manager).

    Attributes
    ----------
    listen : tuple of str
        The endpoints it listens on.
    zid : str
        Its Zenoh id.
    """

    def __init__(self, session: zenoh.Session, listen: Sequence[str]):
        self._session = session
        self.listen = tuple(listen)
        self.zid = str(session.zid())

    @property
    def closed(self) -> bool:
        return self._session.is_closed()

    def close(self) -> None:
        """Close the session (idempotent); connected clients lose their links."""
        if not self._session.is_closed():
            self._session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_router(listen: Sequence[str], lease_ms: int = DEFAULT_LEASE_MS, connect: Sequence[str] = (),
                 security: SessionSecurity | None = None) -> Router:
    """Open a router-mode session listening on ``listen``; returns once it listens.

    Parameters
    ----------
    listen : sequence of str
        Endpoints, e.g. ``["tcp/127.0.0.1:7447"]``.
    lease_ms : int
        Transport lease the router advertises, ms: clients drop it this long after it stops
        answering.
    connect : sequence of str
        Other routers to connect to (one router per host, docs/deploy.md "Several hosts"). A
        router keeps trying them, at start and after a lost link, for as long as it runs
        (Zenoh's router defaults: no connect timeout, no exit on failure).
    security : SessionSecurity, optional
        Users dictionary, TLS certificate and key, access control
        (:meth:`heliform.zenoh_security.ZenohSecurity.router_session`).

    Raises
    ------
    zenoh.ZError
        An endpoint cannot be bound (in use, bad address), or a security file is unusable.
    """
    if not listen:
        raise ValueError("a router needs at least one listen endpoint")
    return Router(zenoh.open(zenoh_config("router", listen=listen, connect=connect, lease_ms=lease_ms,
                                          security=security)), listen)


#: Zenoh's tracing target of its access control: the only place a denied message is reported.
ACL_LOG_TARGET = "zenoh::net::routing::interceptor::access_control"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_CACHING = re.compile(r"ThreadId\((\d+)\).*access_control: ACL \((ingress|egress)\): caching permissions for `([^`]*)`")
_DECISION = re.compile(r"ThreadId\((\d+)\).*access_control: (Using cached result: )?([0-9a-f]+)(?: on (\S+))? "
                       r"is (un)?authorized to (.+?) \((ingress|egress)\) on (\S+)\s*$")
#: Zenoh's log names of message kinds -> the access-control configuration's names.
_ACL_NAMES = {"declare_liveliness_token": "liveliness_token", "undeclare_liveliness_token": "liveliness_token"}
_USERNAME = re.compile(r"Username\(([^)]*)\)")
_TRANSPORT = re.compile(r"Transport\(([^)]*)\)")
_INTERFACE = re.compile(r"Interface\(([^)]*)\)")


class AclAudit:
    """Counts and reports the messages the router's access control denied.

    Fed Zenoh's trace lines of :data:`ACL_LOG_TARGET` (one :meth:`feed` per line). Zenoh logs a
    decision for every message it filters, allowed or denied, plus a burst of one decision per
    message kind when it caches the permissions of a newly declared key expression (those are
    not messages and are not counted). Allowed decisions are dropped; the first decision seen of
    each session names its authenticated user (printed once).

    Parameters
    ----------
    out : text stream
        Where the report lines go.
    verbose_first : int
        Denials of one kind (user, message, flow, key) printed one by one; later ones at 100,
        1000, ...

    Attributes
    ----------
    denied : dict of (str, str, str, str) to int
        Denied messages by (user, message, flow, key); user ``"?"`` when unauthenticated.
    sessions : dict of str to str
        Authenticated user of each session seen, by Zenoh id.
    """

    def __init__(self, out: TextIO, verbose_first: int = 10):
        self.out = out
        self.verbose_first = verbose_first
        self.denied: dict[tuple[str, str, str, str], int] = {}
        self.sessions: dict[str, str] = {}
        self._burst: dict[str, tuple[str, str, set[str]]] = {}
        self._lock = threading.Lock()

    def feed(self, line: str) -> None:
        """One trace line (ANSI colours allowed); other lines are ignored."""
        line = _ANSI.sub("", line)
        caching = _CACHING.search(line)
        if caching:
            self._burst[caching.group(1)] = (caching.group(2), caching.group(3), set())
            return
        decision = _DECISION.search(line)
        if decision is None:
            return
        thread, cached, zid, subject, denied, action, flow, key = decision.groups()
        message = action.lower().replace("declare/undeclare ", "declare ").replace(" ", "_")
        message = _ACL_NAMES.get(message, message)
        if subject is not None and zid not in self.sessions:
            user_match = _USERNAME.search(subject)
            self.sessions[zid] = user_match.group(1) if user_match else "?"
            transport, interface = _TRANSPORT.search(subject), _INTERFACE.search(subject)
            self._print(f"router: session {zid[:8]} is {self.sessions[zid]} "
                        f"({transport.group(1).lower() if transport else '?'}, "
                        f"{interface.group(1) if interface else '?'})")
        burst = self._burst.get(thread)
        if not cached and burst is not None and burst[0] == flow and burst[1] == key and message not in burst[2]:
            burst[2].add(message)  # a cached permission of a declared key expression, not a message
            return
        self._burst.pop(thread, None)
        if not denied:
            return
        user = self.sessions.get(zid, "?")
        kind = (user, message, flow, key)
        with self._lock:
            count = self.denied[kind] = self.denied.get(kind, 0) + 1
        if count <= self.verbose_first or _power_of_ten(count):
            self._print(f"router: denied {message} ({flow}) on {key} by {user} (session {zid[:8]}), {count} so far")

    @property
    def total(self) -> int:
        """Denied messages so far."""
        with self._lock:
            return sum(self.denied.values())

    def summary(self) -> str:
        """``router: access control denied N messages: ...`` (``N = 0``: none)."""
        with self._lock:
            kinds = sorted(self.denied.items(), key=lambda item: -item[1])
        parts = [f"{n} {message} on {key} by {user}" for (user, message, _flow, key), n in kinds]
        total = sum(n for _, n in kinds)
        return f"router: access control denied {total} messages" + (f": {'; '.join(parts)}" if parts else "")

    def _print(self, text: str) -> None:
        print(text, file=self.out, flush=True)


def _power_of_ten(n: int) -> bool:
    while n >= 10 and n % 10 == 0:
        n //= 10
    return n == 1


def _start_audit(audit: AclAudit) -> Callable[[], None]:
    """Route this process's fd 1 (where Zenoh's log goes) through ``audit``; Python's stdout keeps
    the original stream. Lines of other targets pass through unchanged. Returns the function
    that ends it once every line written so far has been read (call it after closing the router)."""
    original = os.dup(1)
    read_end, write_end = os.pipe()
    os.dup2(write_end, 1)
    os.close(write_end)
    sys.stdout = audit.out = os.fdopen(original, "w", buffering=1)
    directive = f"{ACL_LOG_TARGET}=trace"
    os.environ["RUST_LOG"] = f"{os.environ['RUST_LOG']},{directive}" if os.environ.get("RUST_LOG") else \
        f"warn,{directive}"
    zenoh.try_init_log_from_env()

    def pump() -> None:
        with os.fdopen(read_end, "r", errors="replace") as stream:
            for line in stream:
                if ACL_LOG_TARGET in line:
                    audit.feed(line)
                else:
                    audit.out.write(line)

    thread = threading.Thread(target=pump, name="acl-audit", daemon=True)
    thread.start()

    def drain() -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)  # the pipe's only write end: the pump reads what is left, then EOF
        os.close(devnull)
        thread.join(5.0)

    return drain


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gcs_tools.fleet.router``: serve until SIGINT/SIGTERM; 0 on a clean stop."""
    parser = argparse.ArgumentParser(prog="python -m gcs_tools.fleet.router", description=__doc__.split("\n")[0])
    parser.add_argument("--listen", action="append", help=f"endpoint to listen on (repeatable; {DEFAULT_LISTEN})")
    parser.add_argument("--connect", action="append", default=[],
                        help="another host's router to connect to (repeatable)")
    parser.add_argument("--fleet", help="fleet file whose [zenoh] router_listen (and router_connect) to use")
    parser.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="transport lease, ms")
    args = parser.parse_args(argv)
    listen = list(args.listen or [])
    security, audit = None, None
    if args.fleet:
        from heliform.config import ConfigError
        from heliform.fleet import load_fleet

        try:
            fleet = load_fleet(args.fleet)
            listen += [e for e in fleet.zenoh_router_listen if e not in listen]
            args.connect += [e for e in fleet.zenoh_router_connect if e not in args.connect]
            if fleet.zenoh_security is not None:
                security = fleet.zenoh_security.router_session(fleet.key_prefix(), fleet.system_ids,
                                                               fleet.leader_system_id)
                audit = AclAudit(sys.stdout) if fleet.zenoh_security.acl and fleet.zenoh_security.audit else None
        except (ConfigError, OSError) as exc:
            print(f"router: {exc}", file=sys.stderr)
            return 1
    listen = listen or [DEFAULT_LISTEN]
    drain = _start_audit(audit) if audit is not None else None

    # Stop signals: a no-op Python handler (so no thread, Zenoh's or a library's, dies of the
    # default action) and a wakeup fd, into which the C-level handler writes the signal number
    # whichever thread received it; the main thread sleeps reading it (no polling).
    wake_r, wake_w = socket.socketpair()
    wake_w.setblocking(False)
    signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: None)
    try:
        router = start_router(listen, lease_ms=args.lease_ms, connect=args.connect, security=security)
    except (zenoh.ZError, ValueError) as exc:
        print(f"router: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 1
    guarded = "" if security is None else " (" + ", ".join(
        what for what, on in (("authentication", security.users_file is not None),
                              ("tls", security.listen_cert is not None),
                              ("access control", security.access_control is not None),
                              ("audit", audit is not None)) if on) + ")"
    print(f"ready: zenoh router {router.zid} listening on {' '.join(router.listen)}{guarded}", flush=True)
    received = wake_r.recv(1)[0]
    router.close()
    if audit is not None and drain is not None:
        drain()
        print(audit.summary(), flush=True)
    print(f"router: stopped by {signal.Signals(received).name}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
