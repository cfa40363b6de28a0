"""Scenarios as data: who flies, on which graph, where, against what (theory 9).

A scenario file (shipped ones in ``heliform/scenarios/``) holds:

``[scenario]``     name, description, duration_s, seed, airframe, plant_rate_hz
``[graph]``        adjacency (n x n, a_ij = 1 iff i receives from j) and leader (n)
``[formation]``    slots_ned_m (n x 3) and optional ``[[formation.reshape]]`` entries
``[leader]``       the virtual leader's trajectory (``fcs.control.trajectory``)
``[initial]``      how the followers start (``paper``: theory 9.2; ``slots``; ``explicit``)
``[uncertainty]``  relative errors of the true plant against the nominal airframe
``[[disturbance]]`` the disturbances of the true plant (``sitl.disturbances``)
``[controller]``   overrides of the reference controller parameters (``heliform.controller_config``)
``[sensors]``      ``profile``: what the followers fly on (``heliform/data/sensors.toml``; default
                   ``truth``, the true states)

This module validates the file's own fields; the plant and the controller validate the
tables they own (``disturbance``, ``leader``, ``controller``) and name the same file and line.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from heliform.airframe import Airframe, load_airframe
from heliform.config import ConfigError, Table, shipped_names
from heliform.sensor_profiles import available_sensor_profiles

__all__ = ["Scenario", "available_scenarios", "load_scenario", "parse_scenario"]


@dataclass(frozen=True)
class ReshapeSpec:
    """A formation change: new slots from ``start_s`` over ``duration_s``."""

    start_s: float
    duration_s: float
    slots_ned_m: np.ndarray


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    adjacency : (n, n) float
        a_ij, i receives from j.
    leader_links : (n,) float
        a_i0.
    slots_ned_m : (n, 3) float
        Formation offsets from the leader, m, NED.
    initial_offsets_ned_m : (n, 3) float
        Initial position of each follower minus (leader start + slot), m.
    nominal : Airframe
        The controller's model.
    true_airframe : Airframe
        The plant that flies (nominal plus the uncertainty).
    sensor_profile : str
        Name of the sensor profile the followers fly on (``truth``: the true states).
    root : Table
        The whole file, for the tables other packages validate.
    """

    name: str
    description: str
    duration_s: float
    seed: int
    plant_rate_hz: float
    adjacency: np.ndarray
    leader_links: np.ndarray
    slots_ned_m: np.ndarray
    reshapes: tuple[ReshapeSpec, ...]
    initial_offsets_ned_m: np.ndarray
    nominal: Airframe
    true_airframe: Airframe
    root: Table
    sensor_profile: str = "truth"

    @property
    def n(self) -> int:
        """Number of followers."""
        return int(self.leader_links.shape[0])

    def table(self, key: str) -> Table:
        """A sub-table of the file (empty when absent)."""
        return self.root.table(key, required=False)



def _initial_offsets(t: Table, n: int) -> np.ndarray:
    kind = t.string("type", default="paper", choices=("paper", "slots", "explicit"))
    if kind == "paper":
        # theory 9.2: p_i(0) = p_0(0) + delta_i +- (1 + 0.5 i) [1, -1, 0.5], sign alternating, i = 0..n-1
        t.reject_unknown({"type", "direction", "base_m", "step_m"})
        direction = np.array(t.vector("direction", 3, default=[1.0, -1.0, 0.5]))
        base = t.number("base_m", 1.0)
        step = t.number("step_m", 0.5)
        return np.array([(1 if i % 2 == 0 else -1) * (base + step * i) * direction for i in range(n)])
    if kind == "slots":
        t.reject_unknown({"type"})
        return np.zeros((n, 3))
    t.reject_unknown({"type", "offsets_ned_m"})
    offsets = np.array(t.matrix("offsets_ned_m"))
    if offsets.shape != (n, 3):
        raise t.error("offsets_ned_m", f"has shape {offsets.shape}, expected ({n}, 3)")
    return offsets


def _reshapes(f: Table, n: int) -> tuple[ReshapeSpec, ...]:
    """The ``[[formation.reshape]]`` entries of ``[formation]`` ``f`` for ``n`` followers, in time order
    (each must start after the previous one ends)."""
    reshapes = []
    last_end = -np.inf
    for r in f.tables("reshape"):
        r.reject_unknown({"start_s", "duration_s", "slots_ned_m"})
        start = r.number("start_s", ge=0.0)
        span = r.number("duration_s", gt=0.0)
        target = np.array(r.matrix("slots_ned_m"))
        if target.shape != (n, 3):
            raise r.error("slots_ned_m", f"has shape {target.shape}, expected ({n}, 3)")
        if start < last_end:
            raise r.error("start_s", f"= {start}: overlaps the previous reshape (ends at {last_end})")
        last_end = start + span
        reshapes.append(ReshapeSpec(start, span, target))
    return tuple(reshapes)


def parse_scenario(root: Table) -> Scenario:
    """Validate a scenario file's own fields.

    Raises
    ------
    ConfigError
        Naming the file, the field and its line.
    """
    root.reject_unknown({
        "scenario", "graph", "formation", "leader", "initial", "uncertainty", "disturbance", "controller", "sensors",
    })
    head = root.table("scenario")
    head.reject_unknown({"name", "description", "duration_s", "seed", "airframe", "plant_rate_hz"})
    name = head.string("name")
    description = head.string("description", default="")
    duration = head.number("duration_s", gt=0.0)
    seed = head.integer("seed", default=0, ge=0)
    airframe_name = head.string("airframe", default="xcell60")
    try:
        nominal = load_airframe(airframe_name)
    except ConfigError as exc:
        raise head.error("airframe", str(exc)) from None
    plant_rate = head.number("plant_rate_hz", 1000.0, gt=0.0)
    if abs(1e6 / plant_rate - round(1e6 / plant_rate)) > 1e-6:
        raise head.error("plant_rate_hz", f"= {plant_rate}: the period must be a whole number of microseconds")

    g = root.table("graph")
    g.reject_unknown({"adjacency", "leader"})
    leader_links = np.array(g.vector("leader"))
    n = leader_links.shape[0]
    if n == 0:
        raise g.error("leader", "a scenario needs at least one follower")
    adjacency = np.array(g.matrix("adjacency"))
    if adjacency.shape != (n, n):
        raise g.error("adjacency", f"has shape {adjacency.shape}, expected ({n}, {n}) to match leader")
    if np.any(adjacency < 0) or np.any(leader_links < 0):
        raise g.error("adjacency", "weights must be >= 0")

    f = root.table("formation")
    f.reject_unknown({"slots_ned_m", "reshape"})
    slots = np.array(f.matrix("slots_ned_m"))
    if slots.shape != (n, 3):
        raise f.error("slots_ned_m", f"has shape {slots.shape}, expected ({n}, 3)")
    reshapes = _reshapes(f, n)

    u = root.table("uncertainty", required=False)
    u.reject_unknown({"mass", "inertia", "h_M", "k_beta", "CQ_M", "drag_kg_per_m"})
    true_airframe = nominal.perturbed(
        mass=u.number("mass", 0.0, gt=-1.0),
        inertia=u.number("inertia", 0.0, gt=-1.0),
        h_M=u.number("h_M", 0.0, gt=-1.0),
        k_beta=u.number("k_beta", 0.0, ge=-1.0),
        CQ_M=u.number("CQ_M", 0.0, gt=-1.0),
        drag_kg_per_m=u.number("drag_kg_per_m", 0.0, ge=0.0),
    )
    return Scenario(
        name=name,
        description=description,
        duration_s=duration,
        seed=seed,
        plant_rate_hz=plant_rate,
        adjacency=adjacency,
        leader_links=leader_links,
        slots_ned_m=slots,
        reshapes=reshapes,
        initial_offsets_ned_m=_initial_offsets(root.table("initial", required=False), n),
        nominal=nominal,
        true_airframe=true_airframe,
        root=root,
        sensor_profile=_sensor_profile(root.table("sensors", required=False)),
    )


def _sensor_profile(t: Table) -> str:
    """The ``[sensors]`` table: ``profile``, one of the shipped sensor profiles (default ``truth``)."""
    t.reject_unknown({"profile"})
    return t.string("profile", default="truth", choices=tuple(available_sensor_profiles()))


def available_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return shipped_names("scenarios")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``"paper"``) or a scenario file by path."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.is_file():  # a folder of that name is not the file
        return parse_scenario(Table.from_file(candidate))
    resource = resources.files("heliform") / "scenarios" / f"{name_or_path}.toml"
    if not resource.is_file():
        shipped = ", ".join(available_scenarios())
        raise ConfigError(str(name_or_path), None, "", f"unknown scenario (shipped: {shipped})")
    text = resource.read_text(encoding="utf-8")
    return parse_scenario(Table.from_text(text, source=f"scenarios/{name_or_path}.toml"))
