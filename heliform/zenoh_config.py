"""Zenoh session configurations: scouting off, every endpoint explicit, a short lease.

Shared by every heliform process that opens a Zenoh session: the flight controllers'
neighbour links (:mod:`fcs.neighbours`), the embedded router (:mod:`gcs_tools.fleet.router`) and the
worlds' fleet clock (:mod:`sitl.fleet_clock`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

import zenoh

if TYPE_CHECKING:
    from heliform.zenoh_security import SessionSecurity

__all__ = ["DEFAULT_LEASE_MS", "lockstep_publisher_options", "zenoh_config"]

#: Transport lease advertised by every session, ms. A process that stops answering is declared
#: gone (its liveliness token deleted) after about this long; Zenoh's default is 10000.
DEFAULT_LEASE_MS = 1000


def zenoh_config(
    mode: str,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    lease_ms: int = DEFAULT_LEASE_MS,
    connect_timeout_s: float = 0.0,
    security: SessionSecurity | None = None,
) -> zenoh.Config:
    """A Zenoh session configuration with scouting off and every endpoint explicit.

    Parameters
    ----------
    mode : {"client", "peer", "router"}
        Session mode.
    listen : sequence of str
        Endpoints to listen on, e.g. ``"tcp/127.0.0.1:7447"``. Always explicit (Zenoh's default
        binds every interface); empty for a client.
    connect : sequence of str
        Endpoints to connect to (the routers, for a client).
    lease_ms : int
        Transport lease this session advertises, ms (``transport.link.tx.lease``). Its peers
        close the link, and delete its liveliness tokens, when nothing arrived for this long.
        Keep-alives go out every lease / 4.
    connect_timeout_s : float
        0: fail at once when no ``connect`` endpoint answers. Otherwise keep retrying (every
        50 ms growing to 500 ms) for this long, s, before failing.
    security : SessionSecurity, optional
        Credentials, TLS files and access control of this session
        (:mod:`heliform.zenoh_security`); None: none (plain ``tcp/``, no authentication).

    Returns
    -------
    zenoh.Config
    """
    if mode not in ("client", "peer", "router"):
        raise ValueError(f"mode {mode!r}: use client, peer or router")
    if lease_ms < 100:
        raise ValueError(f"lease_ms {lease_ms} below 100 ms")
    conn: dict[str, object] = {"endpoints": list(connect)}
    if connect_timeout_s > 0.0:
        conn.update(
            timeout_ms=max(1, round(connect_timeout_s * 1000)),
            exit_on_failure=True,
            retry={"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 1.5},
        )
    elif mode != "client" and connect:
        # a router (or peer) retries its connect endpoints for as long as it runs (Zenoh's
        # default for these modes), here at most 1 s apart instead of 4 s: after a lost link
        # between hosts the routers are joined again within about a second of its return
        conn["retry"] = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 1.5}
    doc = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": conn,
        # delay 0: with scouting off there is nothing to wait for (a router otherwise waits 0.5 s)
        "scouting": {"delay": 0, "multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": int(lease_ms)}}},
    }
    if security is not None:
        _merge(doc, security.config())
    return zenoh.Config.from_json5(json.dumps(doc))


def _merge(into: dict, extra: dict) -> None:
    """Merge the nested dict ``extra`` into ``into`` (``extra`` wins on a leaf)."""
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def lockstep_publisher_options() -> dict:
    """``declare_publisher`` options of every sample the lockstep waits for (neighbour states,
    the worlds' fleet clock): blocking congestion control (never drop one), reliable, high
    priority, express (no batching delay)."""
    return {"congestion_control": zenoh.CongestionControl.BLOCK, "reliability": zenoh.Reliability.RELIABLE,
            "priority": zenoh.Priority.INTERACTIVE_HIGH, "express": True}
