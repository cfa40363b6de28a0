"""The virtual leader: a MAVLink node with its own system id that flies a reference path.

It has no helicopter. It joins the lockstep like a vehicle (the world sends it time ticks and
waits for its answer), so its clock is the fleet's. At every outer-loop tick it publishes
``[p_0, v_0, a_0, heading]`` for that tick, which the followers with ``a_i0 > 0`` wait for.
It flies the scenario's ``[leader]`` trajectory. A ``SET_POSITION_TARGET_LOCAL_NED`` moves it
smoothly to the target, where it holds (echoed as ``POSITION_TARGET_LOCAL_NED``);
``MAV_CMD_DO_CHANGE_SPEED`` sets the speed of those moves. The heliform commands
``MAV_CMD_HELIFORM_LEADER_CIRCLE`` and ``MAV_CMD_HELIFORM_LEADER_FIGURE8`` start a circle or a
figure eight from where it is (:mod:`fcs.leader_paths`).

A mission moves the whole formation: it is uploaded with the standard mission protocol
(:mod:`fcs.mission_protocol`, items read by :mod:`fcs.mission_items`) and started with
``MAV_CMD_MISSION_START`` or mode MISSION (``MAV_CMD_DO_SET_MODE`` with PX4's AUTO / MISSION, 4 / 4);
the reference flies the items (:func:`fcs.leader_paths.mission_legs`), reports each item reached with
``MISSION_ITEM_REACHED`` and its progress with ``MISSION_CURRENT`` at 1 Hz. The mission persists in
``<params_dir>/mission_<id>.json``.

The leader's parameters (:class:`fcs.params.LeaderParamStore`: ``LDR_SPEED`` and its ``GF_*``
envelope) are served with the parameter protocol and persist in ``<params_dir>/leader_<id>.json``.
Every setpoint, waypoint, mission item and path is checked against that envelope
(:class:`fcs.envelope.Envelope`) when it arrives, and refused with a STATUSTEXT naming the limit;
a circle or figure eight is checked by its extent (it stays within ``2 r``, ``2 max(A, B)`` of its
start, at the start's altitude).
"""

from __future__ import annotations

import math
import time
from typing import ClassVar, TextIO

import numpy as np

from fcs.control.trajectory import HoverTrajectory, trajectory_from_spec
from fcs.control.vehicle import LEADER_FIELDS
from fcs.envelope import Envelope
from fcs.guided import leader_reposition
from fcs.leader_paths import MissionPath, RampedCircle, RampedFigureEight, mission_legs
from fcs.mission_items import MissionItemError, Origin, load_mission, mission_step, save_mission
from fcs.mission_protocol import MISSION_MSG_IDS, MissionProtocol
from fcs.modes import Mode, SmoothMove
from fcs.neighbours import NeighbourLink
from fcs.node import DEFAULT_STREAMS_US, MavlinkNode
from fcs.param_protocol import ParamProtocol
from fcs.params import LeaderParamStore
from fcs.plant_link import PlantSample
from fcs.shared_session import SharedSession
from heliform import px4_mode
from heliform.controller_config import load_controller_config
from heliform.fleet import Fleet
from heliform.mavlink import heliform_dialect as mavlink
from heliform.trajectory_spec import parse_trajectory

__all__ = ["LeaderService"]

MSG = mavlink
#: PX4's (main, sub) mode of a mission, AUTO / MISSION: what MAVSDK's ``start_mission`` and QGC's Mission send.
PX4_AUTO_MISSION = (4, 4)


class LeaderService(MavlinkNode):
    """The fleet's virtual leader (system id ``fleet.leader_system_id``).

    ``session``: a Zenoh session shared with the other nodes of the process
    (:mod:`fcs.shared_session`; default: a session of its own)."""

    mav_type = MSG.MAV_TYPE_GENERIC
    default_streams_us: ClassVar[dict[int, int]] = {**DEFAULT_STREAMS_US, MSG.MAVLINK_MSG_ID_MISSION_CURRENT: 1_000_000}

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
        self.params = LeaderParamStore(fleet.params_dir / f"leader_{self.system_id}.json")
        self.move_speed_mps = self.params.value("LDR_SPEED")
        self.origin = Origin(fleet.home_lat_deg, fleet.home_lon_deg, fleet.home_alt_m)
        self.mission_path = fleet.params_dir / f"mission_{self.system_id}.json"
        items, warnings = load_mission(self.mission_path, self._check_item)
        self.mission = MissionProtocol(self._check_item, items)
        self.flying: MissionPath | None = None  # the mission being flown (None: none)
        self._reached_reported = 0
        self.state = np.zeros(LEADER_FIELDS)
        for warning in [*self.params.warnings, *warnings]:
            self.log(warning)
        self.param_protocol = ParamProtocol(self, armed=lambda: False, applied=self._param_applied)
        for msg_id, handler in self.param_protocol.handlers().items():
            self.handle(handler, msg_id)
        self.handle(self._mission_message, *MISSION_MSG_IDS)
        self.handle(self._set_mode_message, MSG.MAVLINK_MSG_ID_SET_MODE)
        self.handle(self._setpoint, MSG.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)

    @property
    def envelope(self) -> Envelope:
        """The envelope of the leader's ``GF_*`` parameters."""
        return Envelope.from_params(self.params.service)

    def _check_item(self, item):
        """A mission item read for flying, against the leader's envelope (raises MissionItemError)."""
        return mission_step(item, self.origin, self.envelope)

    def _param_applied(self, name: str, msg, address) -> None:
        if name == "LDR_SPEED":
            self.move_speed_mps = self.params.value(name)
        self.log(f"param {name} = {self.params.value(name):g}")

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
        if self.flying is not None:
            self._report_progress(sample.t_us * 1e-6)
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

    def _report_progress(self, t: float) -> None:
        """MISSION_ITEM_REACHED for every item reached since the last report; the current item; the end."""
        path, mission = self.flying, self.mission
        reached = path.reached_items(t)
        for seq in reached[self._reached_reported:]:
            self.gcs.send(MSG.MAVLink_mission_item_reached_message(seq))
        self._reached_reported = len(reached)
        if t >= path.end_s:
            self.flying = None
            mission.current, mission.state = path.legs[-1].seq, MSG.MISSION_STATE_COMPLETE
            self.gcs.send(mission.current_message())
            self.statustext(f"leader: mission done at {self.state[0:3].round(2).tolist()}")
        else:
            mission.current = path.legs[path.leg(t)].seq

    def _stop_mission(self) -> None:
        """End the mission being flown: the reference finishes the leg it is on (so it stops from rest)."""
        path = self.flying
        if path is None:
            return
        self.flying = None
        t = self.clock_us * 1e-6
        k = path.leg(t)
        self.trajectory = MissionPath(path.points[0], path.legs[:k + 1], float(path.starts[0]), path.heading(t))
        if self.mission.items:
            self.mission.state = MSG.MISSION_STATE_PAUSED

    def _mission_message(self, msg, address) -> None:
        """The mission protocol (:mod:`fcs.mission_protocol`); a new or cleared mission is saved."""
        if msg.target_system not in (0, self.system_id):
            return
        reply = self.mission.on_message(msg, address, time.monotonic())
        self._mission_reply(reply)
        if reply.changed:
            self._stop_mission()
            save_mission(self.mission_path, self.mission.items)
            self.log(f"mission of {len(self.mission.items)} items saved")

    def _mission_reply(self, reply) -> None:
        for message in reply.messages:
            self.gcs.send(message, to=reply.to)
        if reply.text:
            self.statustext(reply.text, MSG.MAV_SEVERITY_WARNING)

    def on_tick(self) -> None:
        """The mission upload's retries and timeout (wall clock)."""
        if self.mission.uploading:
            self._mission_reply(self.mission.poll(time.monotonic()))

    def _set_mode_message(self, msg, address) -> None:
        """SET_MODE (QGroundControl's route for every mode): PX4 AUTO / MISSION (custom_mode main byte 2, sub byte
        3) starts the mission as mode MISSION does; anything else is refused with a STATUSTEXT (no ACK exists)."""
        if msg.target_system != self.system_id:
            return
        mode = ((msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF)
        if not msg.base_mode & MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or mode != PX4_AUTO_MISSION:
            reason = f"leader set mode {mode[0]}/{mode[1]}: the leader flies missions only (PX4 AUTO/MISSION, 4/4)"
        else:
            _, reason = self._start_mission(self.mission.current, len(self.mission.items) - 1)
        if reason:
            self.statustext(reason, MSG.MAV_SEVERITY_WARNING)

    def _start_mission(self, first: int, last: int) -> tuple[int, str]:
        """Fly items ``first``..``last`` of the mission from where the reference is (it must be at rest)."""
        items = self.mission.items
        if not items:
            return MSG.MAV_RESULT_DENIED, "mission start refused: no mission uploaded"
        if not 0 <= first <= last < len(items):
            return MSG.MAV_RESULT_DENIED, f"mission start refused: items {first}..{last} not in 0..{len(items) - 1}"
        t = self.clock_us * 1e-6
        now = self.reference(t)
        if float(np.linalg.norm(now[3:6])) > 0.05:
            return MSG.MAV_RESULT_TEMPORARILY_REJECTED, "mission start refused: leader moving (goto a point first)"
        try:
            steps = [self._check_item(item) for item in items[first:last + 1]]
        except MissionItemError as refusal:  # the envelope changed since the upload
            return MSG.MAV_RESULT_DENIED, f"mission start refused: {refusal}"
        legs = mission_legs(steps, now[0:3].copy(), self.move_speed_mps, self.envelope.alt_min_m)
        if not legs:
            return MSG.MAV_RESULT_DENIED, f"mission start refused: items {first}..{last} move nothing"
        self.trajectory = self.flying = MissionPath(now[0:3].copy(), legs, t, float(now[9]))
        self.move, self._reached_reported = None, 0
        self.mission.current, self.mission.state = legs[0].seq, MSG.MISSION_STATE_ACTIVE
        self.gcs.send(self.mission.current_message())
        self.statustext(f"leader: mission of {last - first + 1} items at {self.move_speed_mps:g} m/s")
        return MSG.MAV_RESULT_ACCEPTED, ""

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
            self._stop_mission()
            self.move = SmoothMove(self.reference(t)[0:3].copy(), target, t, self.move_speed_mps)
            self.statustext(f"leader: moving to {target.round(2).tolist()}")
            self.gcs.send(MSG.MAVLink_position_target_local_ned_message(
                self.clock_us // 1000, MSG.MAV_FRAME_LOCAL_NED, msg.type_mask, *target, 0, 0, 0, 0, 0, 0, 0, 0))

    def on_command(self, command: int, params: list[float], msg) -> tuple[int, str]:
        """Leader paths (heliform commands), missions (start, mode MISSION), repositions and the speed of its moves."""
        if command == MSG.MAV_CMD_DO_REPOSITION:  # NaN params mean "unchanged" (fcs.guided)
            return leader_reposition(self, params, self.clock_us * 1e-6)
        if command == MSG.MAV_CMD_MISSION_START:
            n = len(self.mission.items)
            first = int(params[0]) if math.isfinite(params[0]) and params[0] >= 0 else self.mission.current
            # 0 (QGC, MAVSDK, MAVProxy send it) or NaN: to the end
            last = int(params[1]) if math.isfinite(params[1]) and params[1] > 0 else n - 1
            return self._start_mission(first, last)
        if command == MSG.MAV_CMD_DO_SET_MODE:
            mode = (params[1], params[2])
            if not int(params[0]) & MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or mode != PX4_AUTO_MISSION:
                return MSG.MAV_RESULT_UNSUPPORTED, (f"leader set mode {params[1]:g}/{params[2]:g}: the leader flies "
                                                    "missions only (PX4 AUTO/MISSION, 4/4)")
            return self._start_mission(self.mission.current, len(self.mission.items) - 1)
        if command == MSG.MAV_CMD_DO_CHANGE_SPEED:
            speed = params[1]
            if math.isnan(speed) or speed == -1.0:  # the spec's "no change"
                return MSG.MAV_RESULT_ACCEPTED, ""
            if not 0.0 < speed <= 20.0:
                return MSG.MAV_RESULT_DENIED, f"leader speed {speed:g} m/s not in (0, 20]"
            self.move_speed_mps = float(speed)
            return MSG.MAV_RESULT_ACCEPTED, ""
        if not all(math.isfinite(p) for p in params[:4]):
            return MSG.MAV_RESULT_DENIED, f"leader command {command}: parameters must be finite"
        t = self.clock_us * 1e-6
        now = self.reference(t)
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
        self._stop_mission()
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
        if msg_id == MSG.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission.current_message()
        return None

    def close(self) -> None:
        try:
            self.link.close()
        finally:
            super().close()
