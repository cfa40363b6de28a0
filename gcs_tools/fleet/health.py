"""Container health probe: is this container's heliform process answering?

Run inside the container (the image's ``HEALTHCHECK``); the role and the fleet file come from
the environment the compose file sets, or from the command line::

    python -m gcs_tools.fleet.health                       # HELIFORM_ROLE, HELIFORM_FLEET, HELIFORM_ID
    python -m gcs_tools.fleet.health --role fcs --config FLEET.toml --id 3 [--timeout 5]

Healthy when, by role:

- ``fcs``, ``leader``: a MAVLink ``HEARTBEAT`` of its system id arrives on its API port,
  ``127.0.0.1:(api_base_port + id)``, within ``--timeout`` s. Every node streams there, so the
  probe hears the node's own loop, not just its process;
- ``world``: every HIL port (``base_port + id - 1``, TCP listening or UDP bound) is open.
  Nothing connects to it: a new connection would replace the flight controller's;
- ``router``: every ``[zenoh] router_listen`` TCP port is listening (no Zenoh handshake);
- ``gcs``: the ground-station hub's UDP port (the first ``[gcs] endpoints`` entry) is bound;
- no role: the package imports (a one-off container such as ``heli-fleet sim``).

Sockets are read from ``/proc/net/{tcp,tcp6,udp,udp6}``, which show this network namespace's
(this container's) sockets only. Exit 0 healthy, 1 unhealthy (the reason on stdout, which Docker
keeps in ``docker inspect``), 2 a usage or configuration error.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["ROLES", "heartbeat_seen", "main", "open_ports"]

ROLES = ("fcs", "leader", "world", "router", "gcs")
_TCP_LISTEN = "0A"


def open_ports(kind: str, proc_net: Path = Path("/proc/net")) -> set[int]:
    """Local ports of this namespace's ``kind`` ("tcp": listening, "udp": bound) sockets."""
    ports: set[int] = set()
    for name in (kind, f"{kind}6"):
        try:
            lines = (proc_net / name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) < 4 or (kind == "tcp" and fields[3] != _TCP_LISTEN):
                continue
            ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def heartbeat_seen(port: int, system_id: int, timeout_s: float) -> str | None:
    """Wait on ``127.0.0.1:port`` for a HEARTBEAT from ``system_id``; None when one came, else why not."""
    from pymavlink.dialects.v20 import common as mavlink

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", port))
    except OSError as exc:
        sock.close()
        return f"cannot bind 127.0.0.1:{port}: {exc.strerror or exc}"
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    end = time.monotonic() + timeout_s
    others = 0
    try:
        while (left := end - time.monotonic()) > 0:
            sock.settimeout(left)
            try:
                data = sock.recv(65536)
            except TimeoutError:
                break
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == system_id:
                    return None
                others += 1
    finally:
        sock.close()
    return f"no HEARTBEAT from system {system_id} on 127.0.0.1:{port} within {timeout_s:g} s ({others} other messages)"


def _port_of(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


def check(role: str, config: str, system_id: int | None, timeout_s: float) -> str | None:
    """None when the role's process is answering, else the reason."""
    from heliform.fleet import load_fleet

    fleet = load_fleet(config)
    if role in ("fcs", "leader"):
        sid = fleet.leader_system_id if role == "leader" else system_id
        if sid is None:
            raise ValueError("role fcs needs --id (or HELIFORM_ID)")
        return heartbeat_seen(fleet.api_base_port + sid, sid, timeout_s)
    if role == "world":
        wanted = {fleet.plant_port(s) for s in (*fleet.system_ids, fleet.leader_system_id)}
        missing = wanted - open_ports(fleet.transport)
        return f"world {fleet.transport} ports not open: {sorted(missing)}" if missing else None
    if role == "router":
        wanted = {_port_of(e) for e in fleet.zenoh_router_listen}
        missing = wanted - open_ports("tcp")
        return f"router not listening on tcp ports {sorted(missing)}" if missing else None
    port = fleet.gcs_addresses[0][1]
    return None if port in open_ports("udp") else f"ground-station hub not bound on udp port {port}"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gcs_tools.fleet.health``: exit 0 healthy, 1 unhealthy, 2 usage error."""
    parser = argparse.ArgumentParser(prog="python -m gcs_tools.fleet.health", description=__doc__.split("\n")[0])
    parser.add_argument("--role", default=os.environ.get("HELIFORM_ROLE") or None, choices=ROLES)
    parser.add_argument("--config", default=os.environ.get("HELIFORM_FLEET"), help="fleet file")
    parser.add_argument("--id", type=int, default=int(os.environ["HELIFORM_ID"]) if os.environ.get("HELIFORM_ID")
                        else None, help="follower system id (role fcs)")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a heartbeat")
    args = parser.parse_args(argv)
    if args.role is None:
        import heliform  # noqa: F401 - the image is usable

        print("healthy: no role (HELIFORM_ROLE unset); the package imports")
        return 0
    if not args.config:
        print("health: a role needs --config or HELIFORM_FLEET", file=sys.stderr)
        return 2
    from heliform.config import ConfigError

    try:
        reason = check(args.role, args.config, args.id, args.timeout)
    except (ConfigError, OSError, ValueError) as exc:
        print(f"health: {exc}", file=sys.stderr)
        return 2
    if reason is not None:
        print(f"unhealthy: {args.role}: {reason}")
        return 1
    print(f"healthy: {args.role}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
