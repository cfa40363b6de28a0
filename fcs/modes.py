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
MISSION       the vehicle's own mission, a path of legs (fcs.vehicle_mission)  yes
============  ==============================================================  ===========

Transitions are requests that are accepted or refused with a reason (what a COMMAND_ACK and
a STATUSTEXT carry). Solo modes (TAKEOFF, HOLD, LAND, MISSION) fly the same controller with the
vehicle's own reference as its "leader" and no neighbours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from heliform.protocol import Mode

__all__ = ["Mode", "ModeMachine", "RefusedError", "SmoothMove"]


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

    @property
    def armed(self) -> bool:
        return self.mode != Mode.STANDBY

    @property
    def solo(self) -> bool:
        """True in the modes that fly the vehicle's own reference."""
        return self.mode in (Mode.TAKEOFF, Mode.HOLD, Mode.LAND, Mode.MISSION)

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
        self.move = SmoothMove(start, np.array([start[0], start[1], 0.5]), t, speed)
        self.mode = Mode.LAND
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
        if self.mode == Mode.LAND:
            on_ground = -p_ned[2] < GROUND_ALT_M and float(np.linalg.norm(v_ned)) < 0.2
            if on_ground:
                self._landed_since = t if self._landed_since is None else self._landed_since
                if t - self._landed_since >= 1.0:
                    self.mode = Mode.STANDBY
                    self.move = None
                    return "landed: disarmed"
            else:
                self._landed_since = None
        return None
