"""The telemetry of a follower: its streams, HELIFORM_FORMATION_STATUS and the loop-timing values.

:class:`fcs.node.MavlinkNode` schedules the streams (their periods, and phases per system id
and per stream); this module forms the messages a follower sends when one comes due or is
requested (MAV_CMD_REQUEST_MESSAGE), by MAVLink message id: ATTITUDE, LOCAL_POSITION_NED,
GLOBAL_POSITION_INT, SYS_STATUS, NAMED_VALUE_FLOAT (loop timing),
HELIFORM_FORMATION_STATUS (definitions in docs/protocol.md), the standard state messages
(EXTENDED_SYS_STATE, GPS_RAW_INT, VFR_HUD, ALTITUDE: :mod:`fcs.state_messages`), HOME_POSITION
(:mod:`fcs.home`), ESTIMATOR_STATUS (on the ``ekf`` state source only, :mod:`fcs.plant_sensing`), and
the HEARTBEAT's modes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from fcs.control.attitude import AttitudeController
from fcs.control.formation import FormationLaw
from fcs.formation_change import mask_of
from fcs.formation_protocol import transition_end_us
from fcs.modes import Mode
from fcs.node import DEFAULT_STREAMS_US
from fcs.state_messages import (
    BATTERY_UNKNOWN,
    altitude,
    extended_sys_state,
    gps_raw_int,
    landed_state,
    sensor_masks,
    vfr_hud,
)
from heliform import px4_mode
from heliform.mavlink import heliform_dialect as mavlink
from heliform.sensor_profiles import load_sensor_profile

if TYPE_CHECKING:
    from fcs.service import VehicleService

__all__ = ["FORMATION_STATUS_US", "VEHICLE_STREAMS_US", "VehicleTelemetry"]

MSG = mavlink
FORMATION_STATUS_US = 250_000
"""Default period of HELIFORM_FORMATION_STATUS (4 Hz of link time)."""
#: A follower's streams and their default periods, us of the link clock (in this order: it sets their phases).
#: HOME_POSITION is off by default (period 0): it goes out when the home changes and on request.
VEHICLE_STREAMS_US = {**DEFAULT_STREAMS_US, MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS: FORMATION_STATUS_US,
                      MSG.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1_000_000, MSG.MAVLINK_MSG_ID_GPS_RAW_INT: 200_000,
                      MSG.MAVLINK_MSG_ID_VFR_HUD: 250_000, MSG.MAVLINK_MSG_ID_ALTITUDE: 250_000,
                      MSG.MAVLINK_MSG_ID_CURRENT_MODE: 1_000_000, MSG.MAVLINK_MSG_ID_HOME_POSITION: 0,
                      MSG.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 500_000}
#: ESTIMATOR_STATUS flags of an aligned estimator (EKF2's when it fuses GNSS, baro and magnetometer).
ESTIMATOR_OK = (MSG.ESTIMATOR_ATTITUDE | MSG.ESTIMATOR_VELOCITY_HORIZ | MSG.ESTIMATOR_VELOCITY_VERT
                | MSG.ESTIMATOR_POS_HORIZ_REL | MSG.ESTIMATOR_POS_HORIZ_ABS | MSG.ESTIMATOR_POS_VERT_ABS
                | MSG.ESTIMATOR_PRED_POS_HORIZ_REL | MSG.ESTIMATOR_PRED_POS_HORIZ_ABS)


class VehicleTelemetry:
    """The messages of ``vehicle``'s streams, formed from its state when asked for."""

    def __init__(self, vehicle: VehicleService) -> None:
        self.vehicle = vehicle
        #: builders by MAVLink message id: time_boot_ms -> a message or a list of them
        self._builders: dict[int, Callable[[int], object]] = {
            MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS: lambda ms: self.formation_status(),
            MSG.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            MSG.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self.timing_values,
            MSG.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            MSG.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            MSG.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            MSG.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            MSG.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            MSG.MAVLINK_MSG_ID_HOME_POSITION: vehicle.home.message,
            MSG.MAVLINK_MSG_ID_CURRENT_MODE: self._current_mode,
            MSG.MAVLINK_MSG_ID_AVAILABLE_MODES: lambda ms: self.available_modes(),
            MSG.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
        }
        self._truth_gnss = load_sensor_profile("truth").gnss

    @property
    def gnss(self):
        """The receiver GPS_RAW_INT describes: the sensor profile's on the ``ekf`` source, else exact."""
        sensing = self.vehicle.plant.sensing
        return self._truth_gnss if sensing is None else sensing.profile.gnss

    def message(self, msg_id: int, time_boot_ms: int):
        """The message (or list of messages) of stream ``msg_id`` now, or None if it has none."""
        build = self._builders.get(msg_id)
        return None if build is None else build(time_boot_ms)

    def heartbeat_modes(self) -> tuple[int, int, int]:
        """(base_mode, custom_mode, system_status) of the HEARTBEAT, the mode in PX4's encoding
        (:mod:`heliform.px4_mode`)."""
        v = self.vehicle
        mode = v.modes.mode
        status = MSG.MAV_STATE_ACTIVE if v.modes.armed else MSG.MAV_STATE_STANDBY
        if not v.plant.up:
            status = MSG.MAV_STATE_CRITICAL if v.modes.armed else MSG.MAV_STATE_UNINIT
        return px4_mode.base_mode(mode, v.modes.armed), px4_mode.custom_mode(mode), status

    def _current_mode(self, time_boot_ms: int):
        """CURRENT_MODE: the standard mode (NON_STANDARD for READY and FORMATION) and the PX4 custom_mode;
        intended_custom_mode 0 (not tracked: the spec's "unknown")."""
        mode = self.vehicle.modes.mode
        return MSG.MAVLink_current_mode_message(px4_mode.standard_mode(mode), px4_mode.custom_mode(mode), 0)

    def available_modes(self) -> list | None:
        """AVAILABLE_MODES on MAV_CMD_REQUEST_MESSAGE: param2 = mode index from 1, 0 (or NaN) every mode; None
        for an index out of range."""
        rows = px4_mode.available_modes()
        request, _ = self.vehicle.command_origin
        index = getattr(request, "param2", 0.0)
        if math.isnan(index) or index == 0:
            chosen = list(enumerate(rows, 1))
        elif float(index).is_integer() and 1 <= index <= len(rows):
            chosen = [(int(index), rows[int(index) - 1])]
        else:
            return None
        return [MSG.MAVLink_available_modes_message(len(rows), k, r.standard_mode, r.custom_mode, r.properties,
                                                    r.name.encode()) for k, r in chosen]

    def _attitude(self, time_boot_ms: int):
        x = self.vehicle.x
        return MSG.MAVLink_attitude_message(time_boot_ms, *x[6:9], *x[9:12])

    def _local_position(self, time_boot_ms: int):
        return MSG.MAVLink_local_position_ned_message(time_boot_ms, *self.vehicle.x[0:6])

    def _global_position(self, time_boot_ms: int):
        x = self.vehicle.x
        return self.vehicle.global_position(time_boot_ms, x[0:3], x[3:6], x[8])

    def _sys_status(self, time_boot_ms: int):
        v = self.vehicle
        pc = v.plant.counters
        # every datagram dropped: malformed, refused by signing, or over its source's rate (dropped unparsed)
        errors = (pc.malformed + pc.bad_crc + pc.rejected + pc.stale + v.gcs.counters.malformed
                  + v.gcs.counters.refused_signing + v.gcs.peers.counters.rate_limited)
        present, enabled, health = sensor_masks(v.plant.up, v.commander.realtime_refusal() is None)
        return MSG.MAVLink_sys_status_message(
            present, enabled, health, v.load_permille, *BATTERY_UNKNOWN, 0, min(errors, 65535),
            min(v.overruns, 65535), min(v.neighbour_waits_failed, 65535),
            min(v.link.counters().refused_total, 65535), min(v.errors["commands_refused"], 65535))

    def _extended_sys_state(self, time_boot_ms: int):
        v = self.vehicle
        return extended_sys_state(landed_state(v.modes.mode, -float(v.x[2]), v.modes.rtl_phase))

    def _gps_raw_int(self, time_boot_ms: int):
        v = self.vehicle
        if v.last_state_us is None:
            return None  # no fix before the first state
        return gps_raw_int(v.clock_us, v.x[0:3], v.x[3:6], v.home.origin, self.gnss)

    def _estimator_status(self, time_boot_ms: int):
        """ESTIMATOR_STATUS of the onboard estimator (None on the ``truth`` source: not sent): EKF2's flags
        once aligned (0 before), its last test ratios (``pos_vert_ratio`` the baro height's; no height
        above ground or airspeed sensor: 0) and the 1-sigma position accuracy from its covariance (m)."""
        sensing = self.vehicle.plant.sensing
        if sensing is None:
            return None
        est = sensing.vehicle.estimator
        ratios = est.test_ratios()
        sigma = np.sqrt(np.maximum(np.diag(est.P)[0:3], 0.0))
        return MSG.MAVLink_estimator_status_message(
            self.vehicle.clock_us, ESTIMATOR_OK if sensing.aligned else 0, ratios["vel"], ratios["pos_horiz"],
            ratios["hgt"], ratios["mag"], 0.0, 0.0, float(math.hypot(sigma[0], sigma[1])), float(sigma[2]))

    def _vfr_hud(self, time_boot_ms: int):
        v = self.vehicle
        throttle = float(v.u[0]) / v.nominal.T_M_max_N if v.modes.armed else 0.0
        return vfr_hud(v.x[0:3], v.x[3:6], float(v.x[8]), throttle, v.fleet.home_alt_m)

    def _altitude(self, time_boot_ms: int):
        v = self.vehicle
        return altitude(v.clock_us, v.x[0:3], v.home_ned, v.fleet.home_alt_m)

    def timing_values(self, time_boot_ms: int) -> list:
        """NAMED_VALUE_FLOAT: loop jitter p99 (us, wall) and overruns per loop, skipped states."""
        v = self.vehicle
        values = []
        for key, timing in v.loop_timing.items():
            summary = timing.summary()
            jitter = summary["jitter_p99_us"]
            values.append((f"{key.upper()[:3]}_JIT99", math.nan if jitter is None else jitter))
            values.append((f"{key.upper()[:3]}_OVRN", float(summary["overruns"])))
        values.append(("SKIPPED", float(v.skipped_states)))
        values.append(("SIGN_REF", float(v.gcs.counters.refused_signing)))
        return [MSG.MAVLink_named_value_float_message(time_boot_ms, name.encode(), value) for name, value in values]

    def formation_status(self):
        """HELIFORM_FORMATION_STATUS now (definitions in docs/protocol.md)."""
        v = self.vehicle
        t_us = v.clock_us
        t = t_us * 1e-6
        delta, _, _ = v.slots.sample(t)
        slot = delta[v.index]
        flags = 0
        error = math.nan
        leader = v.link.latest(v.fleet.leader_system_id)
        if leader is not None:
            fields = leader.sample.fields
            ahead_s = (t_us - leader.sample.t_us) * 1e-6
            p0 = fields[0:3] + fields[3:6] * ahead_s
            error = float(np.linalg.norm(v.x[0:3] - p0 - slot))
            if abs(ahead_s) <= 1.0:
                flags |= MSG.HELIFORM_FORMATION_FLAGS_LEADER_HEARD
        age_max_us = 0
        for sender in v.waited_ids():
            last = v.link.latest(sender)
            age_max_us = max(age_max_us, 2**62 if last is None else t_us - last.sample.t_us)
        if age_max_us <= v.controller.outer_us:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_NEIGHBOURS_FRESH
        observer_flags, outer_d, inner_d, consensus = self._controller_status()
        flags |= observer_flags
        pending = v.formations.pending
        if pending is not None:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_PENDING
        if transition_end_us(v.slots) > t_us:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_TRANSITION
        return MSG.MAVLink_heliform_formation_status_message(
            t_us, v.formations.active_id, 0 if pending is None else pending.formation_id,
            0 if pending is None else pending.activation_us, error, consensus, outer_d, inner_d, *slot,
            mask_of(v.neighbour_ids), min(65535, age_max_us // 1000), flags, len(v.neighbour_ids),
            1 if v.uses_leader else 0, int(v.modes.mode))

    def _controller_status(self) -> tuple[int, float, float, float]:
        """(observer flags, |outer d_hat|, |inner d_hat|, |consensus error|) of the controller (NaN: none)."""
        v = self.vehicle
        flags = 0
        outer, inner = v.controller.outer, v.controller.inner
        outer_d = inner_d = math.nan
        observers = isinstance(outer, FormationLaw) and isinstance(inner, AttitudeController)
        if observers and v.controller.config.use_observer:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_OBSERVERS_ENABLED
            outer_d, inner_d = float(np.linalg.norm(outer.d_hat)), float(np.linalg.norm(inner.d_hat))
            if math.isfinite(outer_d):
                flags |= MSG.HELIFORM_FORMATION_FLAGS_OUTER_OBSERVER_OK
            if math.isfinite(inner_d):
                flags |= MSG.HELIFORM_FORMATION_FLAGS_INNER_OBSERVER_OK
        consensus = math.nan
        if v.modes.mode == Mode.FORMATION and isinstance(outer, FormationLaw):
            consensus = float(np.linalg.norm(outer.errors[0:3]))
        return flags, outer_d, inner_d, consensus
