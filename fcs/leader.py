"""The virtual leader: a MAVLink node with its own system id that flies a reference path.

It has no helicopter. It joins the lockstep like a vehicle (the world sends it time ticks and
waits for its answer), so its clock is the fleet's. At every outer-loop tick it publishes
``[p_0, v_0, a_0, heading]`` for that tick, which the followers with ``a_i0 > 0`` wait for.
It flies the scenario's ``[leader]`` trajectory. A ``SET_POSITION_TARGET_LOCAL_NED`` moves it
smoothly to the target, where it holds (echoed as ``POSITION_TARGET_LOCAL_NED``);
``MAV_CMD_DO_CHANGE_SPEED`` sets the speed of those moves. The heliform commands
``MAV_CMD_HELIFORM_LEADER_CIRCLE`` and ``MAV_CMD_HELIFORM_LEADER_FIGURE8`` start a circle or a
figure eight from where it is (:mod:`fcs.leader_paths`). A waypoint path is uploaded with the
standard mission protocol (:mod:`fcs.mission`) and started with ``MAV_CMD_MISSION_START``; the
leader reports each waypoint with ``MISSION_ITEM_REACHED``.

Every setpoint, waypoint and path is checked against the default safety envelope
(:class:`fcs.envelope.Envelope`: the leader has no parameters of its own) when it arrives, and
refused with a STATUSTEXT naming the limit; a circle or figure eight is checked by its extent
(it stays within ``2 r``, ``2 max(A, B)`` of its start, at the start's altitude).
"""

from __future__ import annotations

import math
from typing import TextIO

import numpy as np

from fcs.control.trajectory import HoverTrajectory, trajectory_from_spec
from fcs.control.vehicle import LEADER_FIELDS
from fcs.envelope import Envelope
from fcs.guided import leader_reposition
from fcs.leader_paths import RampedCircle, RampedFigureEight, WaypointPath
from fcs.mission import MissionReceiver
from fcs.modes import Mode, SmoothMove
from fcs.neighbours import NeighbourLink
from fcs.node import MavlinkNode
from fcs.plant_link import PlantSample
from fcs.shared_session import SharedSession
from heliform import px4_mode
from heliform.controller_config import load_controller_config
from heliform.fleet import Fleet
from heliform.mavlink import heliform_dialect as mavlink
from heliform.trajectory_spec import parse_trajectory

__all__ = ["LeaderService"]

MSG = mavlink


class LeaderService(MavlinkNode):
    """The fleet's virtual leader (system id ``fleet.leader_system_id``).

    ``session``: a Zenoh session shared with the other nodes of the process
    (:mod:`fcs.shared_session`; default: a session of its own)."""

    mav_type = MSG.MAV_TYPE_GENERIC

    def __init__(self, fleet: Fleet, log: TextIO | None = None, session: SharedSession | None = None) -> None:
        super().__init__(fleet, fleet.leader_system_id, fleet.scenario.nominal, log)
        scenario = fleet.scenario
        self.trajectory = trajectory_from_spec(parse_trajectory(scenario.table("leader")))
        override = scenario.table("controller") if "controller" in scenario.root else None
        config = load_controller_config(override)
        self.outer_us = config.rates.periods_us()[1]
        self.previous_rule = config.neighbour_tick == "previous"
        self._unpublished: int | None = None
        self.link = NeighbourLink(fleet.leader_system_id, fleet, session=session)
        self.link.subscribe([], leader=False)
        self.move: SmoothMove | None = None
        self.move_speed_mps = 1.0
        self.envelope = Envelope()
        self.mission = MissionReceiver(self.envelope)
        self._reached_reported = 0
        self.state = np.zeros(LEADER_FIELDS)
        self.handle(self._mission_message, MSG.MAVLINK_MSG_ID_MISSION_COUNT, MSG.MAVLINK_MSG_ID_MISSION_ITEM_INT)
        self.handle(self._setpoint, MSG.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)

    def reference(self, t: float) -> np.ndarray:
        """The leader state ``(10,)`` at t: the path, or the move to a setpoint."""
        if self.move is None:
            self.state[0:9] = self.trajectory.sample(t)
            self.state[9] = self.trajectory.heading(t)
        else:
            p, v, a = self.move.sample(t)
            self.state[0:3], self.state[3:6], self.state[6:9] = p, v, a
        return self.state

    def begin(self, sample: PlantSample) -> None:
        """The leader's state at this tick; at an outer tick published now (``same`` rule) or
        after the answer (``previous``)."""
        state = self.reference(sample.t_us * 1e-6)
        if isinstance(self.trajectory, WaypointPath) and self.move is None:
            self._report_waypoints(sample.t_us * 1e-6)
        if sample.t_us % self.outer_us == 0:
            if self.previous_rule and sample.t_us >= self.outer_us:
                self._unpublished = sample.t_us  # nobody waits for it inside this tick
            else:
                self.link.publish(sample.t_us, state)

    def control(self, sample: PlantSample) -> tuple[np.ndarray, bool]:
        """No helicopter: zero inputs, disarmed (the state was formed by :meth:`begin`)."""
        return np.zeros(4), False

    def after_answer(self) -> None:
        if self._unpublished is not None:
            t_us, self._unpublished = self._unpublished, None
            self.link.publish(t_us, self.state)

    def heartbeat_modes(self) -> tuple[int, int, int]:
        """HOLD (PX4 AUTO.LOITER) at a point or a setpoint, MISSION (AUTO.MISSION) flying a path
        (:mod:`heliform.px4_mode`)."""
        holding = self.move is not None or isinstance(self.trajectory, HoverTrajectory)
        mode = Mode.HOLD if holding else Mode.MISSION
        return px4_mode.base_mode(mode, armed=False), px4_mode.custom_mode(mode), MSG.MAV_STATE_ACTIVE

    def _report_waypoints(self, t: float) -> None:
        """MISSION_ITEM_REACHED for every waypoint of the path reached since the last report."""
        reached = self.trajectory.reached(t)
        while self._reached_reported < reached:
            self.gcs.send(MSG.MAVLink_mission_item_reached_message(self._reached_reported))
            self._reached_reported += 1
            if self._reached_reported == len(self.trajectory.durations):
                self.statustext(f"leader: path done at {self.state[0:3].round(2).tolist()}")

    def _mission_message(self, msg, address) -> None:
        """MISSION_COUNT and MISSION_ITEM_INT: the upload of a waypoint path (:mod:`fcs.mission`)."""
        if msg.target_system in (0, self.system_id):
            count = msg.get_msgId() == MSG.MAVLINK_MSG_ID_MISSION_COUNT
            replies, reason = (self.mission.on_count if count else self.mission.on_item)(msg)
            for reply in replies:
                self.gcs.send(reply, to=address)
            if reason:
                self.statustext(reason, MSG.MAV_SEVERITY_WARNING)

    def _setpoint(self, msg, address) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: a smooth move to the target, echoed as POSITION_TARGET_LOCAL_NED."""
        if msg.target_system in (0, self.system_id):
            target = np.array([msg.x, msg.y, msg.z], dtype=float)
            if msg.coordinate_frame != MSG.MAV_FRAME_LOCAL_NED or not np.all(np.isfinite(target)):
                self.statustext("leader setpoint refused: need a finite LOCAL_NED position", MSG.MAV_SEVERITY_WARNING)
                return
            outside = self.envelope.refusal(target)
            if outside is not None:
                self.statustext(f"leader setpoint refused: {outside}", MSG.MAV_SEVERITY_WARNING)
                return
            t = self.clock_us * 1e-6
            self.move = SmoothMove(self.reference(t)[0:3].copy(), target, t, self.move_speed_mps)
            self.statustext(f"leader: moving to {target.round(2).tolist()}")
            self.gcs.send(MSG.MAVLink_position_target_local_ned_message(
                self.clock_us // 1000, MSG.MAV_FRAME_LOCAL_NED, msg.type_mask, *target, 0, 0, 0, 0, 0, 0, 0, 0))

    def on_command(self, command: int, params: list[float], msg) -> tuple[int, str]:
        """Leader paths (heliform commands) and the speed of setpoint moves."""
        if command == MSG.MAV_CMD_DO_REPOSITION:  # NaN params mean "unchanged" (fcs.guided)
            return leader_reposition(self, params, self.clock_us * 1e-6)
        if not all(math.isfinite(p) for p in params[:4]):
            return MSG.MAV_RESULT_DENIED, f"leader command {command}: parameters must be finite"
        t = self.clock_us * 1e-6
        now = self.reference(t)
        if command == MSG.MAV_CMD_DO_CHANGE_SPEED:
            if not 0.0 < params[1] <= 20.0:
                return MSG.MAV_RESULT_DENIED, f"leader speed {params[1]:g} m/s not in (0, 20]"
            self.move_speed_mps = float(params[1])
            return MSG.MAV_RESULT_ACCEPTED, ""
        if command == MSG.MAV_CMD_MISSION_START:
            waypoints = self.mission.waypoints_ned_m
            if waypoints is None:
                return MSG.MAV_RESULT_DENIED, "mission start refused: no path uploaded"
            if float(np.linalg.norm(now[3:6])) > 0.05:
                return MSG.MAV_RESULT_TEMPORARILY_REJECTED, "mission start refused: leader moving (goto a point first)"
            self.trajectory = WaypointPath(now[0:3].copy(), waypoints, t, self.move_speed_mps, float(now[9]))
            self.move, self._reached_reported = None, 0
            self.statustext(f"leader: path of {len(waypoints)} waypoints at {self.move_speed_mps:g} m/s")
            return MSG.MAV_RESULT_ACCEPTED, ""
        if command not in (MSG.MAV_CMD_HELIFORM_LEADER_CIRCLE, MSG.MAV_CMD_HELIFORM_LEADER_FIGURE8):
            return MSG.MAV_RESULT_UNSUPPORTED, f"command {command} is not supported by the leader"
        if float(np.linalg.norm(now[3:6])) > 0.05:
            return MSG.MAV_RESULT_TEMPORARILY_REJECTED, "leader path refused: leader moving (goto a point first)"
        start = now[0:3].copy()
        if command == MSG.MAV_CMD_HELIFORM_LEADER_CIRCLE:
            radius, speed, ramp = params[0], params[1], params[2] or 5.0
            if not 0.5 <= radius <= 1000.0 or not 0.0 < abs(speed) <= 20.0 or ramp < 0.0:
                return MSG.MAV_RESULT_DENIED, "leader circle refused: radius in [0.5, 1000] m, |speed| in (0, 20]"
            reach = 2.0 * radius
            path = RampedCircle(start, t, radius, speed, ramp, float(now[9]))
            what = f"circle r={radius:g} m at {speed:g} m/s"
        else:
            a, b, speed, ramp = params[0], params[1], params[2], params[3] or 5.0
            if not 0.5 <= a <= 1000.0 or not 0.0 <= b <= 1000.0 or not 0.0 < speed <= 20.0 or ramp < 0.0:
                return MSG.MAV_RESULT_DENIED, "leader figure8 refused: A in [0.5, 1000] m, B [0, 1000], speed (0, 20]"
            reach = 2.0 * max(a, b)
            path = RampedFigureEight(start, t, a, b, speed, ramp, float(now[9]))
            what = f"figure eight {a:g} x {b:g} m at {speed:g} m/s"
        fence = self.envelope.max_hor_dist_m
        if math.hypot(start[0], start[1]) + reach > fence:
            return MSG.MAV_RESULT_DENIED, f"leader path refused: {what} may leave GF_MAX_HOR_DIST {fence:g} m"
        self.trajectory, self.move = path, None
        self.statustext(f"leader: {what} from {start.round(2).tolist()}")
        return MSG.MAV_RESULT_ACCEPTED, ""

    def telemetry(self, msg_id: int, time_boot_ms: int):
        s = self.state
        if msg_id == MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return MSG.MAVLink_local_position_ned_message(time_boot_ms, *s[0:6])
        if msg_id == MSG.MAVLINK_MSG_ID_ATTITUDE:
            return MSG.MAVLink_attitude_message(time_boot_ms, 0.0, 0.0, s[9], 0.0, 0.0, 0.0)
        if msg_id == MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self.global_position(time_boot_ms, s[0:3], s[3:6], s[9])
        return None

    def close(self) -> None:
        try:
            self.link.close()
        finally:
            super().close()
