"""A connection several participants ride on: its riders by system id, and its corked writes.

A heli-fcs hosting several vehicles (:mod:`fcs.host`) may put their HIL links on one TCP
connection (or serial line): one read per tick brings every vehicle's state, one write takes
every answer. Both ends keep the same two things for such a connection:

- :class:`Riders`: who rides on it, by system id (the world adopts a rider when its HEARTBEAT
  arrives on another's connection; the controller attaches its links explicitly);
- :class:`Cork`: what is sent on it during a tick, held for one write.
"""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["Cork", "Riders"]

T = TypeVar("T")


class Riders(dict[int, T], Generic[T]):
    """The participants on a shared connection (or what is kept for each), by system id."""

    def adopt(self, system_id: int, member: T) -> None:
        """Add ``member`` for ``system_id``; ValueError if that system is on the connection already."""
        if system_id in self:
            raise ValueError(f"system {system_id} is on this connection already")
        self[system_id] = member

    def leave(self, system_id: int) -> None:
        """Forget ``system_id`` (nothing if it is not on the connection)."""
        self.pop(system_id, None)

    def release(self) -> list[T]:
        """Forget every rider; return them (the connection is gone)."""
        members = list(self.values())
        self.clear()
        return members


class Cork:
    """Writes held for one write (:meth:`hold` ... :meth:`release`); ``held`` is None when not corked.

    Callers test ``cork.held is not None`` and append to it directly (the send path of every tick)."""

    __slots__ = ("held",)

    def __init__(self) -> None:
        self.held: bytearray | None = None

    def hold(self) -> None:
        """Start holding (nothing if held already: another rider of the connection corked it)."""
        if self.held is None:
            self.held = bytearray()

    def release(self) -> bytes:
        """Stop holding; return what was held (empty when nothing was, or another rider released it)."""
        data, self.held = self.held, None
        return bytes(data) if data else b""
