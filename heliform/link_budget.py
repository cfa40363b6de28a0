"""How many bytes per second a vehicle's HIL link needs, and whether a serial line carries them.

A follower's link carries, per direction (MAVLink 2 frames, sizes as encoded here):

- world -> controller: ``ODOMETRY`` at every exchange (each instant a loop of the follower
  runs: ``heliform.schedule``; 600 per second at the reference 500/200/500 Hz rates), plus
  ``HIL_SENSOR``, ``HIL_GPS`` and ``HIL_STATE_QUATERNION`` at ``[world] hil_*_hz``;
- controller -> world: one ``HIL_ACTUATOR_CONTROLS`` per exchange and a 1 Hz ``HEARTBEAT``.

A UART moves ``baud / 10`` bytes per second each way (8N1). :func:`check_budget` refuses a
configuration that would fill more than ``max_load`` (default 0.9) of either direction, with
the numbers, so a link that cannot keep up is found at start-up instead of as lost frames in
flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from heliform.fleet import Fleet
from heliform.hil import encode_actuator_controls, encode_odometry
from heliform.link.endpoints import SerialEndpoint
from heliform.schedule import LoopSchedule
from heliform.sensor_profiles import load_sensor_profile

__all__ = ["LinkBudget", "LinkBudgetError", "check_budget", "fleet_link_budget", "hil_link_budget"]

#: The default share of a line's capacity the HIL traffic may use.
MAX_LOAD = 0.9
#: MAVLink 2 header (10 bytes) and CRC (2), unsigned.
_FRAME_OVERHEAD = 12


class LinkBudgetError(ValueError):
    """The configured HIL traffic does not fit the serial line; ``str()`` has the numbers."""


@dataclass
class LinkBudget:
    """Bytes per second of one follower's HIL link, by direction and message.

    Attributes
    ----------
    exchanges_hz : float
        States per second (the instants a loop of the follower runs).
    down : dict of str -> (rate_hz, frame_bytes)
        World -> controller messages.
    up : dict of str -> (rate_hz, frame_bytes)
        Controller -> world messages.
    """

    exchanges_hz: float
    down: dict[str, tuple[float, int]] = field(default_factory=dict)
    up: dict[str, tuple[float, int]] = field(default_factory=dict)

    @property
    def down_bytes_per_s(self) -> float:
        return sum(rate * size for rate, size in self.down.values())

    @property
    def up_bytes_per_s(self) -> float:
        return sum(rate * size for rate, size in self.up.values())

    def describe(self) -> str:
        """One line per direction: total and each message's rate x frame size."""
        def side(items: dict[str, tuple[float, int]]) -> str:
            return " + ".join(f"{name} {rate:g}/s x {size} B" for name, (rate, size) in items.items())

        return (f"world->controller {self.down_bytes_per_s:,.0f} B/s ({side(self.down)}); "
                f"controller->world {self.up_bytes_per_s:,.0f} B/s ({side(self.up)})")


def _frame_sizes() -> dict[str, int]:
    """Frame sizes in bytes: the contract's two messages as :mod:`heliform.hil` encodes them (a
    hovering state), the world's sensor messages at their full length (MAVLink 2 may cut a few
    trailing zero bytes, so this is an upper bound)."""
    mav = mavlink.MAVLink(None, 250, 1)
    x = [1.0, -2.0, -10.0, 0.1, -0.1, 0.05, 0.04, -0.02, 1.2, 0.01, 0.02, -0.03]
    full = {cls.msgname: cls.unpacker.size + _FRAME_OVERHEAD for cls in
            (mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_hil_gps_message,
             mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_heartbeat_message)}
    return {
        "ODOMETRY": len(encode_odometry(mav, 10**9, x)),
        "HIL_ACTUATOR_CONTROLS": len(encode_actuator_controls(mav, 10**9, (0.45, 0.1, 0.02, -0.01), 128)),
        **full,
    }


def exchanges_per_second(schedule: LoopSchedule) -> float:
    """Instants per second at which some loop of a follower runs (its ODOMETRY rate)."""
    periods = (schedule.inner_us, schedule.outer_us, schedule.filter_us)
    span = math.lcm(*periods)
    due = sum(1 for t in range(0, span, math.gcd(*periods)) if schedule.follower_due(t))
    return due * 1e6 / span


def hil_link_budget(schedule: LoopSchedule, sensor_hz: float, gps_hz: float, state_hz: float) -> LinkBudget:
    """The traffic of one follower's HIL link at these rates.

    Parameters
    ----------
    schedule : LoopSchedule
        The followers' loop periods (they set the exchange rate).
    sensor_hz, gps_hz, state_hz : float
        ``[world] hil_sensor_hz``, ``hil_gps_hz``, ``hil_state_hz``.
    """
    sizes = _frame_sizes()
    rate = exchanges_per_second(schedule)
    budget = LinkBudget(rate)
    budget.down["ODOMETRY"] = (rate, sizes["ODOMETRY"])
    for name, hz in (("HIL_SENSOR", sensor_hz), ("HIL_GPS", gps_hz), ("HIL_STATE_QUATERNION", state_hz)):
        budget.down[name] = (min(hz, rate), sizes[name])  # sent with a state, at most once per exchange
    budget.up["HIL_ACTUATOR_CONTROLS"] = (rate, sizes["HIL_ACTUATOR_CONTROLS"])
    budget.up["HEARTBEAT"] = (1.0, sizes["HEARTBEAT"])
    return budget


def fleet_link_budget(fleet: Fleet) -> LinkBudget:
    """The traffic of one follower's HIL link at the fleet's rates (its scenario's loops, ``[world] hil_*_hz``).

    On sensors (a ``[sensors] profile`` other than ``truth``) the world sends ``HIL_SENSOR`` at the
    inner rate and ``HIL_GPS`` at the profile's GNSS rate instead (``sitl.world_hil``)."""
    schedule = LoopSchedule.from_scenario(fleet.scenario)
    profile = load_sensor_profile(fleet.scenario.sensor_profile)
    sensor_hz, gps_hz = ((fleet.hil_sensor_hz, fleet.hil_gps_hz) if profile.exact else
                         (1e6 / schedule.inner_us, profile.gnss.rate_hz))
    return hil_link_budget(schedule, sensor_hz, gps_hz, fleet.hil_state_hz)


def check_budget(budget: LinkBudget, endpoint: SerialEndpoint, max_load: float = MAX_LOAD) -> float:
    """Return the busier direction's load (0..1); raise LinkBudgetError above ``max_load``."""
    capacity = endpoint.bytes_per_s
    load = max(budget.down_bytes_per_s, budget.up_bytes_per_s) / capacity
    if load > max_load:
        need = max(budget.down_bytes_per_s, budget.up_bytes_per_s) * 10 / max_load
        raise LinkBudgetError(
            f"{endpoint}: the HIL traffic does not fit: {budget.describe()}; the line carries "
            f"{capacity:,.0f} B/s each way ({endpoint.baud} baud, 8N1), so it would be {100 * load:.0f} % full "
            f"(at most {100 * max_load:.0f} %). Use at least {math.ceil(need):,} baud, or lower the rates "
            f"([world] hil_*_hz, [controller.rates])."
        )
    return load
