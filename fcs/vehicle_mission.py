"""A follower's own mission: the mission protocol on its GCS face, and the mission it flies solo.

The follower keeps a mission like the leader (:mod:`fcs.mission_protocol`; items checked against its own
``GF_*`` envelope, :mod:`fcs.mission_items`; saved in ``<params_dir>/mission_<id>.json``): a ground station's
``MISSION_REQUEST_LIST`` is answered with its count (0 when it has none). ``MAV_CMD_MISSION_START`` (and mode
MISSION) flies it from where the vehicle is when it flies solo (HOLD, TAKEOFF): mode MISSION
(:meth:`fcs.modes.ModeMachine.mission`), one rest-to-rest leg per move (:func:`fcs.leader_paths.mission_legs`),
``MISSION_ITEM_REACHED`` per item and ``MISSION_CURRENT``; a follower in FORMATION refuses it (its path is the
formation's: a mission for the formation goes to the leader). For a follower a LAND item lands: the legs end above
the item's point and the vehicle lands there (LAND mode); an RTL item does the same over home. The end of the
mission holds at its last point.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from fcs.leader_paths import MissionPath, mission_legs
from fcs.mission_items import MissionItemError, MissionStep, Origin, StepKind, load_mission, mission_step, save_mission
from fcs.mission_protocol import MISSION_MSG_IDS, MissionProtocol, Reply
from fcs.modes import Mode, RefusedError
from heliform.mavlink import heliform_dialect as mavlink

if TYPE_CHECKING:
    from fcs.service import VehicleService

__all__ = ["VehicleMission"]

MSG = mavlink


class VehicleMission:
    """The mission of ``vehicle`` (a :class:`fcs.service.VehicleService`)."""

    def __init__(self, vehicle: VehicleService) -> None:
        self.vehicle = vehicle
        fleet = vehicle.fleet
        self.origin = Origin(fleet.home_lat_deg, fleet.home_lon_deg, fleet.home_alt_m)
        self.path_file = fleet.params_dir / f"mission_{vehicle.system_id}.json"
        items, warnings = load_mission(self.path_file, self.check)
        for warning in warnings:
            vehicle.log(warning)
        self.protocol = MissionProtocol(self.check, items)
        self.flying: MissionPath | None = None
        self.land_after = False  # the mission ends with a landing (a LAND or RTL item)
        self._reported = 0

    def check(self, item) -> MissionStep:
        """One item read for flying against the vehicle's envelope (raises MissionItemError)."""
        return mission_step(item, self.origin, self.vehicle.commander.envelope())

    def handlers(self) -> dict[int, object]:
        """Its GCS messages by MAVLink message id (for :meth:`fcs.node.MavlinkNode.handle`)."""
        return dict.fromkeys(MISSION_MSG_IDS, self.on_message)

    def on_message(self, msg, address) -> None:
        v = self.vehicle
        if msg.target_system not in (0, v.system_id):
            return
        reply = self.protocol.on_message(msg, address, time.monotonic())
        self._send(reply)
        if reply.changed:
            save_mission(self.path_file, self.protocol.items)
            v.log(f"mission of {len(self.protocol.items)} items saved")
            if v.modes.mode == Mode.MISSION:  # a new mission replaces the one flown: hold where it is
                v.modes.hold(v.clock_us * 1e-6, v.x[0:3])
                v.heading_hold = float(v.x[8])
            self.flying = None

    def _send(self, reply: Reply) -> None:
        for message in reply.messages:
            self.vehicle.gcs.send(message, to=reply.to)
        if reply.text:
            self.vehicle.statustext(reply.text, MSG.MAV_SEVERITY_WARNING)

    def poll(self) -> None:
        """The upload's retries and timeout (wall clock); called every loop pass."""
        if self.protocol.uploading:
            self._send(self.protocol.poll(time.monotonic()))

    # -- flying ----------------------------------------------------------------------------------------
    def start(self, params: list[float], t: float) -> tuple[int, str]:
        """MAV_CMD_MISSION_START (param1 first item, param2 last; 0 or NaN: to the end): (MAV_RESULT, reason)."""
        v, items = self.vehicle, self.protocol.items
        if v.modes.mode == Mode.FORMATION:
            return MSG.MAV_RESULT_DENIED, ("mission start refused: in FORMATION the formation flies the leader's "
                                           "mission (hold first to fly this vehicle's own)")
        if v.modes.mode not in (Mode.HOLD, Mode.TAKEOFF, Mode.MISSION):
            return MSG.MAV_RESULT_DENIED, f"mission start refused: {v.modes.mode.name} (take off first)"
        if not items:
            return MSG.MAV_RESULT_DENIED, "mission start refused: no mission uploaded"
        first = int(params[0]) if math.isfinite(params[0]) and params[0] >= 0 else self.protocol.current
        last = int(params[1]) if math.isfinite(params[1]) and params[1] > 0 else len(items) - 1
        if not 0 <= first <= last < len(items):
            return MSG.MAV_RESULT_DENIED, f"mission start refused: items {first}..{last} not in 0..{len(items) - 1}"
        try:
            steps = [self.check(item) for item in items[first:last + 1]]
        except MissionItemError as refusal:
            return MSG.MAV_RESULT_DENIED, f"mission start refused: {refusal}"
        steps, self.land_after = self._until_landing(steps)
        here = v.x[0:3].copy()
        legs = mission_legs(steps, here, v.params.service("takeoff_speed_mps"), v.commander.envelope().alt_min_m)
        if not legs:
            return MSG.MAV_RESULT_DENIED, f"mission start refused: items {first}..{last} move nothing"
        path = MissionPath(here, legs, t, float(v.x[8]))
        try:
            v.modes.mission(path)
        except RefusedError as refusal:
            return MSG.MAV_RESULT_DENIED, str(refusal)
        v.heading_hold = float(v.x[8])
        self.flying, self._reported = path, 0
        self.protocol.current, self.protocol.state = legs[0].seq, MSG.MISSION_STATE_ACTIVE
        v.gcs.send(self.protocol.current_message())
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _until_landing(self, steps: list[MissionStep]) -> tuple[list[MissionStep], bool]:
        """The steps up to the first LAND or RTL, which becomes a move above its point (home for RTL);
        and whether the mission ends with a landing."""
        for k, step in enumerate(steps):
            if step.kind in (StepKind.LAND, StepKind.RTL):
                home = self.vehicle.home_ned if self.vehicle.home_ned is not None else np.zeros(3)
                n, e, _ = step.target_ned_m if step.kind == StepKind.LAND else home
                above = MissionStep(step.seq, StepKind.WAYPOINT, (n, e, math.nan))
                return [*steps[:k], above], True
        return steps, False

    def progress(self, t: float) -> None:
        """MISSION_ITEM_REACHED for the items reached since the last call; the current item; at the end a landing
        (LAND, RTL items) or the hold :meth:`fcs.modes.ModeMachine.update` switches to."""
        path, v = self.flying, self.vehicle
        if path is None:
            return
        if v.modes.mode != Mode.MISSION:  # ended by a command, the envelope, a failsafe
            self.flying = None
            self.protocol.state = MSG.MISSION_STATE_PAUSED
            return
        reached = path.reached_items(t)
        for seq in reached[self._reported:]:
            v.gcs.send(MSG.MAVLink_mission_item_reached_message(seq))
        self._reported = len(reached)
        if t < path.end_s:
            self.protocol.current = path.legs[path.leg(t)].seq
            return
        self.flying = None
        self.protocol.current, self.protocol.state = path.legs[-1].seq, MSG.MISSION_STATE_COMPLETE
        v.gcs.send(self.protocol.current_message())
        if self.land_after:
            v.modes.land(t, v.x[0:3], v.params.service("land_speed_mps"))
            v.statustext("mission done: landing")
        else:
            v.modes.hold(t, path.points[-1])
            v.statustext("mission done: holding")
