"""Who holds a vehicle's HIL link: one controller at a time, the refusals of a second one, and the
link's counters (:class:`HilCounters`).

A TCP link is *held* by the controller that sent its HEARTBEAT, until its connection is closed
(seen at once: a peek at the socket) or the world declares it dead (:meth:`sitl.hil_link.HilLink.release`,
when the controller timed out and was dropped). A connection that has not sent its HEARTBEAT
holds nothing: the next one replaces it. A new connection while the link is held is refused:
closed at once and counted (``refused``), so a reconnect storm costs the link nothing; the
refusals are logged with the address, at most one line per :data:`REFUSAL_LOG_S` per link with
the count since the last line (the storm is named). Over UDP a HEARTBEAT from another address
takes the link only once the controller has been silent for :data:`UDP_SILENT_S` or was declared
dead.

The HIL link carries no authentication: the world's ports bind loopback by default (``[world]
listen_host``, docs/hil.md), and the first controller to connect holds the link.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass

from heliform.link.counters import LinkCounters

__all__ = ["REFUSAL_LOG_S", "UDP_SILENT_S", "HilCounters", "RefusalLog", "held"]

#: Wall seconds between two log lines about refused controllers of one link (the rest are counted).
REFUSAL_LOG_S = 5.0
#: Wall seconds of silence after which a UDP controller's address may be taken by another's HEARTBEAT.
UDP_SILENT_S = 3.0


def held(up: bool, released: str | None, rides: bool, conn: socket.socket | None) -> bool:
    """Whether a live controller holds a link: up (HEARTBEAT seen), not declared dead, and its
    connection open (or the link rides on another's connection)."""
    if not up or released is not None:
        return False
    if rides:
        return True
    if conn is None:
        return False
    try:
        return conn.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) != b""  # b"": closed by the peer
    except (BlockingIOError, InterruptedError):
        return True
    except OSError:
        return False


class RefusalLog:
    """The log lines of one link's refused controllers: the first at once, then one per REFUSAL_LOG_S."""

    def __init__(self, name: str, log: Callable[[str], None], clock: Callable[[], float]) -> None:
        self.name, self._log, self._clock = name, log, clock
        self._since = 0  # refusals not in a log line yet
        self._logged_at = -1e18

    def refused(self, where: str, holder: str) -> None:
        """A controller from ``where`` was refused; the link is held by the one at ``holder``."""
        self._since += 1
        now = self._clock()
        if now - self._logged_at < REFUSAL_LOG_S:
            return
        storm = f"; {self._since} refused since the last report (a reconnect storm)" if self._since > 1 else ""
        self._log(f"{self.name}: refused a second controller from {where}: the link is held by the controller "
                  f"at {holder} until it is closed or declared dead{storm}")
        self._logged_at, self._since = now, 0


@dataclass
class HilCounters(LinkCounters):
    """The link layer's counters and what the world's end counts of the messages (all counts)."""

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
    refused: int = 0  # connections (or UDP HEARTBEATs) of a second controller while the link was held
