"""Flight modes of a follower, as a pure state machine with smooth references.

============  ==============================================================  ===========
mode          what flies                                                      armed
============  ==============================================================  ===========
STANDBY       nothing: zero inputs                                            no
ARMED         rotor at idle on the ground (zero collective)                   yes
TAKEOFF       climb from the ground to the takeoff altitude (smooth ramp)     yes
HOLD          hold a position (where the vehicle was, or a setpoint)          yes
FORMATION     the distributed formation law on the fleet's graph              yes
LAND          descend at the landing rate; disarm once on the ground          yes
RTL           climb to the return altitude, fly home, descend, land, disarm   yes
MISSION       its own mission, a path of legs (fcs.vehicle_mission)           yes
============  ==============================================================  ===========

Transitions are requests that are accepted or refused with a reason (what a COMMAND_ACK and
a STATUSTEXT carry). Solo modes (TAKEOFF, HOLD, LAND, RTL, MISSION) fly the same controller with the
vehicle's own reference as its "leader" and no neighbours.

RTL (PX4's return mode) is three smooth moves, one after the other: straight up to the return
altitude (:func:`return_altitude`: never lower than the vehicle already is), level to above home,
then down at the landing rate; on the ground it disarms as LAND does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from heliform.protocol import Mode

__all__ = ["Mode", "ModeMachine", "RefusedError", "ReturnPlan", "SmoothMove", "return_altitude"]


class RefusedError(Exception):
    """A transition that is not allowed now; ``str()`` is the reason."""


@dataclass
class SmoothMove:
    """A rest-to-rest move from ``start`` to ``end`` (NED, m) at a peak speed, quintic in time.

    ``sample(t)`` returns (p, v, a) of the reference at time t (s).
    """

    start: np.ndarray
    end: np.ndarray
    t0: float
    speed: float
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, dtype=float)
        self.end = np.asarray(self.end, dtype=float)
        distance = float(np.linalg.norm(self.end - self.start))
        # the quintic's peak speed is 1.875 distance / duration
        self.duration = max(1.875 * distance / max(self.speed, 1e-6), 1e-3)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
        ds = 30 * tau**2 * (1 - tau) ** 2 / self.duration
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / self.duration**2
        diff = self.end - self.start
        return self.start + s * diff, ds * diff, dds * diff

    def done(self, t: float) -> bool:
        return t >= self.t0 + self.duration


GROUND_ALT_M = 0.05
"""Below this altitude a slow vehicle counts as landed."""
#: Where a landing reference ends: 0.5 m below the ground (NED z > 0), so the descent presses on until contact.
LAND_TARGET_Z_M = 0.5


def return_altitude(altitude_m: float, return_alt_m: float, alt_max_m: float) -> float:
    """The altitude RTL returns at, m above the ground: the higher of where the vehicle is and
    ``RTL_RETURN_ALT``, never above the ceiling ``GF_ALT_MAX``."""
    return min(max(altitude_m, return_alt_m), alt_max_m)


@dataclass(frozen=True)
class ReturnPlan:
    """An RTL's home and speeds.

    Attributes
    ----------
    home_ned : (3,) float
        Home, m, NED (only north and east are used: the descent ends on the ground).
    altitude_m : float
        Return altitude, m above the ground (:func:`return_altitude`).
    climb_mps, speed_mps, land_mps : float
        Peak speeds of the climb, the level return and the descent, m/s.
    """

    home_ned: np.ndarray
    altitude_m: float
    climb_mps: float
    speed_mps: float
    land_mps: float


class ModeMachine:
    """Mode logic of one follower: transitions, references, auto-disarm after landing.

    Parameters
    ----------
    formation_ready : callable returning (bool, str)
        Whether FORMATION may be entered now, and why not.
    """

    def __init__(self, formation_ready=lambda: (True, "")) -> None:
        self.mode = Mode.STANDBY
        self.formation_ready = formation_ready
        self.move: SmoothMove | None = None
        self.path = None  # MISSION: the mission's path (sample(t) -> (9,) p, v, a)
        self.hold_point = np.zeros(3)
        self._landed_since: float | None = None
        self.rtl_plan: ReturnPlan | None = None
        #: RTL's phase: "climb", "return" or "descend" (None outside RTL)
        self.rtl_phase: str | None = None

    @property
    def armed(self) -> bool:
        return self.mode != Mode.STANDBY

    @property
    def solo(self) -> bool:
        """True in the modes that fly the vehicle's own reference."""
        return self.mode in (Mode.TAKEOFF, Mode.HOLD, Mode.LAND, Mode.RTL, Mode.MISSION)

    # -- requests ---------------------------------------------------------------------------
    def arm(self, plant_link_up: bool) -> None:
        if self.armed:
            return  # a repeated command is harmless
        if not plant_link_up:
            raise RefusedError("arming refused: plant link down")
        self.mode = Mode.ARMED

    def disarm(self, altitude_m: float, force: bool = False) -> None:
        if not self.armed:
            return
        if altitude_m > GROUND_ALT_M * 4 and not force:
            raise RefusedError(f"disarm refused: airborne at {altitude_m:.2f} m (land first)")
        self.mode = Mode.STANDBY
        self.move = None

    def takeoff(self, t: float, p_ned: np.ndarray, altitude_m: float, speed: float) -> None:
        if not math.isfinite(altitude_m) or altitude_m <= 0.0:
            raise RefusedError(f"takeoff refused: altitude {altitude_m} must be a positive number of metres")
        if altitude_m > 500.0:
            raise RefusedError(f"takeoff refused: altitude {altitude_m:g} m above the 500 m limit")
        if not self.armed:
            raise RefusedError("takeoff refused: not armed")
        if self.mode == Mode.TAKEOFF and self.move is not None and self.move.end[2] == -altitude_m:
            return
        target = np.array([p_ned[0], p_ned[1], -altitude_m])
        self.move = SmoothMove(np.asarray(p_ned, dtype=float).copy(), target, t, speed)
        self.mode = Mode.TAKEOFF

    def hold(self, t: float, p_ned: np.ndarray, target: np.ndarray | None = None, speed: float = 1.0) -> None:
        if self.mode in (Mode.STANDBY, Mode.ARMED):
            raise RefusedError("hold refused: not flying (take off first)")
        start = np.asarray(p_ned, dtype=float).copy()
        end = start if target is None else np.asarray(target, dtype=float)
        if not np.all(np.isfinite(end)):
            raise RefusedError("hold refused: setpoint must be finite")
        self.move = SmoothMove(start, end, t, speed)
        self.mode = Mode.HOLD

    def formation(self) -> None:
        if self.mode in (Mode.STANDBY, Mode.ARMED):
            raise RefusedError("formation refused: not flying (take off first)")
        ok, why = self.formation_ready()
        if not ok:
            raise RefusedError(f"formation refused: {why}")
        self.mode = Mode.FORMATION
        self.move = None

    def land(self, t: float, p_ned: np.ndarray, speed: float) -> None:
        if self.mode in (Mode.STANDBY, Mode.ARMED):
            if self.mode == Mode.ARMED:
                self.mode = Mode.STANDBY  # landing on the ground: just disarm
            return
        if self.mode == Mode.LAND:
            return
        start = np.asarray(p_ned, dtype=float).copy()
        self.move = SmoothMove(start, np.array([start[0], start[1], LAND_TARGET_Z_M]), t, speed)
        self.mode = Mode.LAND
        self._landed_since = None

    def rtl(self, t: float, p_ned: np.ndarray, plan: ReturnPlan) -> None:
        """Return to launch: climb (or, above the ceiling, descend) straight to ``plan.altitude_m``
        (:func:`return_altitude`), fly level to above home, descend and land there."""
        if self.mode in (Mode.STANDBY, Mode.ARMED):
            raise RefusedError("return refused: not flying (on the ground)")
        home = np.asarray(plan.home_ned, dtype=float)
        if not np.all(np.isfinite(home)):
            raise RefusedError("return refused: no home position")
        if not math.isfinite(plan.altitude_m) or plan.altitude_m <= 0.0:
            raise RefusedError(f"return refused: return altitude {plan.altitude_m} m must be positive")
        if self.mode == Mode.RTL:
            return  # a repeated request changes nothing
        start = np.asarray(p_ned, dtype=float).copy()
        top = np.array([start[0], start[1], -plan.altitude_m])
        self.move = SmoothMove(start, top, t, plan.climb_mps)
        self.rtl_plan, self.rtl_phase = plan, "climb"
        self.mode = Mode.RTL
        self._landed_since = None
    def mission(self, path) -> None:
        """Fly ``path`` (``sample(t) -> (9,)`` p, v, a NED, from rest where the vehicle is) in MISSION; its
        owner (:class:`fcs.vehicle_mission.VehicleMission`) ends it (hold or land)."""
        if self.mode in (Mode.STANDBY, Mode.ARMED):
            raise RefusedError("mission refused: not flying (take off first)")
        if self.mode in (Mode.FORMATION, Mode.LAND):
            raise RefusedError(f"mission refused: in {self.mode.name}")
        self.path, self.move = path, None
        self.mode = Mode.MISSION

    def force_formation(self) -> None:
        """Start airborne in formation (scenario runs, whose initial state is in the air)."""
        self.mode = Mode.FORMATION

    # -- per sample -------------------------------------------------------------------------
    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, v, a) of the solo reference at t."""
        if self.mode == Mode.MISSION:
            s = self.path.sample(t)
            return s[0:3], s[3:6], s[6:9]
        assert self.move is not None
        return self.move.sample(t)

    def update(self, t: float, p_ned: np.ndarray, v_ned: np.ndarray) -> str | None:
        """Automatic transitions: TAKEOFF -> HOLD when done; LAND -> STANDBY once on the ground.

        Returns a message for the ground station when a transition happened.
        """
        if self.mode == Mode.TAKEOFF and self.move is not None and self.move.done(t):
            self.move = SmoothMove(self.move.end, self.move.end, t, 1.0)
            self.mode = Mode.HOLD
            return f"takeoff complete at {-p_ned[2]:.2f} m: holding"
        if self.mode == Mode.RTL and self.rtl_phase != "descend":
            return self._rtl_next(t)
        if self.mode in (Mode.LAND, Mode.RTL):
            on_ground = -p_ned[2] < GROUND_ALT_M and float(np.linalg.norm(v_ned)) < 0.2
            if on_ground:
                self._landed_since = t if self._landed_since is None else self._landed_since
                if t - self._landed_since >= 1.0:
                    home = " at home" if self.mode == Mode.RTL else ""
                    self.mode = Mode.STANDBY
                    self.move = None
                    self.rtl_plan = self.rtl_phase = None
                    return f"landed{home}: disarmed"
            else:
                self._landed_since = None
        return None

    def _rtl_next(self, t: float) -> str | None:
        """RTL: the next move once the current one is done (climb -> return -> descend)."""
        assert self.move is not None and self.rtl_plan is not None
        if not self.move.done(t):
            return None
        plan, here = self.rtl_plan, self.move.end
        if self.rtl_phase == "climb":
            above_home = np.array([plan.home_ned[0], plan.home_ned[1], here[2]])
            self.move = SmoothMove(here, above_home, t, plan.speed_mps)
            self.rtl_phase = "return"
            distance = float(np.linalg.norm(above_home - here))
            return f"return: at {-here[2]:.1f} m, {distance:.1f} m to home"
        self.move = SmoothMove(here, np.array([here[0], here[1], LAND_TARGET_Z_M]), t, plan.land_mps)
        self.rtl_phase = "descend"
        self._landed_since = None
        return "return: above home, landing"
