"""The fleet's embedded Zenoh router.

There is no ``zenohd`` binary on PyPI or in Debian, so a Python session opened in router mode
(``eclipse-zenoh``, already a dependency) is the router: every heli-fcs process and the leader
connect to it as clients. In a container deployment the official router image
(``eclipse/zenoh``, port 7447/tcp) can take its place; nothing else changes.

Usage::

    python -m gcs_tools.router --listen tcp/127.0.0.1:7447 [--listen ...] [--connect tcp/HOST:7447] [--lease-ms 1000]
    python -m gcs_tools.router --fleet FLEET.toml      # [zenoh] router_listen of the fleet file

It prints one line starting with ``ready`` to stdout once it listens, runs until SIGINT or
SIGTERM, then closes the session and exits 0 (1 with a message on stderr if it cannot listen).
Scouting is off and the listen endpoints are explicit (never every interface by default).
In process (tests, the launcher): :func:`start_router`.
"""

from __future__ import annotations

import argparse
import signal
import socket
import sys
from collections.abc import Sequence

import zenoh

from fcs.neighbours import DEFAULT_LEASE_MS, zenoh_config

__all__ = ["DEFAULT_LISTEN", "Router", "main", "start_router"]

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


def start_router(listen: Sequence[str], lease_ms: int = DEFAULT_LEASE_MS, connect: Sequence[str] = ()) -> Router:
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

    Raises
    ------
    zenoh.ZError
        An endpoint cannot be bound (in use, bad address).
    """
    if not listen:
        raise ValueError("a router needs at least one listen endpoint")
    return Router(zenoh.open(zenoh_config("router", listen=listen, connect=connect, lease_ms=lease_ms)), listen)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gcs_tools.router``: serve until SIGINT/SIGTERM; 0 on a clean stop."""
    parser = argparse.ArgumentParser(prog="python -m gcs_tools.router", description=__doc__.split("\n")[0])
    parser.add_argument("--listen", action="append", help=f"endpoint to listen on (repeatable; {DEFAULT_LISTEN})")
    parser.add_argument("--connect", action="append", default=[],
                        help="another host's router to connect to (repeatable)")
    parser.add_argument("--fleet", help="fleet file whose [zenoh] router_listen to use")
    parser.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="transport lease, ms")
    args = parser.parse_args(argv)
    listen = list(args.listen or [])
    if args.fleet:
        from heliform.config import ConfigError
        from heliform.fleet import load_fleet

        try:
            listen += [e for e in load_fleet(args.fleet).zenoh_router_listen if e not in listen]
        except (ConfigError, OSError) as exc:
            print(f"router: {exc}", file=sys.stderr)
            return 1
    listen = listen or [DEFAULT_LISTEN]

    # Stop signals: a no-op Python handler (so no thread, Zenoh's or a library's, dies of the
    # default action) and a wakeup fd, into which the C-level handler writes the signal number
    # whichever thread received it; the main thread sleeps reading it (no polling).
    wake_r, wake_w = socket.socketpair()
    wake_w.setblocking(False)
    signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: None)
    try:
        router = start_router(listen, lease_ms=args.lease_ms, connect=args.connect)
    except (zenoh.ZError, ValueError) as exc:
        print(f"router: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 1
    print(f"ready: zenoh router {router.zid} listening on {' '.join(router.listen)}", flush=True)
    received = wake_r.recv(1)[0]
    router.close()
    print(f"router: stopped by {signal.Signals(received).name}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
