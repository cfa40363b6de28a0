"""The Zenoh keys of the neighbour layer, under a fleet's prefix ``heliform/<fleet>``::

    <prefix>/vehicle/<id>/state    a follower's state (fcs.state_codec, 92 bytes)
    <prefix>/leader/state          the leader's state (100 bytes)
    <prefix>/alive/<id>            liveliness token of every process (followers and leader)
"""

from __future__ import annotations

__all__ = ["alive_key", "leader_key", "vehicle_key"]


def vehicle_key(prefix: str, system_id: int) -> str:
    """Key of follower ``system_id``'s state: ``<prefix>/vehicle/<id>/state``."""
    return f"{prefix}/vehicle/{system_id}/state"


def leader_key(prefix: str) -> str:
    """Key of the leader's state: ``<prefix>/leader/state``."""
    return f"{prefix}/leader/state"


def alive_key(prefix: str, system_id: int | str) -> str:
    """Liveliness token of process ``system_id`` (``"*"`` matches all): ``<prefix>/alive/<id>``."""
    return f"{prefix}/alive/{system_id}"
