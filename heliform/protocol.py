"""The wire-level constants every side of the fleet shares: flight modes, well-known system ids.

The vehicle (``fcs``) sends these numbers, the world (``sitl``) and the ground tools
(``gcs_tools``) read them; each side imports them from here, so none of them needs the
others' code to speak to them. The formation messages' own enums live in the dialect
(:mod:`heliform.mavlink`).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["DEFAULT_LEADER_SYSTEM_ID", "WORLD_COMPONENT_ID", "WORLD_SYSTEM_ID", "Mode"]


class Mode(IntEnum):
    """Flight modes of a vehicle: the state machine's own numbering (:mod:`fcs.modes`), carried by
    ``HELIFORM_FORMATION_STATUS.mode``.

    RTL returns home and lands; MISSION flies the vehicle's own mission (a follower flying solo).
    """

    STANDBY = 0
    ARMED = 1
    TAKEOFF = 2
    HOLD = 3
    FORMATION = 4
    LAND = 5
    RTL = 6
    MISSION = 7


WORLD_SYSTEM_ID = 250
"""The world's MAVLink system id (its HIL links and its GCS face)."""
WORLD_COMPONENT_ID = 1
DEFAULT_LEADER_SYSTEM_ID = 100
"""The virtual leader's system id unless the fleet file's ``[leader] system_id`` says otherwise."""
