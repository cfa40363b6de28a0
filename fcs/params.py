"""The vehicle's parameters: every controller gain and rate, and the service settings.

MAVLink exposes parameters as 16-character ids with float values; the set never changes
at run time (conventions.md section 3). Each parameter maps to one field of the controller
table (``heliform/data/controller.toml`` layout) or of the service settings, with a
documented range. A change is validated twice: against the range, then by rebuilding the
whole controller configuration (cross-field rules such as gamma1 > gamma2). Controller
parameters change only while disarmed; service parameters at any time.

Changed values persist per vehicle in ``<params_dir>/vehicle_<id>.json``, written
atomically (the old or the new file, never a broken one).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fcs.control.gains import VARIANTS, ControllerConfig, merge, parse_controller
from heliform.atomic import write_json_atomic
from heliform.config import ConfigError, Table

__all__ = ["PARAMS", "ParamError", "ParamSpec", "ParamStore"]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes
    ----------
    name : str
        MAVLink id (<= 16 characters).
    path : tuple of str
        ``("controller", table..., key)`` or ``("service", key)``; for vectors the last
        element is ``key[index]``.
    low, high : float
        Inclusive range.
    description : str
        Meaning and unit.
    integer : bool
        Integer-valued (still sent as a float).
    """

    name: str
    path: tuple[str, ...]
    low: float
    high: float
    description: str
    integer: bool = False

    @property
    def controller(self) -> bool:
        return self.path[0] == "controller"


def _nftsm(prefix: str, table: str) -> list[ParamSpec]:
    return [
        ParamSpec(f"{prefix}_C1", ("controller", table, "nftsm", "c1"), 1e-3, 100.0, "surface weight c1"),
        ParamSpec(f"{prefix}_C2", ("controller", table, "nftsm", "c2"), 1e-3, 100.0, "surface weight c2"),
        ParamSpec(f"{prefix}_G1", ("controller", table, "nftsm", "gamma1"), 1.0, 5.0, "exponent gamma1 (> gamma2)"),
        ParamSpec(f"{prefix}_G2", ("controller", table, "nftsm", "gamma2"), 1.01, 1.99, "exponent gamma2 in (1, 2)"),
        ParamSpec(f"{prefix}_K1", ("controller", table, "nftsm", "k1"), 1e-3, 500.0, "linear reaching gain k1"),
        ParamSpec(f"{prefix}_K2", ("controller", table, "nftsm", "k2"), 1e-3, 500.0, "power reaching gain k2"),
        ParamSpec(f"{prefix}_RHO", ("controller", table, "nftsm", "rho"), 0.01, 0.99, "reaching exponent rho"),
    ]


def _observer(prefix: str, table: str) -> list[ParamSpec]:
    obs = ("controller", table, "observer")
    return [
        ParamSpec(f"{prefix}_K1", (*obs, "k1"), 1e-3, 1000.0, "super-twisting gain k1"),
        ParamSpec(f"{prefix}_K2", (*obs, "k2"), 1e-3, 1000.0, "super-twisting gain k2"),
        ParamSpec(f"{prefix}_K3", (*obs, "k3"), 0.0, 1000.0, "linear gain k3"),
        ParamSpec(f"{prefix}_K4", (*obs, "k4"), 0.0, 1000.0, "linear gain k4"),
        ParamSpec(f"{prefix}_GAMMA", (*obs, "Gamma"), 0.0, 100.0, "NN adaptation rate Gamma (0: network off)"),
        ParamSpec(f"{prefix}_SIGW", (*obs, "sigma_W"), 0.0, 10.0, "NN weight leakage sigma_W"),
        ParamSpec(f"{prefix}_GRHO", (*obs, "gamma_rho"), 0.0, 100.0, "bound adaptation rate gamma_rho"),
        ParamSpec(f"{prefix}_SRHO", (*obs, "sigma_rho"), 0.0, 10.0, "bound leakage sigma_rho"),
    ]


#: Every parameter, in the order PARAM_REQUEST_LIST reports them.
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("CTRL_VARIANT", ("service", "variant"), 0, len(VARIANTS) - 1,
              "controller: 0 fmnndo, 1 no-observer, 2 no-nn, 3 pid", integer=True),
    # Loop rates are read-only here: they are fleet-wide (heliform.schedule), set in the scenario file.
    ParamSpec("RATE_INNER_HZ", ("controller", "rates", "inner_hz"), 50.0, 1000.0, "inner loop rate, Hz"),
    ParamSpec("RATE_OUTER_HZ", ("controller", "rates", "outer_hz"), 10.0, 1000.0, "outer loop rate, Hz"),
    ParamSpec("RATE_FILTER_HZ", ("controller", "rates", "filter_hz"), 50.0, 1000.0, "command filter rate, Hz"),
    *_nftsm("ON", "outer"),
    *_observer("OO", "outer"),
    *_nftsm("IN", "inner"),
    *_observer("IO", "inner"),
    ParamSpec("FLT_L_ROLL", ("controller", "filter", "L[0]"), 0.1, 5000.0, "filter bound L, roll, rad/s^3"),
    ParamSpec("FLT_L_PITCH", ("controller", "filter", "L[1]"), 0.1, 5000.0, "filter bound L, pitch, rad/s^3"),
    ParamSpec("FLT_L_YAW", ("controller", "filter", "L[2]"), 0.1, 5000.0, "filter bound L, yaw, rad/s^3"),
    ParamSpec("SAT_XY_G", ("controller", "outer", "saturation", "xy_max_g"), 0.05, 1.0, "|u_x|, |u_y| limit, g"),
    ParamSpec("SAT_TILT_RAD", ("controller", "outer", "saturation", "tilt_max_rad"), 0.05, 1.2, "tilt limit, rad"),
    ParamSpec("TKO_ALT_M", ("service", "takeoff_alt_m"), 0.5, 100.0, "default takeoff altitude, m"),
    ParamSpec("TKO_SPEED", ("service", "takeoff_speed_mps"), 0.1, 5.0, "takeoff climb rate, m/s"),
    ParamSpec("LND_SPEED", ("service", "land_speed_mps"), 0.1, 3.0, "landing descent rate, m/s"),
    ParamSpec("NB_TIMEOUT_S", ("service", "neighbour_timeout_s"), 0.05, 30.0,
              "lockstep wait for neighbour states, wall s"),
    ParamSpec("GCS_FS_ACT", ("service", "gcs_failsafe_action"), 0, 2,
              "ground station link lost: 0 continue, 1 hold, 2 land", integer=True),
    ParamSpec("GCS_FS_TMO", ("service", "gcs_failsafe_timeout_s"), 1.0, 120.0,
              "ground station silence that counts as link lost, wall s"),
)

SERVICE_DEFAULTS: dict[str, float] = {
    "variant": 0.0,
    "takeoff_alt_m": 10.0,
    "takeoff_speed_mps": 1.0,
    "land_speed_mps": 0.7,
    "neighbour_timeout_s": 2.0,
    "gcs_failsafe_action": 0.0,
    "gcs_failsafe_timeout_s": 5.0,
}

_BY_NAME = {p.name: p for p in PARAMS}
assert all(len(p.name) <= 16 for p in PARAMS)


class ParamError(ValueError):
    """A PARAM_SET that is refused; the message says why (it goes into a STATUSTEXT)."""


def _get(tree: dict, path: tuple[str, ...]) -> Any:
    node: Any = tree
    for key in path[:-1]:
        node = node[key]
    last = path[-1]
    if last.endswith("]"):
        key, index = last[:-1].split("[")
        return node[key][int(index)]
    return node[last]


def _set(tree: dict, path: tuple[str, ...], value: float) -> None:
    node: Any = tree
    for key in path[:-1]:
        node = node.setdefault(key, {})
    last = path[-1]
    if last.endswith("]"):
        key, index = last[:-1].split("[")
        node[key] = list(node[key])
        node[key][int(index)] = value
    else:
        node[last] = value


class ParamStore:
    """The parameters of one vehicle.

    Parameters
    ----------
    controller_tree : dict
        The effective controller table (reference merged with the scenario's overrides).
    path : Path or None
        Persistence file; None keeps changes in memory only.
    """

    def __init__(self, controller_tree: dict, path: Path | None) -> None:
        self.path = path
        self._base = {"controller": controller_tree, "service": dict(SERVICE_DEFAULTS)}
        self.changed: dict[str, float] = {}
        if path is not None:
            # a write cut short by a crash leaves its temporary file (heliform.atomic); the file
            # itself is whole. This process is the file's only writer: clear them.
            for stale in path.parent.glob(f".{path.name}.*.tmp"):
                stale.unlink(missing_ok=True)
            if path.exists():
                self.changed = self._load(path)
        self._tree = self._build(self.changed)
        self.config = self._config(self._tree)

    @staticmethod
    def _load(path: Path) -> dict[str, float]:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(str(path), None, "", f"unreadable parameter file: {exc}") from None
        if not isinstance(data, dict) or not all(isinstance(v, int | float) for v in data.values()):
            raise ConfigError(str(path), None, "", "parameter file must map names to numbers")
        for name in data:
            if name not in _BY_NAME:
                raise ConfigError(str(path), None, name, "unknown parameter")
        return {k: float(v) for k, v in data.items()}

    def _build(self, changed: dict[str, float]) -> dict:
        tree = merge(self._base, {})
        for name, value in changed.items():
            _set(tree, _BY_NAME[name].path, value)
        return tree

    @staticmethod
    def _config(tree: dict) -> ControllerConfig:
        variant = VARIANTS[int(tree["service"]["variant"])]
        return parse_controller(Table(tree["controller"], "parameters", {}), variant)

    # -- queries -----------------------------------------------------------------------------
    @staticmethod
    def names() -> list[str]:
        return [p.name for p in PARAMS]

    def value(self, name: str) -> float:
        """Current value of parameter ``name`` (KeyError if unknown)."""
        return float(_get(self._tree, _BY_NAME[name].path))

    def service(self, key: str) -> float:
        """A service setting (``takeoff_alt_m`` ...)."""
        return float(self._tree["service"][key])

    def index(self, name: str) -> int:
        return self.names().index(name)

    # -- changes -----------------------------------------------------------------------------
    def set(self, name: str, value: float, armed: bool) -> float:
        """Validate and apply a change; persist it. Returns the new value.

        Raises
        ------
        ParamError
            Unknown name, non-finite or out-of-range value, a controller parameter while
            armed, or a value the controller configuration rejects.
        """
        spec = _BY_NAME.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite")
        if not spec.low <= value <= spec.high:
            raise ParamError(f"{name} = {value:g} outside [{spec.low:g}, {spec.high:g}]")
        if spec.integer and value != round(value):
            raise ParamError(f"{name} must be an integer")
        if name.startswith("RATE_"):
            raise ParamError(f"{name}: loop rates are fleet-wide: set [controller.rates] in the scenario file")
        if (spec.controller or name == "CTRL_VARIANT") and armed:
            raise ParamError(f"{name}: controller parameters change only while disarmed")
        changed = dict(self.changed)
        changed[name] = float(value)
        tree = self._build(changed)
        try:
            config = self._config(tree)
        except (ConfigError, ValueError) as exc:
            message = exc.message if isinstance(exc, ConfigError) else str(exc)
            raise ParamError(f"{name} = {value:g} rejected: {message}") from None
        if self.path is not None:
            write_json_atomic(self.path, changed)
        self.changed, self._tree, self.config = changed, tree, config
        return self.value(name)
