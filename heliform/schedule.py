"""When the fleet's controllers need a state: the loop schedule shared by world and controllers.

The loop rates are fleet-wide data: ``[rates]`` of ``heliform/data/controller.toml`` with a
scenario's ``[controller.rates]`` on top. The world exchanges a state with a follower only at
the plant samples where one of its loops is due, and with the virtual leader only at the
outer ticks, where the followers read the leader's state. On the samples in between every
input is held, as in the in-process runner, so the two give the same flight. Rates are
fleet-wide (not per-vehicle parameters) because the exchange and the neighbours' ticks must
agree across the fleet.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources

from heliform.scenario import Scenario

__all__ = ["LoopSchedule"]


@dataclass(frozen=True)
class LoopSchedule:
    """Periods of the controllers' loops, whole microseconds."""

    inner_us: int
    outer_us: int
    filter_us: int

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> LoopSchedule:
        """The reference rates with the scenario's ``[controller.rates]`` overrides."""
        text = (resources.files("heliform") / "data" / "controller.toml").read_text(encoding="utf-8")
        rates = dict(tomllib.loads(text)["rates"])
        override = scenario.table("controller").data.get("rates", {})
        if isinstance(override, dict):
            rates.update(override)
        periods = []
        for key in ("inner_hz", "outer_hz", "filter_hz"):
            hz = float(rates[key])
            if not (math.isfinite(hz) and hz > 0):
                raise ValueError(f"controller.rates.{key} = {hz}: must be > 0")
            periods.append(round(1e6 / hz))
        return cls(*periods)

    def follower_due(self, t_us: int) -> bool:
        """True when some loop of a follower runs at ``t_us``."""
        return t_us % self.inner_us == 0 or t_us % self.outer_us == 0 or t_us % self.filter_us == 0

    def leader_due(self, t_us: int) -> bool:
        """True at the outer ticks, where the followers wait for the leader's state."""
        return t_us % self.outer_us == 0
