"""Loss detection: what a link knows of the other processes' liveliness tokens (pure code, no Zenoh).

Every process of a fleet holds a Zenoh liveliness token ``<prefix>/alive/<id>``
(:func:`fcs.neighbour_keys.alive_key`). The router deletes it when the process's session
ends or its lease expires, which is how a neighbour's loss is detected (docs/neighbours.md
section 4). A :class:`LivelinessTracker` records each token's comings and goings; it is not
locked by itself: the link calls it with its store's condition held.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Liveliness", "LivelinessTracker"]


@dataclass(frozen=True)
class Liveliness:
    """What a link knows about one process's liveliness token.

    Attributes
    ----------
    alive : bool
        The token is present.
    since_s : float
        ``time.monotonic()`` of the last change, s.
    lost_at_s : float or None
        ``time.monotonic()`` when the token was last deleted (lost), s; None if never.
    losses : int
        How many times the token was lost.
    """

    alive: bool
    since_s: float
    lost_at_s: float | None
    losses: int


class LivelinessTracker:
    """The tokens of the other processes, by system id (callers hold the link's lock).

    Attributes
    ----------
    version : int
        Counts liveliness events (a cheap "did anything change?").
    """

    def __init__(self) -> None:
        self._live: dict[int, Liveliness] = {}
        self.version = 0

    def update(self, sender: int, present: bool, now_s: float) -> None:
        """Record that ``sender``'s token appeared (``present``) or was deleted at ``now_s`` (monotonic, s)."""
        self.version += 1
        old = self._live.get(sender)
        if present:
            self._live[sender] = Liveliness(True, now_s, old.lost_at_s if old else None, old.losses if old else 0)
        else:
            self._live[sender] = Liveliness(False, now_s, now_s, (old.losses if old else 0) + 1)

    def snapshot(self) -> dict[int, Liveliness]:
        """Every process whose token has been seen, by system id (a copy)."""
        return dict(self._live)

    def alive(self, sender: int) -> bool:
        """Whether ``sender``'s token is present."""
        state = self._live.get(sender)
        return state is not None and state.alive

    def lost(self, sender: int) -> bool:
        """Whether ``sender``'s token was seen and is now deleted (never seen is not lost)."""
        return sender in self._live and not self._live[sender].alive

    def all_alive(self, ids: Sequence[int]) -> bool:
        """Whether every process in ``ids`` has its token up."""
        return all(i in self._live and self._live[i].alive for i in ids)
