"""The wire-level constants every side of the fleet shares: flight modes, well-known system ids.

The vehicle (``fcs``) sends these numbers, the world (``sitl``) and the ground tools
(``gcs_tools``) read them; each side imports them from here, so none of them needs the
others' code to speak to them. The formation messages' own enums live in the dialect
(:mod:`heliform.mavlink`).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["DEFAULT_LEADER_SYSTEM_ID", "WORLD_CMD_RUN_UNTIL", "WORLD_COMPONENT_ID", "WORLD_SYSTEM_ID", "Mode"]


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
WORLD_CMD_RUN_UNTIL = 31010
"""COMMAND_LONG command (MAVLink's MAV_CMD_USER_1) to a world started with ``heli-sitl serve --gate``:
run the lockstep up to the simulated time ``param1`` whole seconds + ``param2`` microseconds, then
hold there (:mod:`sitl.world_gate`). The world's COMMAND_ACK of it (result ACCEPTED) carries the
time it holds at in ``result_param2``, ms."""
DEFAULT_LEADER_SYSTEM_ID = 100
"""The virtual leader's system id unless the fleet file's ``[leader] system_id`` says otherwise."""
