"""Campaign files: many in-process runs as data, and their deterministic expansion into runs.

A campaign (shipped examples in ``heliform/campaigns/``) is scenarios x controllers x gain-grid
points x seeds x uncertainty draws::

    [campaign]
    name = "paper-seeds"
    description = "..."
    scenarios = ["paper"]              # shipped names or scenario files (relative to this file)
    controllers = ["fmnndo", "pid"]    # of fmnndo, no-observer, no-nn, pid
    seeds = {first = 1, count = 100}   # or a list: seeds = [1, 2, 5]; the disturbance seed of the run
    draws_per_seed = 1                 # uncertainty draws per seed (default 1)
    sample_seed = 0                    # seeds the draws, with the run's seed and draw index
    duration_s = 30.0                  # simulated s (default: each scenario's)
    bootstrap = 2000                   # resamples of the summary's confidence intervals
    confidence = 0.95

    [sample.uncertainty]               # uniform in [low, high]; replaces the scenario's value
    mass = [0.0, 0.2]                  # fields: mass, inertia, h_M, k_beta, CQ_M, drag_kg_per_m
    [sample.initial]                   # the "paper" initial offsets: base_m, step_m
    base_m = [0.5, 1.5]
    [sample.disturbance.paper_gust]    # every [[disturbance]] of that type (gust phase: first_index)
    first_index = [1, 8]               # integer fields draw integers in low..high

    [gains]                            # a grid of ControllerConfig fields (dataclasses.replace):
    "outer_nftsm.k2" = [0.8, 1.0]      # every combination of the listed candidates
    filter_L = [[100.0, 100.0, 100.0], [150.0, 150.0, 150.0]]

    [success]                          # what a successful run is (default: inputs_within_limits = true)
    inputs_within_limits = true        # a boolean metric that must be true
    formation_error_final_m = 0.5      # a numeric metric that must be <= the bound (null fails)

Samples rewrite the scenario's own table values before it is parsed, so the scenario's
validation still applies. The draws of a (seed, draw) pair do not depend on the scenario, the
controller or the gains: every controller meets the same plants (common random numbers).

A run is a :class:`RunSpec`; its id is a hash of its fields, so the same campaign gives the
same ids on any machine, and a row alone reproduces its run (:func:`scenario_for`).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import itertools
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from heliform.config import ConfigError, Table, shipped_names
from heliform.scenario import Scenario, load_scenario, parse_scenario

__all__ = ["Campaign", "RunSpec", "apply_gains", "available_campaigns", "draw_sample", "load_campaign",
           "parse_campaign", "scenario_for"]

VARIANTS = ("fmnndo", "no-observer", "no-nn", "pid")
UNCERTAINTY_FIELDS = ("mass", "inertia", "h_M", "k_beta", "CQ_M", "drag_kg_per_m")
INITIAL_FIELDS = ("base_m", "step_m")
# Numeric fields of each disturbance type that may be sampled (integer ones drawn as integers).
DISTURBANCE_FIELDS = {
    "paper_gust": {"scale": float, "first_index": int},
    "paper_torque": {"scale": float, "first_index": int},
    "one_cosine": {"start_s": float, "duration_s": float},
    "filtered_noise": {"time_scale_s": float},
    "dryden": {"altitude_m": float, "wind20_mps": float, "airspeed_mps": float, "heading_rad": float},
}


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: everything needed to fly it alone.

    Attributes
    ----------
    scenario : str
        The scenario as the campaign names it (shipped name or file).
    scenario_file : str or None
        Absolute path of a scenario file; None for a shipped scenario.
    controller : str
        Controller variant.
    seed : int
        Disturbance seed (``run_inprocess(seed=...)``) and a seed of the draw.
    draw : int
        Index of the uncertainty draw for this seed.
    sample : dict
        Drawn values, ``{"uncertainty.mass": 0.13, "disturbance.paper_gust.first_index": 3}``.
    gains : dict
        ControllerConfig overrides, ``{"outer_nftsm.k2": 0.8}`` (lists for tuple fields).
    duration_s : float or None
        Simulated s (None: the scenario's).
    """

    scenario: str
    scenario_file: str | None
    controller: str
    seed: int
    draw: int
    sample: dict
    gains: dict
    duration_s: float | None

    def identity(self) -> dict:
        """The fields the run id hashes (not the file's location on this machine)."""
        return {"scenario": self.scenario, "controller": self.controller, "seed": self.seed, "draw": self.draw,
                "sample": self.sample, "gains": self.gains, "duration_s": self.duration_s}

    @property
    def run_id(self) -> str:
        """16 hex digits of the SHA-256 of the canonical JSON of :meth:`identity`."""
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    @property
    def gains_label(self) -> str:
        """``"outer_nftsm.k2=0.8, filter_L=[100.0, ...]"``; "" without a gain grid."""
        return ", ".join(f"{k}={v}" for k, v in sorted(self.gains.items()))

    def to_row(self) -> dict:
        """Plain data (JSON) of the spec, with its run id."""
        return {"run_id": self.run_id, **dataclasses.asdict(self)}

    @classmethod
    def from_row(cls, row: dict) -> RunSpec:
        """The spec of a row written by :meth:`to_row` (extra keys ignored)."""
        return cls(**{f.name: row[f.name] for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file and its runs (in expansion order)."""

    name: str
    description: str
    source: str
    runs: tuple[RunSpec, ...]
    success: dict
    bootstrap: int
    confidence: float


# -- samples -----------------------------------------------------------------------------------
def _range(t: Table, key: str, integer: bool) -> tuple[float, float] | tuple[int, int]:
    value = t.data[key]
    kinds = int if integer else int | float
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, kinds) and not isinstance(v, bool) for v in value)):
        what = "integers" if integer else "numbers"
        raise t.error(key, f"= {value!r}: must be [low, high], two {what}")
    low, high = value
    if low > high:
        raise t.error(key, f"= {value!r}: low must be <= high")
    return (int(low), int(high)) if integer else (float(low), float(high))


def _sample_ranges(root: Table) -> dict[str, tuple[Any, Any, bool]]:
    """``{"uncertainty.mass": (low, high, integer), ...}`` from ``[sample]``."""
    s = root.table("sample", required=False)
    s.reject_unknown({"uncertainty", "initial", "disturbance"})
    ranges: dict[str, tuple[Any, Any, bool]] = {}
    for name, allowed in (("uncertainty", UNCERTAINTY_FIELDS), ("initial", INITIAL_FIELDS)):
        t = s.table(name, required=False)
        t.reject_unknown(set(allowed))
        for key in t.data:
            ranges[f"{name}.{key}"] = (*_range(t, key, False), False)
    d = s.table("disturbance", required=False)
    d.reject_unknown(set(DISTURBANCE_FIELDS))
    for kind in d.data:
        t = d.table(kind)
        t.reject_unknown(set(DISTURBANCE_FIELDS[kind]))
        for key in t.data:
            integer = DISTURBANCE_FIELDS[kind][key] is int
            ranges[f"disturbance.{kind}.{key}"] = (*_range(t, key, integer), integer)
    return ranges


def draw_sample(ranges: dict[str, tuple[Any, Any, bool]], sample_seed: int, seed: int, draw: int) -> dict:
    """The values of one draw: a fixed function of (sample_seed, seed, draw), fields in sorted order."""
    rng = np.random.default_rng([sample_seed, seed, draw])
    out: dict = {}
    for key in sorted(ranges):
        low, high, integer = ranges[key]
        if integer:
            out[key] = int(rng.integers(low, high + 1))
        else:
            out[key] = float(low + (high - low) * rng.random())
    return out


def _apply_sample(data: dict, sample: dict) -> dict:
    """A copy of a scenario's parsed TOML with the drawn values written in."""
    data = copy.deepcopy(data)
    for key, value in sample.items():
        parts = key.split(".")
        if parts[0] == "disturbance":
            for table in data.get("disturbance", []):
                if table.get("type") == parts[1]:
                    table[parts[2]] = value
        else:
            data.setdefault(parts[0], {})[parts[1]] = value
    return data


@dataclass(frozen=True)
class _ScenarioText:
    text: str
    source: str


@functools.lru_cache(maxsize=32)  # a worker reads each scenario file once
def _scenario_text(name: str, file: str | None) -> _ScenarioText:
    if file is not None:
        return _ScenarioText(Path(file).read_text(encoding="utf-8"), file)
    resource = resources.files("heliform") / "scenarios" / f"{name}.toml"
    return _ScenarioText(resource.read_text(encoding="utf-8"), f"scenarios/{name}.toml")


def scenario_for(spec: RunSpec) -> Scenario:
    """The scenario a run flies: the file with the run's drawn values written in, then validated."""
    base = _scenario_text(spec.scenario, spec.scenario_file)
    table = Table.from_text(base.text, source=base.source)
    if not spec.sample:
        return parse_scenario(table)
    return parse_scenario(Table(_apply_sample(dict(table.data), spec.sample), table.source, table.lines))


# -- gains -------------------------------------------------------------------------------------
def _replace_path(obj: Any, path: list[str], value: Any) -> Any:
    if len(path) == 1:
        return dataclasses.replace(obj, **{path[0]: value})
    return dataclasses.replace(obj, **{path[0]: _replace_path(getattr(obj, path[0]), path[1:], value)})


def apply_gains(config: Any, gains: dict) -> Any:
    """``config`` (a ControllerConfig) with the dotted fields of ``gains`` replaced (lists become tuples)."""
    for key in sorted(gains):
        value = gains[key]
        config = _replace_path(config, key.split("."), tuple(value) if isinstance(value, list) else value)
    return config


def _leaf(config: Any, t: Table, key: str, path: list[str]) -> Any:
    obj = config
    for part in path:
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
            names = ", ".join(f.name for f in dataclasses.fields(obj)) if dataclasses.is_dataclass(obj) else "none"
            raise t.error(key, f"{part!r} is not a controller field here (fields: {names})")
        obj = getattr(obj, part)
    if dataclasses.is_dataclass(obj):
        raise t.error(key, "names a group of fields: name one of them (e.g. outer_nftsm.k2)")
    return obj


def _candidate(t: Table, key: str, current: Any, value: Any) -> Any:
    if isinstance(current, bool | str):
        ok = type(value) is type(current)
    elif isinstance(current, tuple):
        ok = (isinstance(value, list) and len(value) == len(current)
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value))
        value = [float(v) for v in value] if ok else value
    else:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok and isinstance(current, float) else value
    if not ok:
        raise t.error(key, f"candidate {value!r} does not fit the field's value {current!r}")
    return value


def _gain_grid(root: Table, config: Any) -> list[dict]:
    """Every point of ``[gains]``, candidates checked against the reference ``config``."""
    axes: list[tuple[str, list]] = []

    def walk(t: Table, prefix: list[str]) -> None:
        for key in t.data:
            if isinstance(t.data[key], dict):
                walk(t.table(key), [*prefix, key])
                continue
            path = [*prefix, *key.split(".")]
            current = _leaf(config, t, key, path)
            values = t.data[key]
            if not isinstance(values, list) or not values:
                raise t.error(key, "must be a non-empty array of candidate values")
            candidates = [_candidate(t, key, current, v) for v in values]
            for value in candidates:
                try:
                    apply_gains(config, {".".join(path): value})
                except (ValueError, TypeError) as exc:
                    raise t.error(key, f"candidate {value!r}: {exc}") from None
            axes.append((".".join(path), candidates))

    walk(root.table("gains", required=False), [])
    axes.sort(key=lambda a: a[0])
    return [dict(zip([a[0] for a in axes], point, strict=True)) for point in itertools.product(*(a[1] for a in axes))]


# -- the file ----------------------------------------------------------------------------------
def _seeds(head: Table) -> list[int]:
    value = head.data.get("seeds", [0])
    if isinstance(value, dict):
        t = head.table("seeds")
        t.reject_unknown({"first", "count"})
        first, count = t.integer("first", 0, ge=0), t.integer("count", ge=1)
        return list(range(first, first + count))
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)):
        raise head.error("seeds", f"= {value!r}: must be a list of integers >= 0 or {{first = S, count = N}}")
    if len(set(value)) != len(value):
        raise head.error("seeds", "lists a seed twice")
    return list(value)


def _strings(t: Table, key: str, choices: tuple[str, ...] | None = None) -> list[str]:
    value = t.data.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise t.error(key, f"= {value!r}: must be a non-empty array of strings")
    for v in value:
        if choices is not None and v not in choices:
            raise t.error(key, f"{v!r}: must be one of {', '.join(choices)}")
    if len(set(value)) != len(value):
        raise t.error(key, "lists an entry twice")
    return list(value)


def _resolve_scenario(head: Table, name: str, base_dir: Path | None) -> tuple[str | None, Scenario]:
    """(absolute file or None for a shipped name, the scenario as written)."""
    candidate = Path(name)
    if candidate.suffix == ".toml":
        if not candidate.is_absolute() and base_dir is not None:
            candidate = base_dir / candidate
        if not candidate.is_file():
            raise head.error("scenarios", f"{name!r}: no such scenario file ({candidate})")
        return str(candidate.resolve()), load_scenario(candidate)
    try:
        return None, load_scenario(name)
    except ConfigError as exc:
        raise head.error("scenarios", f"{name!r}: {exc.message}") from None


def _success(root: Table) -> dict:
    t = root.table("success", required=False)
    out: dict = {}
    for key in t.data:
        value = t.data[key]
        if isinstance(value, bool):
            out[key] = value
        else:
            out[key] = t.number(key)
    return out or {"inputs_within_limits": True}


def _check_samples(head: Table, scenarios: dict[str, tuple[str | None, Scenario]], ranges: dict) -> None:
    """Parse every scenario with its lowest draw so a sample that does not fit it fails on load."""
    if not ranges:
        return
    low = {k: r[0] for k, r in ranges.items()}
    for name, (file, _) in scenarios.items():
        try:
            scenario_for(RunSpec(name, file, "fmnndo", 0, 0, low, {}, None))
        except ConfigError as exc:
            raise ConfigError(head.source, head.line(), "sample",
                              f"does not fit scenario {name!r}: {exc}") from None


def parse_campaign(root: Table, base_dir: Path | None = None) -> Campaign:
    """Validate a campaign file and expand it into runs.

    Parameters
    ----------
    root : Table
        The parsed file.
    base_dir : Path, optional
        Where relative scenario files are looked up (the campaign file's folder).

    Raises
    ------
    ConfigError
        Naming the file, the field and its line.
    """
    from gcs_tools.sim.inprocess import controller_config

    root.reject_unknown({"campaign", "sample", "gains", "success"})
    head = root.table("campaign")
    head.reject_unknown({"name", "description", "scenarios", "controllers", "seeds", "draws_per_seed",
                         "sample_seed", "duration_s", "bootstrap", "confidence"})
    name = head.string("name")
    scenarios = {s: _resolve_scenario(head, s, base_dir) for s in _strings(head, "scenarios")}
    controllers = _strings(head, "controllers", VARIANTS)
    seeds = _seeds(head)
    draws = head.integer("draws_per_seed", 1, ge=1)
    sample_seed = head.integer("sample_seed", 0, ge=0)
    duration = head.number("duration_s", gt=0.0) if "duration_s" in head else None
    ranges = _sample_ranges(root)
    _check_samples(head, scenarios, ranges)
    first = next(iter(scenarios.values()))[1]
    grid = _gain_grid(root, controller_config(first, "fmnndo"))
    samples = {(s, d): draw_sample(ranges, sample_seed, s, d) for s in seeds for d in range(draws)}
    runs = [RunSpec(sc, file, ctrl, s, d, samples[(s, d)], point, duration)
            for sc, (file, _) in scenarios.items() for ctrl in controllers for point in grid
            for s in seeds for d in range(draws)]
    return Campaign(
        name=name, description=head.string("description", default=""), source=root.source, runs=tuple(runs),
        success=_success(root), bootstrap=head.integer("bootstrap", 2000, ge=100),
        confidence=head.number("confidence", 0.95, gt=0.0, lt=1.0),
    )


def available_campaigns() -> list[str]:
    """Names of the campaigns shipped with the package."""
    return shipped_names("campaigns")


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Load a campaign file by path, or a shipped one by name (``"paper-seeds"``)."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.is_file():  # a folder of that name is not the file
        return parse_campaign(Table.from_file(candidate), candidate.parent)
    resource = resources.files("heliform") / "campaigns" / f"{name_or_path}.toml"
    if not resource.is_file():
        shipped = ", ".join(available_campaigns())
        raise ConfigError(str(name_or_path), None, "", f"unknown campaign (shipped: {shipped})")
    text = resource.read_text(encoding="utf-8")
    return parse_campaign(Table.from_text(text, source=f"campaigns/{name_or_path}.toml"))
