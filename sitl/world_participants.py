"""The world's participants: one record per follower (with a helicopter row) or the virtual leader.

Also the names the world's log lines and STATUSTEXTs give them (``vehicle 3``, ``leader 100``,
``vehicles 2, 4 and leader 100``).
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl.hil_link import HilLink

__all__ = ["Participant", "label", "names", "ports"]


@dataclass
class Participant:
    """One lockstep participant: a follower (with a helicopter row) or the virtual leader.

    Attributes
    ----------
    status : str
        ``waiting`` (not connected yet), ``flying``, ``dropped``, ``timeout`` (ended the run)
        or ``missing`` (never connected). A dropped participant whose controller connects
        again flies again (``rejoins`` counts it).
    event_t_s : float or None
        Simulated time of the (last) drop or timeout, s.
    """

    system_id: int
    role: str
    row: int | None
    link: HilLink
    status: str = "waiting"
    event_t_s: float | None = None
    reason: str | None = None
    last_tick: bytes = b""
    heard_wall: float = 0.0
    heard_count: int = 0
    used_controls: tuple | None = None
    rejoins: int = 0

    @property
    def label(self) -> str:
        """``vehicle 3`` or ``leader 100``."""
        return label(self.role, self.system_id)


def label(role: str, system_id: int) -> str:
    """``leader <id>`` for the leader, ``vehicle <id>`` for a follower."""
    return f"{'leader' if role == 'leader' else 'vehicle'} {system_id}"


def names(ps: list[Participant]) -> str:
    """``vehicle 2``, ``vehicles 2, 4 and leader 100``."""
    followers = [str(p.system_id) for p in ps if p.role != "leader"]
    parts = []
    if followers:
        word = "vehicle" if len(followers) == 1 else "vehicles"
        parts.append(f"{word} {', '.join(followers)}")
    parts += [p.label for p in ps if p.role == "leader"]
    return " and ".join(parts)


def ports(ps: list[Participant]) -> str:
    """``port 14601`` or ``ports 14601, 14602``."""
    return "port" + ("s " if len(ps) > 1 else " ") + ", ".join(str(p.link.port) for p in ps)
