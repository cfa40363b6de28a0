"""The fleet clock across worlds: a world does not run far ahead of the others of its fleet.

A fleet split across hosts has one world per host (``[world] vehicles``, docs/world.md,
"Several worlds"). Each world runs its own lockstep with its own vehicles. The worlds are
coupled through the controllers: at every outer tick a follower waits for its in-neighbours'
samples of that tick, wherever they are simulated, so a world cannot step past a tick before
the worlds its vehicles listen to have reached it. A world nobody on it listens to (the one with
the leader, say) would run ahead without bound and overflow its listeners' sample buffers.

So each world publishes its clock on ``<prefix>/world/<name>/clock`` at every outer tick, and
before it steps past outer tick ``t`` it waits until every peer's clock is at least
``t - lookahead`` (``[world] lookahead_ticks`` outer periods; before a peer's first tick, until
it has one). The wait cannot change what anybody flies (the controllers' waits already fix
which samples each uses), so a split fleet gives the same time series as one world, bit for bit.

The payload is 8 bytes: the simulated time in microseconds, little-endian signed. Anything else
is counted (``malformed``) and dropped.
"""

from __future__ import annotations

import struct
import threading
import time
from typing import TYPE_CHECKING

import zenoh

from heliform.zenoh_config import lockstep_publisher_options, zenoh_config

if TYPE_CHECKING:
    from heliform.fleet import Fleet

__all__ = ["FleetClock", "clock_key"]

_CLOCK = struct.Struct("<q")


def clock_key(prefix: str, world: str) -> str:
    """``<prefix>/world/<name>/clock``."""
    return f"{prefix}/world/{world}/clock"


class FleetClock:
    """This world's clock for its peers, and theirs for it.

    Parameters
    ----------
    fleet : Fleet
        Names this world and its peers (``[world] name``, ``peers``, ``lookahead_ticks``), the
        key prefix and the routers.
    outer_us : int
        The outer-loop period, us (the tick the worlds agree on).
    connect_timeout_s : float
        How long to retry when no router answers yet, s.
    """

    def __init__(self, fleet: Fleet, outer_us: int, connect_timeout_s: float = 10.0) -> None:
        self.name = fleet.world_name
        self.peers = tuple(fleet.world_peers)
        self.lookahead_us = fleet.world_lookahead_ticks * outer_us
        self.malformed = 0
        self.waits = 0  # times a step waited for a peer
        self.wait_s = 0.0
        self._clock: dict[str, int] = {}
        self._cond = threading.Condition()
        prefix = fleet.key_prefix()
        self._session = zenoh.open(zenoh_config("client", connect=fleet.zenoh_connect,
                                                connect_timeout_s=connect_timeout_s))
        try:
            self._publisher = self._session.declare_publisher(clock_key(prefix, self.name),
                                                              **lockstep_publisher_options())
            self._subscribers = [
                self._session.declare_subscriber(clock_key(prefix, peer),
                                                 lambda sample, peer=peer: self._on_clock(peer, sample))
                for peer in self.peers]
        except BaseException:
            self._session.close()
            raise

    def _on_clock(self, peer: str, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if len(payload) != _CLOCK.size:
            with self._cond:
                self.malformed += 1
            return
        (t_us,) = _CLOCK.unpack(payload)
        with self._cond:
            if t_us > self._clock.get(peer, -1):
                self._clock[peer] = t_us
                self._cond.notify_all()

    def reached(self, t_us: int) -> None:
        """Tell the peers this world is at ``t_us`` (about to step past it)."""
        self._publisher.put(_CLOCK.pack(int(t_us)))

    def _late(self, t_us: int) -> list[str]:
        """The peers too far behind for stepping past ``t_us`` (call with the lock held)."""
        floor = max(0, t_us - self.lookahead_us)
        return [p for p in self.peers if self._clock.get(p, -1) < floor]

    def behind(self, t_us: int) -> list[str]:
        """The peers too far behind for this world to step past ``t_us``."""
        with self._cond:
            return self._late(t_us)

    def wait(self, t_us: int, timeout_s: float) -> list[str]:
        """Wait until no peer is too far behind ``t_us``; the ones still behind after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        started = time.perf_counter()
        with self._cond:
            late = self._late(t_us)
            if not late:
                return []
            self.waits += 1
            while late:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    break
                self._cond.wait(remaining)
                late = self._late(t_us)
        self.wait_s += time.perf_counter() - started
        return late

    def heard(self) -> dict[str, int]:
        """The latest clock of each peer heard from, us."""
        with self._cond:
            return dict(self._clock)

    def close(self) -> None:
        self._session.close()
