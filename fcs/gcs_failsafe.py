"""The ground-station link-loss failsafe of one vehicle (pure: times in, a decision out).

Like PX4's data-link-loss failsafe (``COM_DL_LOSS_T``, ``NAV_DLL_ACT``) and ArduPilot's
``FS_GCS_ENABLE``: a vehicle that has heard a ground station's HEARTBEAT (type
``MAV_TYPE_GCS``) and then hears none for ``GCS_FS_TMO`` wall seconds while flying takes the
action ``GCS_FS_ACT``: 0 continue (the default: scenario runs and scripts without a ground
station are not affected), 1 hold position, 2 land. The action is taken once per loss; when a
ground station is heard again the vehicle says so and stays in the mode the failsafe chose,
until the pilot commands another (as PX4 does). Wall seconds, not link time: the link to a
person is lost in real time, whatever the simulation's pacing.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["FailsafeAction", "GcsFailsafe"]


class FailsafeAction(IntEnum):
    """``GCS_FS_ACT``."""

    CONTINUE = 0
    HOLD = 1
    LAND = 2


class GcsFailsafe:
    """Tracks one vehicle's ground-station link; :meth:`check` says when the link is lost or back."""

    def __init__(self) -> None:
        self.lost = False
        self.losses = 0

    def check(self, now_s: float, last_heartbeat_s: float, timeout_s: float, flying: bool) -> str | None:
        """``"lost"`` when the link has just been lost (heard before, silent for ``timeout_s``,
        ``flying``); ``"regained"`` when a heartbeat came after a loss; otherwise None.

        Parameters
        ----------
        now_s, last_heartbeat_s : float
            Wall clock now and at the last GCS heartbeat, s (``last_heartbeat_s`` 0: never heard).
        timeout_s : float
            Silence that counts as a loss, s.
        flying : bool
            The vehicle is armed and in the air under its own control (TAKEOFF, HOLD, FORMATION).
        """
        if last_heartbeat_s <= 0.0:
            return None
        silent = now_s - last_heartbeat_s > timeout_s
        if self.lost and not silent:
            self.lost = False
            return "regained"
        if silent and not self.lost and flying:
            self.lost = True
            self.losses += 1
            return "lost"
        return None
