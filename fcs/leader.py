"""The virtual leader: a MAVLink node with its own system id that flies a reference path.

It has no helicopter. It joins the lockstep like a vehicle (the world sends it time ticks and
waits for its answer), so its clock is the fleet's. At every outer-loop tick it publishes
``[p_0, v_0, a_0, heading]`` for that tick, which the followers with ``a_i0 > 0`` wait for.
It flies the scenario's ``[leader]`` trajectory. A ``SET_POSITION_TARGET_LOCAL_NED`` moves it
smoothly to the target, where it holds.
"""

from __future__ import annotations

from typing import TextIO

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcs.control.gains import load_controller_config
from fcs.control.trajectory import trajectory_from_table
from fcs.control.vehicle import LEADER_FIELDS
from fcs.modes import SmoothMove
from fcs.neighbours import NeighbourLink
from fcs.node import MavlinkNode
from fcs.plant_link import PlantSample
from heliform.fleet import Fleet

__all__ = ["LeaderService"]

MSG = mavlink


class LeaderService(MavlinkNode):
    """The fleet's virtual leader (system id ``fleet.leader_system_id``)."""

    mav_type = MSG.MAV_TYPE_GENERIC

    def __init__(self, fleet: Fleet, log: TextIO | None = None) -> None:
        super().__init__(fleet, fleet.leader_system_id, fleet.scenario.nominal, log)
        scenario = fleet.scenario
        self.trajectory = trajectory_from_table(scenario.table("leader"))
        override = scenario.table("controller") if "controller" in scenario.root else None
        config = load_controller_config(override)
        self.outer_us = config.rates.periods_us()[1]
        self.previous_rule = config.neighbour_tick == "previous"
        self._unpublished: int | None = None
        self.link = NeighbourLink(fleet.leader_system_id, fleet)
        self.link.subscribe([], leader=False)
        self.move: SmoothMove | None = None
        self.state = np.zeros(LEADER_FIELDS)

    def reference(self, t: float) -> np.ndarray:
        """The leader state ``(10,)`` at t: the path, or the move to a setpoint."""
        if self.move is None:
            self.state[0:9] = self.trajectory.sample(t)
            self.state[9] = self.trajectory.heading(t)
        else:
            p, v, a = self.move.sample(t)
            self.state[0:3], self.state[3:6], self.state[6:9] = p, v, a
        return self.state

    def on_sample(self, sample: PlantSample) -> tuple[np.ndarray, bool]:
        state = self.reference(sample.t_us * 1e-6)
        if sample.t_us % self.outer_us == 0:
            if self.previous_rule and sample.t_us >= self.outer_us:
                self._unpublished = sample.t_us  # nobody waits for it inside this tick
            else:
                self.link.publish(sample.t_us, state)
        return np.zeros(4), False

    def after_answer(self) -> None:
        if self._unpublished is not None:
            t_us, self._unpublished = self._unpublished, None
            self.link.publish(t_us, self.state)

    def heartbeat_modes(self) -> tuple[int, int, int]:
        return MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, MSG.MAV_STATE_ACTIVE

    def on_message(self, msg, address) -> None:
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system in (0, self.system_id):
            target = np.array([msg.x, msg.y, msg.z], dtype=float)
            if msg.coordinate_frame != MSG.MAV_FRAME_LOCAL_NED or not np.all(np.isfinite(target)):
                self.statustext("leader setpoint refused: need a finite LOCAL_NED position", MSG.MAV_SEVERITY_WARNING)
                return
            t = self.clock_us * 1e-6
            self.move = SmoothMove(self.reference(t)[0:3].copy(), target, t, 1.0)
            self.statustext(f"leader: moving to {target.round(2).tolist()}")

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
