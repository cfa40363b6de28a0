"""The commander of a follower: arming, mode requests, setpoints and the GCS link-loss failsafe.

The pilot's side of :class:`fcs.service.VehicleService` (PX4's commander): it turns
COMMAND_LONG/INT requests (one dispatch table keyed by MAV_CMD), the SET_MODE message,
SET_POSITION_TARGET_LOCAL_NED and the ground-station failsafe (:mod:`fcs.gcs_failsafe`) into
requests to the pure :class:`fcs.modes.ModeMachine`. Modes arrive in PX4's encoding and are
decoded by :mod:`heliform.px4_mode` (MAV_CMD_DO_SET_MODE, SET_MODE, MAV_CMD_DO_SET_STANDARD_MODE);
MAV_CMD_NAV_RETURN_TO_LAUNCH returns home, MAV_CMD_NAV_LAND and MAV_CMD_DO_LAND_START land here.
A refusal is a ``(MAV_RESULT, reason)`` pair; the node sends the COMMAND_ACK and the STATUSTEXT
(conventions.md section 3).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from fcs.envelope import Envelope, EnvelopeAction
from fcs.gcs_failsafe import FailsafeAction, GcsFailsafe
from fcs.guided import Guided, GuidedError
from fcs.modes import Mode, RefusedError, ReturnPlan, return_altitude
from heliform import px4_mode
from heliform.mavlink import heliform_dialect as mavlink

if TYPE_CHECKING:
    from fcs.service import VehicleService

__all__ = ["Commander"]

MSG = mavlink
#: ``param2`` of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm in the air (the MAVLink magic number).
FORCE_DISARM = 21196.0
#: Wall seconds between two checks of the ground-station failsafe.
FAILSAFE_CHECK_S = 0.1

Result = tuple[int, str]


class Commander:
    """Arming and mode requests of ``vehicle`` (its modes, parameters, state and controller).

    Parameters
    ----------
    vehicle : VehicleService
        The follower whose :attr:`~fcs.service.VehicleService.modes` this commands.
    """

    def __init__(self, vehicle: VehicleService) -> None:
        self.vehicle = vehicle
        self.gcs_failsafe = GcsFailsafe()
        self._next_failsafe_check = 0.0  # time.monotonic() of the next failsafe check
        self._breach: str | None = None  # the envelope breach in progress
        #: envelope breaches in flight so far (each told once)
        self.breaches = 0
        self.guided = Guided(vehicle)
        self._commands: dict[int, Callable[[list[float], float], Result]] = {
            MSG.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            MSG.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            MSG.MAV_CMD_NAV_LAND: self._land,
            # a helicopter's landing sequence is landing where it is (MAVProxy's ``land`` sends this)
            MSG.MAV_CMD_DO_LAND_START: self._land,
            MSG.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._rtl,
            MSG.MAV_CMD_DO_SET_MODE: self._set_mode,
            MSG.MAV_CMD_DO_SET_STANDARD_MODE: self._set_standard_mode,
            MSG.MAV_CMD_DO_REPOSITION: self.guided.reposition,
            MSG.MAV_CMD_DO_CHANGE_SPEED: self.guided.change_speed,
            MSG.MAV_CMD_MISSION_START: self._mission_start,
        }

    def add_command(self, command: int, handler: Callable[[list[float], float], Result]) -> None:
        """Route MAV_CMD ``command`` to ``handler(params, t)`` (a part of the vehicle that owns the command)."""
        self._commands[command] = handler

    # -- commands --------------------------------------------------------------------------
    def command(self, command: int, params: list[float]) -> Result:
        """A COMMAND_LONG/INT of the follower: (MAV_RESULT, reason); any command ends an automatic hold."""
        v = self.vehicle
        v.loss_hold = v.missing_hold = False  # the pilot decides from here on
        t = v.clock_us * 1e-6
        handler = self._commands.get(command)
        if handler is None:
            return MSG.MAV_RESULT_UNSUPPORTED, f"command {command} is not supported"
        try:
            return handler(params, t)
        except RefusedError as refusal:
            return MSG.MAV_RESULT_DENIED, str(refusal)

    def _arm_disarm(self, params: list[float], t: float) -> Result:
        v = self.vehicle
        if params[0] == 1.0:
            if v.modes.armed:
                return MSG.MAV_RESULT_ACCEPTED, ""  # already armed (maybe airborne): changes nothing
            behind = self.realtime_refusal()
            if behind is not None:
                return MSG.MAV_RESULT_DENIED, behind
            v.modes.arm(v.plant.up)
            v.controller = v.new_controller()
            v.home_ned = v.x[0:3].copy()
        elif params[0] == 0.0:
            force = params[1] == FORCE_DISARM
            altitude = -float(v.x[2])
            airborne = v.modes.armed and altitude > 0.2
            v.modes.disarm(altitude, force=force)
            if force and airborne:  # the pilot's kill switch: possible, never silent
                v.statustext(f"FORCED DISARM in flight at {altitude:.1f} m by {v.source_text()}",
                             MSG.MAV_SEVERITY_CRITICAL)
        else:
            return MSG.MAV_RESULT_DENIED, f"arm/disarm: param1 must be 0 or 1, got {params[0]}"
        return MSG.MAV_RESULT_ACCEPTED, ""

    def realtime_refusal(self) -> str | None:
        """Why arming is refused in real time (the loop skips states: :mod:`fcs.realtime_check`), or None."""
        window = self.vehicle.rt_skips
        seen = None if window is None else window.fraction()
        if seen is None:
            return None
        share, span_s = seen
        limit = self.vehicle.params.service("rt_skip_max_pct")
        if 100.0 * share <= limit:
            return None
        return (f"arming refused: the real-time loop skipped {100 * share:.0f}% of plant states in the last "
                f"{span_s:.1f} s (COM_RT_SKIP_MAX {limit:g}%): this machine cannot carry the fleet in real time "
                "(fewer vehicles per core, or lockstep)")

    def _takeoff(self, params: list[float], t: float) -> Result:
        v = self.vehicle
        try:  # NaN params (the spec's "unchanged / default"), the altitude's frame (fcs.guided)
            target, heading = self.guided.check_takeoff(params)
        except GuidedError as why:
            return MSG.MAV_RESULT_DENIED, str(why)
        envelope = self.envelope()
        if math.isfinite(target) and target > envelope.alt_max_m:
            return MSG.MAV_RESULT_DENIED, f"takeoff refused: {target:g} m above GF_ALT_MAX {envelope.alt_max_m:g} m"
        if math.isfinite(target) and 0.0 < target < envelope.alt_min_m:
            return MSG.MAV_RESULT_DENIED, f"takeoff refused: {target:g} m below GF_ALT_MIN {envelope.alt_min_m:g} m"
        if v.modes.mode == Mode.ARMED:
            v.controller = v.new_controller()
        v.modes.takeoff(t, v.x[0:3], float(target), v.params.service("takeoff_speed_mps"))
        v.heading_hold = heading
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _land(self, params: list[float], t: float) -> Result:
        v = self.vehicle
        try:
            heading = self.guided.check_land(params)
        except GuidedError as why:
            return MSG.MAV_RESULT_DENIED, str(why)
        v.modes.land(t, v.x[0:3], v.params.service("land_speed_mps"))
        v.heading_hold = heading
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _rtl(self, params: list[float], t: float) -> Result:
        """Return to launch (:meth:`fcs.modes.ModeMachine.rtl`): home is where the vehicle last armed."""
        v = self.vehicle
        if v.home_ned is None:
            return MSG.MAV_RESULT_DENIED, "return refused: no home position"
        service = v.params.service
        altitude = return_altitude(-float(v.x[2]), service("rtl_return_alt_m"), service("gf_alt_max_m"))
        plan = ReturnPlan(v.home_ned.copy(), altitude, service("takeoff_speed_mps"), service("rtl_speed_mps"),
                          service("land_speed_mps"))
        v.modes.rtl(t, v.x[0:3], plan)
        v.heading_hold = float(v.x[8])
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _mission_start(self, params: list[float], t: float) -> Result:
        """MAV_CMD_MISSION_START: fly the vehicle's own mission (:class:`fcs.vehicle_mission.VehicleMission`)."""
        return self.vehicle.vehicle_mission.start(params, t)

    def _set_mode(self, params: list[float], t: float) -> Result:
        """MAV_CMD_DO_SET_MODE: param1 mode flags (CUSTOM_MODE_ENABLED), param2 PX4 main mode, param3 sub mode."""
        return self.enter(px4_mode.decode_set_mode(params[0], params[1], params[2]), t)

    def _set_standard_mode(self, params: list[float], t: float) -> Result:
        """MAV_CMD_DO_SET_STANDARD_MODE: param1 a MAV_STANDARD_MODE."""
        return self.enter(px4_mode.decode_standard_mode(params[0]), t)

    def enter(self, target: Mode | px4_mode.Refusal, t: float) -> Result:
        """Enter the mode a request decoded to (:mod:`heliform.px4_mode`), or pass its refusal on."""
        if isinstance(target, px4_mode.Refusal):
            return target.result, target.reason
        v = self.vehicle
        nan = [math.nan] * 7
        if target == Mode.HOLD:
            v.modes.hold(t, v.x[0:3])
            v.heading_hold = float(v.x[8])
        elif target == Mode.FORMATION:
            v.modes.formation()
        elif target == Mode.LAND:
            return self._land(nan, t)
        elif target == Mode.RTL:
            return self._rtl(nan, t)
        elif target == Mode.TAKEOFF:
            if v.modes.mode == Mode.TAKEOFF:
                return MSG.MAV_RESULT_ACCEPTED, ""
            if v.modes.mode != Mode.ARMED:
                state = "not armed" if not v.modes.armed else "already flying"
                return MSG.MAV_RESULT_DENIED, f"set mode TAKEOFF: only armed on the ground ({state})"
            return self._takeoff(nan, t)  # to TKO_ALT_M, as PX4's AUTO.TAKEOFF climbs to MIS_TAKEOFF_ALT
        elif target == Mode.MISSION:
            start = self._commands.get(MSG.MAV_CMD_MISSION_START)
            if start is None:
                return MSG.MAV_RESULT_DENIED, "set mode MISSION refused: no mission loaded"
            return start([math.nan] * 7, t)  # from the current item to the end, as PX4's AUTO.MISSION resumes
        else:
            return MSG.MAV_RESULT_DENIED, f"set mode {target.name}: use arm/disarm or takeoff"
        return MSG.MAV_RESULT_ACCEPTED, ""

    def on_set_mode(self, msg, address) -> None:
        """The SET_MODE message (QGroundControl's route for every mode change): decoded as
        MAV_CMD_DO_SET_MODE is, from custom_mode's bytes 2 (main) and 3 (sub). It has no
        acknowledgement: a refusal is a STATUSTEXT, success shows in the HEARTBEAT."""
        v = self.vehicle
        if msg.target_system != v.system_id:
            return
        v.loss_hold = v.missing_hold = False  # the pilot decides from here on
        main, sub = px4_mode.main_sub(msg.custom_mode)
        before = v.modes.mode
        try:
            result, reason = self.enter(px4_mode.decode_set_mode(msg.base_mode, main, sub), v.clock_us * 1e-6)
        except RefusedError as refusal:
            result, reason = MSG.MAV_RESULT_DENIED, str(refusal)
        v.audit_event("set_mode", address, msg, main=main, sub=sub, result=int(result), reason=reason,
                      mode_before=before.name, mode_after=v.modes.mode.name)
        if result != MSG.MAV_RESULT_ACCEPTED:
            v.errors["commands_refused"] += 1
            v.statustext(reason, MSG.MAV_SEVERITY_WARNING)

    # -- setpoints -------------------------------------------------------------------------
    def on_setpoint(self, msg, address) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: hold at the target (reached smoothly), echoed as POSITION_TARGET_LOCAL_NED."""
        v = self.vehicle
        if msg.target_system not in (0, v.system_id):
            return
        target = np.array([msg.x, msg.y, msg.z], dtype=float)
        if msg.coordinate_frame != MSG.MAV_FRAME_LOCAL_NED or (msg.type_mask & 0b111):
            v.statustext("setpoint refused: only LOCAL_NED positions", MSG.MAV_SEVERITY_WARNING)
            return
        if self.fly_setpoint(target, msg, address):
            v.gcs.send(MSG.MAVLink_position_target_local_ned_message(
                v.clock_us // 1000, MSG.MAV_FRAME_LOCAL_NED, msg.type_mask, *target, 0, 0, 0, 0, 0, 0, 0, 0))

    def fly_setpoint(self, target: np.ndarray, msg, address) -> bool:
        """Hold at ``target`` (NED, m; reached smoothly) if the envelope and the mode allow it; every
        outcome told (STATUSTEXT) and audited. True when the vehicle flies there (the caller echoes it)."""
        v = self.vehicle
        outside = self.envelope().refusal(target)
        if outside is not None:
            v.statustext(f"setpoint refused: {outside}", MSG.MAV_SEVERITY_WARNING)
            v.audit_event("setpoint", address, msg, result="refused", target=target, reason=outside)
            return False
        try:
            v.modes.hold(v.clock_us * 1e-6, v.x[0:3], target, v.params.service("takeoff_speed_mps"))
        except RefusedError as refusal:
            v.statustext(str(refusal), MSG.MAV_SEVERITY_WARNING)
            return False
        v.setpoint = target
        v.heading_hold = float(v.x[8])
        v.audit_event("setpoint", address, msg, result="accepted", target=target)
        return True

    # -- envelope ---------------------------------------------------------------------------
    def envelope(self) -> Envelope:
        """The envelope of the current ``GF_*`` parameters."""
        return Envelope.from_params(self.vehicle.params.service)

    def check_envelope(self, t: float, x: np.ndarray, neighbours_ned: np.ndarray | None = None) -> str | None:
        """The true position against the envelope in flight; a new breach triggers ``GF_ACTION``.

        Returns the breach (text) or None. A breach is told once until the vehicle is back inside.
        """
        v = self.vehicle
        mode = v.modes.mode
        if not v.modes.armed or mode == Mode.ARMED:
            self._breach = None
            return None
        envelope = self.envelope()
        breach = envelope.refusal(x[0:3], floor=mode in (Mode.HOLD, Mode.FORMATION, Mode.MISSION))
        if breach is None and neighbours_ned is not None:
            close = envelope.too_close(x[0:3], neighbours_ned)
            if close is not None:
                breach = f"{close[1]:.2f} m from a neighbour, below GF_MIN_SEP {envelope.min_sep_m:g} m"
        if breach is None or self._breach is not None:
            self._breach = breach
            return breach
        self._breach = breach
        self.breaches += 1
        action = envelope.action
        returning = mode in (Mode.LAND, Mode.RTL)  # already on the way down or home: keep going
        if action == EnvelopeAction.HOLD and not returning:
            v.loss_hold = v.missing_hold = False
            v.modes.hold(t, x[0:3], envelope.clamp(x[0:3], floor=True), v.params.service("takeoff_speed_mps"))
            v.controller.set_solo(True)
            v.heading_hold = float(x[8])
            what = "holding inside (GF_ACTION 1)"
        elif action == EnvelopeAction.LAND and not returning:
            v.modes.land(t, x[0:3], v.params.service("land_speed_mps"))
            v.controller.set_solo(True)
            v.heading_hold = float(x[8])
            what = "landing (GF_ACTION 2)"
        elif action == EnvelopeAction.RTL and not returning:
            v.loss_hold = v.missing_hold = False
            result, reason = self._rtl([math.nan] * 7, t)
            if result == MSG.MAV_RESULT_ACCEPTED:
                v.controller.set_solo(True)
                what = "returning to launch (GF_ACTION 3)"
            else:  # no home: land where it is rather than stay outside
                v.modes.land(t, x[0:3], v.params.service("land_speed_mps"))
                v.controller.set_solo(True)
                v.heading_hold = float(x[8])
                what = f"landing ({reason})"
        else:
            what = "warning only (GF_ACTION 0)" if action == EnvelopeAction.WARN else f"already in {mode.name}"
        v.statustext(f"envelope breach: {breach}: {what}", MSG.MAV_SEVERITY_CRITICAL)
        v.audit_event("envelope", None, None, breach=breach, action=int(action), mode=v.modes.mode.name)
        return breach

    # -- failsafe --------------------------------------------------------------------------
    def check_failsafe(self) -> None:
        """The ground-station link-loss failsafe (:mod:`fcs.gcs_failsafe`), checked every 0.1 wall s."""
        now = time.monotonic()
        if now < self._next_failsafe_check:
            return
        self._next_failsafe_check = now + FAILSAFE_CHECK_S
        v = self.vehicle
        flying = v.modes.armed and v.modes.mode in (Mode.TAKEOFF, Mode.HOLD, Mode.FORMATION, Mode.MISSION)
        timeout = v.params.service("gcs_failsafe_timeout_s")
        event = self.gcs_failsafe.check(now, v.gcs.last_gcs_heartbeat, timeout, flying)
        if event == "regained":
            v.statustext("ground station link regained")
        elif event == "lost":
            action = FailsafeAction(int(v.params.service("gcs_failsafe_action")))
            t = v.clock_us * 1e-6
            why = f"ground station link lost for {timeout:g} s"
            if action == FailsafeAction.HOLD:
                v.loss_hold = v.missing_hold = False  # the pilot's failsafe: no automatic resume
                v.modes.hold(t, v.x[0:3])
                v.heading_hold = float(v.x[8])
                v.statustext(f"{why}: holding (GCS_FS_ACT 1)", MSG.MAV_SEVERITY_CRITICAL)
            elif action == FailsafeAction.LAND:
                v.modes.land(t, v.x[0:3], v.params.service("land_speed_mps"))
                v.heading_hold = float(v.x[8])
                v.statustext(f"{why}: landing (GCS_FS_ACT 2)", MSG.MAV_SEVERITY_CRITICAL)
            else:
                v.statustext(f"{why}: continuing (GCS_FS_ACT 0)", MSG.MAV_SEVERITY_WARNING)
