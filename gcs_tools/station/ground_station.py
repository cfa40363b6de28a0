"""A MAVLink 2 ground station for a heliform fleet (the client of ``docs/protocol.md``).

:class:`GroundStation` is a facade in the manner of MAVSDK's ``System``: it is its link (the
socket, the receive loop and the table of every node heard, :class:`~gcs_tools.station.link.StationLink`)
and exposes the requests as parts, each in its own module:

- ``gs.action`` (:class:`~gcs_tools.station.action.Action`): COMMAND_LONG with retries, arm,
  takeoff, land, hold, mode;
- ``gs.param`` (:class:`~gcs_tools.station.params.Params`): the parameter protocol;
- ``gs.formation`` (:class:`~gcs_tools.station.formation_protocol.FormationProtocol`): the heliform
  dialect's formation rows, commit, acknowledgements and cancel;
- ``gs.leader_path`` (:class:`~gcs_tools.station.leader_path.LeaderPath`): the virtual leader's
  target, path upload and built-in paths.

``heli-gcs`` is a command line over this class; the mission runner and the web view import it.
"""

from __future__ import annotations

from collections.abc import Sequence

from gcs_tools.station.action import Action
from gcs_tools.station.formation_protocol import FormationProtocol
from gcs_tools.station.leader_path import LeaderPath
from gcs_tools.station.link import StationLink, parse_endpoint
from gcs_tools.station.params import Params
from gcs_tools.station.vehicle_state import (
    HEARTBEAT_LOST_S,
    LEADER_SYSTEM_ID,
    Answer,
    FleetUnreachableError,
    VehicleState,
)

__all__ = [
    "HEARTBEAT_LOST_S",
    "LEADER_SYSTEM_ID",
    "Answer",
    "FleetUnreachableError",
    "GroundStation",
    "VehicleState",
    "parse_endpoint",
]


class GroundStation(StationLink):
    """A MAVLink 2 ground station on one UDP socket: the link, and its parts.

    Parameters
    ----------
    listen, connect, system_id, component_id, signing_key
        As :class:`~gcs_tools.station.link.StationLink`.

    Attributes
    ----------
    action : Action
        Commands (arm, disarm, takeoff, land, hold, set_mode, any COMMAND_LONG, message requests).
    param : Params
        Parameter list, read and write.
    formation : FormationProtocol
        Formations: set, cancel, the graph in force, the last id sent.
    leader_path : LeaderPath
        The virtual leader: goto, upload, set_speed, start, circle, figure8.

    Raises
    ------
    OSError
        The listen address is in use or invalid.
    """

    def __init__(self, listen: tuple[str, int] | None = None, connect: tuple[str, int] | None = None,
                 system_id: int = 255, component_id: int = 190, signing_key: bytes | None = None) -> None:
        super().__init__(listen, connect, system_id, component_id, signing_key)
        self.action = Action(self)
        self.param = Params(self)
        self.formation = FormationProtocol(self)
        self.leader_path = LeaderPath(self, self.action)

    def command(self, system_ids: Sequence[int], command: int, *params: float, retries: int = 3,
                timeout_s: float = 1.0) -> list[Answer]:
        """Any COMMAND_LONG to the vehicles ``system_ids``: :meth:`Action.command` (resent until each
        COMMAND_ACK; one :class:`Answer` per vehicle, with the STATUSTEXT reason on refusal)."""
        return self.action.command(system_ids, command, *params, retries=retries, timeout_s=timeout_s)
