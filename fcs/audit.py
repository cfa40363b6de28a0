"""The audit log of one vehicle: who did what, as JSON lines, flushed per line.

One object per line: ``t_s`` (the link clock: simulated time in lockstep), ``wall`` (Unix s),
``system_id`` (the vehicle), ``kind`` (``command``, ``mode``, ``param``, ``formation``,
``setpoint``, ``envelope``), ``source`` (``{"system": ..., "component": ..., "address": "host:port"}``
or null for the vehicle's own decisions) and the kind's fields (``result`` and ``reason`` of a command
...). heli-fcs writes it where ``--audit-dir`` says (``DIR/audit/vehicle_<id>.jsonl`` in a fleet run).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, TextIO

__all__ = ["AuditLog", "source_of"]


def source_of(msg, address) -> dict[str, Any]:
    """The sender of MAVLink message ``msg`` from UDP ``address`` (host, port)."""
    where = f"{address[0]}:{address[1]}" if address else None
    return {"system": int(msg.get_srcSystem()), "component": int(msg.get_srcComponent()), "address": where}


def _plain(value: Any) -> Any:
    """JSON-safe: non-finite floats as strings (JSON has no NaN), arrays as lists."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    return value


class AuditLog:
    """Append-only JSON-lines log; a None path records nothing.

    Parameters
    ----------
    path : Path or None
        The file (its folder is created); appended to, so a restarted vehicle keeps its history.
    system_id : int
        The vehicle.
    """

    def __init__(self, path: Path | None, system_id: int) -> None:
        self.path = path
        self.system_id = system_id
        self._file: TextIO | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("a", encoding="utf-8")

    def record(self, t_s: float, kind: str, source: dict | None = None, **fields: Any) -> None:
        """One line: ``kind`` at link time ``t_s`` by ``source`` with ``fields``."""
        if self._file is None:
            return
        entry = {"t_s": round(t_s, 6), "wall": round(time.time(), 3), "system_id": self.system_id, "kind": kind,
                 "source": source, **{k: _plain(v) for k, v in fields.items()}}
        self._file.write(json.dumps(entry) + "\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
