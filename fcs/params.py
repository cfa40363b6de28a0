"""The vehicle's parameters: every controller gain and rate, and the service settings.

MAVLink exposes parameters as 16-character ids with float values; the set never changes
at run time (conventions.md section 3). Each parameter maps to one field of the controller
table (``heliform/data/controller.toml`` layout) or of the service settings, with a
documented range (the table: :mod:`heliform.param_table`). A change is validated twice:
against the range, then by rebuilding the whole controller configuration (cross-field rules
such as gamma1 > gamma2). Controller parameters change only while disarmed; service
parameters at any time.

Changed values persist per vehicle in ``<params_dir>/vehicle_<id>.json``, written
atomically (the old or the new file, never a broken one). The virtual leader's few parameters
(:data:`heliform.param_table.LEADER_PARAMS`: its speed and envelope) are a :class:`LeaderParamStore`,
persisted the same way in ``<params_dir>/leader_<id>.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import ClassVar

from heliform.atomic import write_json_atomic
from heliform.config import ConfigError, Table
from heliform.controller import VARIANTS, ControllerConfig
from heliform.controller_config import merge, parse_controller
from heliform.param_table import (
    BY_NAME,
    LEADER_DEFAULTS,
    LEADER_PARAMS,
    PARAMS,
    SERVICE_DEFAULTS,
    ParamSpec,
    get_path,
    set_path,
)

__all__ = ["PARAMS", "LeaderParamStore", "ParamError", "ParamSpec", "ParamStore"]



def check_value(specs: dict[str, ParamSpec], name: str, value: float) -> ParamSpec:
    """The checks of one value against its table alone (known name, finite, range, integer); its spec."""
    spec = specs.get(name)
    if spec is None:
        raise ParamError(f"unknown parameter {name!r}")
    if not math.isfinite(value):
        raise ParamError(f"{name}: value must be finite")
    if not spec.low <= value <= spec.high:
        raise ParamError(f"{name} = {value:g} outside [{spec.low:g}, {spec.high:g}]")
    if spec.integer and value != round(value):
        raise ParamError(f"{name} must be an integer")
    return spec

class ParamError(ValueError):
    """A PARAM_SET that is refused; the message says why (it goes into a STATUSTEXT)."""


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
        #: what was wrong with the parameter file (each fell back to its default), for the log and the GCS
        self.warnings: list[str] = []
        if path is not None:
            # a write cut short by a crash leaves its temporary file (heliform.atomic); the file
            # itself is whole. This process is the file's only writer: clear them.
            for stale in path.parent.glob(f".{path.name}.*.tmp"):
                stale.unlink(missing_ok=True)
            if path.exists():
                self.changed = self._load(path)
        self._tree = self._build(self.changed)
        self.config = self._config(self._tree)

    def _load(self, path: Path) -> dict[str, float]:
        """The file's values that pass the checks of :meth:`set` (disarmed); every other one keeps
        its default, with a warning naming the parameter and the file. Never raises."""
        try:
            data = json.loads(path.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            self.warnings.append(f"parameter file {path}: unreadable ({exc}): all defaults")
            return {}
        if not isinstance(data, dict):
            self.warnings.append(f"parameter file {path}: not a table of names to numbers: all defaults")
            return {}
        loaded: dict[str, float] = {}
        for name, value in data.items():
            try:
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ParamError(f"{name}: {value!r} is not a number")
                self._check(name, float(value), armed=False)
                self._config(self._build({**loaded, name: float(value)}))
            except (ParamError, ConfigError, ValueError, OverflowError) as exc:
                why = exc.message if isinstance(exc, ConfigError) else str(exc)
                self.warnings.append(f"parameter file {path}: {name} refused ({why}): default kept")
                continue
            loaded[name] = float(value)
        return loaded

    def _build(self, changed: dict[str, float]) -> dict:
        tree = merge(self._base, {})
        for name, value in changed.items():
            set_path(tree, BY_NAME[name].path, value)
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
        return float(get_path(self._tree, BY_NAME[name].path))

    def service(self, key: str) -> float:
        """A service setting (``takeoff_alt_m`` ...)."""
        return float(self._tree["service"][key])

    def index(self, name: str) -> int:
        return self.names().index(name)

    # -- changes ---------------------------------------------------------------------------
    @staticmethod
    def _check(name: str, value: float, armed: bool) -> None:
        """The checks of one value on its own (name, finite, range, integer, when it may change)."""
        spec = check_value(BY_NAME, name, value)
        if name.startswith("RATE_"):
            raise ParamError(f"{name}: loop rates are fleet-wide: set [controller.rates] in the scenario file")
        if (spec.controller or name == "CTRL_VARIANT") and armed:
            raise ParamError(f"{name}: controller parameters change only while disarmed")

    def set(self, name: str, value: float, armed: bool) -> float:
        """Validate and apply a change; persist it. Returns the new value.

        Raises
        ------
        ParamError
            Unknown name, non-finite or out-of-range value, a controller parameter while
            armed, or a value the controller configuration rejects.
        """
        self._check(name, value, armed)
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


class LeaderParamStore:
    """The parameters of the virtual leader (:data:`heliform.param_table.LEADER_PARAMS`), with the interface of
    :class:`ParamStore` that :class:`fcs.param_protocol.ParamProtocol` uses.

    Parameters
    ----------
    path : Path or None
        Persistence file; None keeps changes in memory only.
    """

    _specs: ClassVar[dict[str, ParamSpec]] = {p.name: p for p in LEADER_PARAMS}

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.changed: dict[str, float] = {}
        self.warnings: list[str] = []
        if path is not None and path.exists():
            try:
                data = json.loads(path.read_bytes().decode("utf-8"))
                if not isinstance(data, dict):
                    raise ValueError("not a table of names to numbers")
            except (OSError, UnicodeDecodeError, ValueError) as exc:
                self.warnings.append(f"parameter file {path}: unreadable ({exc}): all defaults")
                data = {}
            for name, value in data.items():
                try:
                    if isinstance(value, bool) or not isinstance(value, int | float):
                        raise ParamError(f"{name}: {value!r} is not a number")
                    self._check(name, float(value))
                except ParamError as exc:
                    self.warnings.append(f"parameter file {path}: {name} refused ({exc}): default kept")
                    continue
                self.changed[name] = float(value)

    @classmethod
    def names(cls) -> list[str]:
        return list(cls._specs)

    def value(self, name: str) -> float:
        """Current value of ``name`` (KeyError if unknown)."""
        spec = self._specs[name]
        return self.changed.get(name, LEADER_DEFAULTS[spec.path[1]])

    def service(self, key: str) -> float:
        """A value by its key (``speed_mps``, ``gf_alt_min_m`` ...), as :meth:`ParamStore.service`."""
        by_key = {p.path[1]: p.name for p in LEADER_PARAMS}
        return self.value(by_key[key]) if key in by_key else SERVICE_DEFAULTS[key]

    def _check(self, name: str, value: float) -> None:
        check_value(self._specs, name, value)
        floor = value if name == "GF_ALT_MIN" else self.value("GF_ALT_MIN")
        ceiling = value if name == "GF_ALT_MAX" else self.value("GF_ALT_MAX")
        if floor >= ceiling:
            raise ParamError(f"{name} = {value:g} rejected: GF_ALT_MIN must stay below GF_ALT_MAX")

    def set(self, name: str, value: float, armed: bool = False) -> float:
        """Validate and apply a change (any time: the leader has no rotor); persist it. Returns the new value."""
        self._check(name, value)
        changed = {**self.changed, name: float(value)}
        if self.path is not None:
            write_json_atomic(self.path, changed)
        self.changed = changed
        return self.value(name)
