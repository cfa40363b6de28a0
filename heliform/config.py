"""Loading and validating TOML data files (airframes, scenarios, fleets, parameters).

Every data file of the project goes through :class:`Table`, which reads typed fields,
checks their range and, on any problem, raises :class:`ConfigError` naming the file, the
dotted field and the line it stands on (or the table that lacks it)::

    >>> t = Table.from_text('[rotor]\\nh_M = -1.0\\n', source="x.toml")
    >>> t.table("rotor").number("h_M", gt=0.0)
    Traceback (most recent call last):
    ...
    heliform.config.ConfigError: x.toml:2: rotor.h_M = -1.0: must be > 0.0

``tomllib`` keeps no positions, so :func:`key_lines` recovers them from the text: it maps
each dotted key (``table.sub.key``, arrays of tables as ``name[i]``) to its line.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["ConfigError", "Table", "key_lines", "shipped_names"]


class ConfigError(ValueError):
    """A data file is missing a field, has one of the wrong type, or one out of range.

    Parameters
    ----------
    source : str
        File name (or another label for the text).
    line : int or None
        1-based line of the offending field, None when the field is absent.
    field : str
        Dotted name of the field, e.g. ``"inertia.Jx"``.
    message : str
        What is wrong.
    """

    def __init__(self, source: str, line: int | None, field: str, message: str) -> None:
        self.source = source
        self.line = line
        self.field = field
        self.message = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {field}: {message}" if field else f"{where}: {message}")


_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"""^\s*("[^"]*"|'[^']*'|[A-Za-z0-9_\-.]+(?:\s*\.\s*[A-Za-z0-9_\-"']+)*)\s*=""")


def _dotted(raw: str) -> str:
    parts = [p.strip().strip('"').strip("'") for p in raw.split(".")]
    return ".".join(parts)


def key_lines(text: str) -> dict[str, int]:
    """Map each dotted key and table header of a TOML text to its 1-based line.

    Parameters
    ----------
    text : str
        The TOML source.

    Returns
    -------
    dict of str to int
        ``{"airframe.mass_kg": 4, "limits": 10, "vehicles[1].id": 22, ...}``. Keys inside
        inline tables or multi-line arrays map to the line of their enclosing key.
    """
    lines: dict[str, int] = {}
    prefix = ""
    array_counts: dict[str, int] = {}
    depth = 0  # bracket depth of a multi-line value
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.split("#", 1)[0] if '"' not in line and "'" not in line else line
        if depth == 0:
            header = _HEADER.match(line)
            if header:
                name = _dotted(header.group(2))
                if header.group(1) == "[[":
                    index = array_counts.get(name, -1) + 1
                    array_counts[name] = index
                    prefix = f"{name}[{index}]"
                else:
                    prefix = name
                lines.setdefault(prefix, number)
                continue
            key = _KEY.match(line)
            if key:
                dotted = _dotted(key.group(1))
                lines.setdefault(f"{prefix}.{dotted}" if prefix else dotted, number)
        depth += stripped.count("[") - stripped.count("]")
        depth = max(depth, 0)
    return lines


class Table:
    """A validated view on one TOML table, with the positions of its keys.

    Parameters
    ----------
    data : mapping
        The parsed table.
    source : str
        The file name, for messages.
    lines : dict of str to int
        Positions from :func:`key_lines` for the whole file.
    path : str
        Dotted path of this table inside the file ("" for the root).
    """

    def __init__(self, data: Mapping[str, Any], source: str, lines: dict[str, int], path: str = "") -> None:
        self.data = data
        self.source = source
        self.lines = lines
        self.path = path

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_text(cls, text: str, source: str = "<text>") -> Table:
        """Parse TOML text; a syntax error becomes a :class:`ConfigError` with its line."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            match = re.search(r"line (\d+)", str(exc))
            raise ConfigError(source, int(match.group(1)) if match else None, "", f"invalid TOML: {exc}") from None
        return cls(data, source, key_lines(text))

    @classmethod
    def from_file(cls, path: str | Path) -> Table:
        """Read and parse a TOML file."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(str(path), None, "", f"cannot read: {exc.strerror or exc}") from None
        return cls.from_text(text, source=str(path))

    # -- positions and errors ------------------------------------------------------------------
    def name(self, key: str) -> str:
        """Dotted name of ``key`` in this table."""
        return f"{self.path}.{key}" if self.path else key

    def line(self, key: str | None = None) -> int | None:
        """Line of ``key`` (or of this table's header when None)."""
        if key is None:
            return self.lines.get(self.path)
        return self.lines.get(self.name(key), self.lines.get(self.path))

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` for ``key`` of this table."""
        line = self.lines.get(self.name(key)) if key in self.data else self.lines.get(self.path)
        return ConfigError(self.source, line, self.name(key), message)

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> Iterator[str]:
        return iter(self.data.keys())

    def reject_unknown(self, allowed: set[str] | list[str] | tuple[str, ...]) -> None:
        """Raise for the first key not in ``allowed`` (catches misspelt fields)."""
        for key in self.data:
            if key not in allowed:
                raise self.error(key, f"unknown field (expected one of: {', '.join(sorted(allowed))})")

    # -- typed readers -------------------------------------------------------------------------
    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise self.error(key, "missing required field")
        return default

    def number(
        self,
        key: str,
        default: Any = None,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        """Read a finite float (an int is accepted). Without ``default`` the field is required."""
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"= {value!r}: must be a number")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"= {value}: must be finite")
        for bound, ok, text in (
            (gt, lambda b: value > b, ">"),
            (ge, lambda b: value >= b, ">="),
            (lt, lambda b: value < b, "<"),
            (le, lambda b: value <= b, "<="),
        ):
            if bound is not None and not ok(bound):
                raise self.error(key, f"= {value!r}: must be {text} {bound!r}")
        return value

    def integer(self, key: str, default: Any = None, *, ge: int | None = None, le: int | None = None) -> int:
        """Read an integer. Without ``default`` the field is required."""
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"= {value!r}: must be an integer")
        if ge is not None and value < ge:
            raise self.error(key, f"= {value}: must be >= {ge}")
        if le is not None and value > le:
            raise self.error(key, f"= {value}: must be <= {le}")
        return value

    def boolean(self, key: str, default: Any = None) -> bool:
        """Read a boolean. Without ``default`` the field is required."""
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise self.error(key, f"= {value!r}: must be true or false")
        return value

    def string(self, key: str, default: Any = None, *, choices: tuple[str, ...] | None = None) -> str:
        """Read a string, optionally one of ``choices``. Without ``default`` it is required."""
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise self.error(key, f"= {value!r}: must be a string")
        if choices is not None and value not in choices:
            raise self.error(key, f"= {value!r}: must be one of {', '.join(choices)}")
        return value

    def vector(self, key: str, length: int | None = None, default: Any = None) -> list[float]:
        """Read an array of finite numbers, optionally of a fixed length."""
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise self.error(key, f"= {value!r}: must be an array of numbers")
        if length is not None and len(value) != length:
            raise self.error(key, f"has {len(value)} elements, expected {length}")
        out = [float(v) for v in value]
        if not all(math.isfinite(v) for v in out):
            raise self.error(key, f"= {value!r}: elements must be finite")
        return out

    def matrix(self, key: str, default: Any = None) -> list[list[float]]:
        """Read an array of equally long arrays of numbers."""
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
            raise self.error(key, "must be an array of arrays of numbers")
        widths = {len(row) for row in value}
        if len(widths) > 1:
            raise self.error(key, f"rows have different lengths {sorted(widths)}")
        rows = []
        for row in value:
            if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in row):
                raise self.error(key, f"row {row!r}: must contain numbers only")
            rows.append([float(v) for v in row])
        return rows

    def table(self, key: str, required: bool = True) -> Table:
        """The sub-table ``key`` (an empty one when absent and not required)."""
        if key not in self.data:
            if required:
                raise self.error(key, "missing required table")
            return Table({}, self.source, self.lines, self.name(key))
        value = self.data[key]
        if not isinstance(value, dict):
            raise self.error(key, "must be a table")
        return Table(value, self.source, self.lines, self.name(key))

    def tables(self, key: str) -> list[Table]:
        """The array of tables ``[[key]]`` (empty when absent)."""
        value = self.data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, "must be an array of tables")
        return [Table(v, self.source, self.lines, f"{self.name(key)}[{i}]") for i, v in enumerate(value)]


_REQUIRED = object()


def shipped_names(folder: str) -> list[str]:
    """Names (without ``.toml``) of the data files shipped in the package folder ``heliform/<folder>``, sorted."""
    files = (resources.files("heliform") / folder).iterdir()
    return sorted(p.name[: -len(".toml")] for p in files if p.name.endswith(".toml"))
