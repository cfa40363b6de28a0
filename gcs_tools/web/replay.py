"""A recorded run as the web view's frames, indexed by time (``heli-gcs web --replay RUN_DIR``).

Two kinds of record are read:

- the MAVLink telemetry of a fleet run (``heli-fleet up ... --out DIR``, ``heli-fleet demo``):
  ``DIR/tlogs/vehicle_<I>.tlog`` and ``leader_<S>.tlog`` (:mod:`gcs_tools.fleet.hub`). What a ground
  station heard is replayed as it heard it: at time t every node is the
  :class:`gcs_tools.station.ground_station.VehicleState` it had after its last message before t, and
  its row is that state's :meth:`~gcs_tools.station.ground_station.VehicleState.snapshot`, so a vehicle
  that fell silent shows LOST as it did live (ages on the link clock);
- the ``timeseries.npz`` of an in-process run (``heli-fleet sim --out DIR``): true states, every
  follower in FORMATION, no link to lose.

Time is the fleet's link clock, s (simulated time in lockstep), the clock of ``report.json``'s
steps. Messages without a time of their own (HEARTBEAT, SYS_STATUS, PARAM_VALUE) take the link time
of their node's last timed message received before them (the tlog's receive stamps order them).

A node's fence is what the record heard of its ``GF_*`` parameters: each PARAM_VALUE in its tlog
counts from its time on (a recorder that relayed a ground station's reads and writes holds them).
A record without them, and a ``timeseries.npz``, shows the fence as unknown.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcs_tools.station.ground_station import LEADER_SYSTEM_ID, VehicleState
from gcs_tools.web.fleet_view import build_frame

__all__ = ["NpzReplay", "ReplayError", "TlogReplay", "load_replay"]

_TIMED = {"LOCAL_POSITION_NED", "ATTITUDE", "HELIFORM_FORMATION_STATUS"}
_UNTIMED = {"HEARTBEAT", "SYS_STATUS", "PARAM_VALUE"}
_TLOG_NAME = re.compile(r"^(vehicle|leader)_(\d+)\.tlog$")
MAX_SERIES_POINTS = 4000
"""Points per follower in :meth:`error_series` (longer records are decimated evenly)."""


class ReplayError(ValueError):
    """A path that cannot be replayed; the message names it and says why."""


def _last_at(times: np.ndarray, t: float) -> int:
    """Index of the last entry of sorted ``times`` at or before ``t`` (-1: none)."""
    return int(np.searchsorted(times, t, side="right")) - 1


@dataclass
class _Timeline:
    """Everything one node sent that the view shows, sorted by link time (s)."""

    system_id: int
    positions: list[tuple[float, list[float], list[float]]] = field(default_factory=list)
    attitudes: list[tuple[float, list[float]]] = field(default_factory=list)
    formations: list[tuple[float, object]] = field(default_factory=list)
    heartbeats: list[tuple[float, object]] = field(default_factory=list)
    statuses: list[tuple[float, object]] = field(default_factory=list)
    params: list[tuple[float, str, float]] = field(default_factory=list)  # link time s, name, value

    def freeze(self) -> None:
        """Sort every series by time and index it."""
        for series in (self.positions, self.attitudes, self.formations, self.heartbeats, self.statuses, self.params):
            series.sort(key=lambda entry: entry[0])
        self._t = {name: np.array([e[0] for e in getattr(self, name)], dtype=float)
                   for name in ("positions", "attitudes", "formations", "heartbeats", "statuses")}

    def span(self) -> tuple[float, float] | None:
        times = [t for t in self._t.values() if len(t)]
        return (min(t[0] for t in times), max(t[-1] for t in times)) if times else None

    def state_at(self, t: float) -> VehicleState | None:
        """The node as a ground station knew it at link time ``t`` (None: nothing heard yet).

        Wall times of the state (``heartbeat_wall``, ``last_wall``) are link-clock seconds here, so
        ``snapshot(now=t)`` measures the ages of the heartbeat and of the last message on the link clock.
        """
        v = VehicleState(self.system_id)
        newest = -math.inf
        i = _last_at(self._t["heartbeats"], t)
        if i >= 0:
            v.heartbeat_wall, v.heartbeat = self.heartbeats[i]
        i = _last_at(self._t["positions"], t)
        if i >= 0:
            stamp, v.position_ned_m, v.velocity_ned_mps = self.positions[i]
            newest = max(newest, stamp)
        i = _last_at(self._t["attitudes"], t)
        if i >= 0:
            stamp, v.attitude_rad = self.attitudes[i]
            newest = max(newest, stamp)
        i = _last_at(self._t["formations"], t)
        if i >= 0:
            stamp, v.formation = self.formations[i]
            newest = max(newest, stamp)
        i = _last_at(self._t["statuses"], t)
        if i >= 0:
            v.sys_status = self.statuses[i][1]
        for stamp, name, value in self.params:  # a few dozen at most: the reads and writes heard
            if stamp > t:
                break
            v.params[name] = value
        if v.heartbeat is None and newest == -math.inf:
            return None
        v.last_wall = max(newest, v.heartbeat_wall if v.heartbeat is not None else -math.inf)
        v.link_time_us = round(max(newest, 0.0) * 1e6)
        return v


def _read_timeline(path: Path, system_id: int) -> _Timeline:
    """One node's tlog as a :class:`_Timeline` (only that node's own frames)."""
    from gcs_tools.sim.tlog import read_tlog

    line = _Timeline(system_id)
    untimed: list[tuple[int, str, object]] = []
    clock: list[tuple[int, float]] = []  # (receive stamp us, link time s) of the timed messages
    for stamp, msg in read_tlog(path, _TIMED | _UNTIMED):
        if msg.get_srcSystem() != system_id:
            continue
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            t = msg.time_boot_ms * 1e-3
            line.positions.append((t, [msg.x, msg.y, msg.z], [msg.vx, msg.vy, msg.vz]))
        elif kind == "ATTITUDE":
            t = msg.time_boot_ms * 1e-3
            line.attitudes.append((t, [msg.roll, msg.pitch, msg.yaw]))
        elif kind == "HELIFORM_FORMATION_STATUS":
            t = msg.time_usec * 1e-6
            line.formations.append((t, msg))
        else:
            untimed.append((stamp, kind, msg))
            continue
        clock.append((stamp, t))
    if clock:
        clock.sort(key=lambda entry: entry[0])
        stamps = np.array([c[0] for c in clock], dtype=np.int64)
        links = np.array([c[1] for c in clock], dtype=float)
        for stamp, kind, msg in untimed:
            k = max(int(np.searchsorted(stamps, stamp, side="right")) - 1, 0)
            if kind == "PARAM_VALUE":
                line.params.append((float(links[k]), str(msg.param_id).rstrip("\x00"), float(msg.param_value)))
            else:
                (line.heartbeats if kind == "HEARTBEAT" else line.statuses).append((float(links[k]), msg))
    line.freeze()
    return line


class TlogReplay:
    """The telemetry of a fleet run (``RUN_DIR/tlogs``), frame by frame.

    Parameters
    ----------
    run_dir : Path
        The run directory (``tlogs/`` inside it).

    Raises
    ------
    ReplayError
        No vehicle's telemetry could be read.
    """

    kind = "tlog"

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.tlog_dir = run_dir / "tlogs"
        self.source = f"replay of {run_dir}"
        self.timelines: dict[int, _Timeline] = {}
        self.followers: list[int] = []
        for path in sorted(self.tlog_dir.glob("*.tlog")):
            match = _TLOG_NAME.match(path.name)
            if match is None:
                continue
            sysid = int(match.group(2))
            line = _read_timeline(path, sysid)
            if line.span() is None:
                continue
            self.timelines[sysid] = line
            if match.group(1) == "vehicle":
                self.followers.append(sysid)
        if not self.followers:
            raise ReplayError(f"{self.tlog_dir}: no telemetry of any vehicle (vehicle_<I>.tlog files empty or missing)")
        spans = [line.span() for line in self.timelines.values()]
        self.t_start_s = min(s[0] for s in spans)
        self.t_end_s = max(s[1] for s in spans)

    def states_at(self, t: float) -> list[VehicleState]:
        """The followers and the leader as a ground station knew them at link time ``t`` s, by system id."""
        states = (line.state_at(t) for _, line in sorted(self.timelines.items()))
        return [v for v in states if v is not None and (v.is_follower or v.is_leader)]

    def rows_at(self, t: float) -> list[dict]:
        """The :meth:`GroundStation.snapshot` rows at link time ``t`` s."""
        return [v.snapshot(now=t) for v in self.states_at(t)]

    def frame_at(self, t: float, seq: int = 0) -> dict:
        """The frame at link time ``t`` s (clamped to the record), with the fence each node's tlog heard."""
        t = min(max(float(t), self.t_start_s), self.t_end_s)
        states = self.states_at(t)
        return build_frame([v.snapshot(now=t) for v in states], t, self.source, link_time_s=t, seq=seq,
                           params={v.system_id: v.params for v in states})

    def error_series(self, max_points: int = MAX_SERIES_POINTS) -> dict[str, list[list[float]]]:
        """Each follower's formation error over the whole run: ``{"<id>": [[t s, error m], ...]}``
        (from :func:`gcs_tools.sim.mission_metrics.formation_series`; NaN samples left out)."""
        from gcs_tools.sim.mission_metrics import formation_series

        out = {}
        for sysid, data in formation_series(self.tlog_dir, self.followers).items():
            out[str(sysid)] = _decimated(data[:, 0], data[:, 1], max_points)
        return out

    def info(self) -> dict:
        return {"kind": self.kind, "run": str(self.run_dir), "t_start_s": round(self.t_start_s, 3),
                "t_end_s": round(self.t_end_s, 3), "vehicles": self.followers,
                "leader": LEADER_SYSTEM_ID if LEADER_SYSTEM_ID in self.timelines else None}


def _decimated(t: np.ndarray, values: np.ndarray, max_points: int) -> list[list[float]]:
    keep = np.isfinite(values)
    t, values = t[keep], values[keep]
    if len(t) > max_points:
        index = np.linspace(0, len(t) - 1, max_points).round().astype(int)
        t, values = t[index], values[index]
    return [[round(float(a), 3), round(float(b), 4)] for a, b in zip(t, values, strict=True)]


class NpzReplay:
    """The ``timeseries.npz`` of an in-process run (``heli-fleet sim``): true states, followers
    1..N in FORMATION, armed, never lost; the leader as system 100.

    Parameters
    ----------
    path : Path
        The ``timeseries.npz`` file.

    Raises
    ------
    ReplayError
        It cannot be read or has no ``t`` and ``p_ned``.
    """

    kind = "timeseries"

    def __init__(self, path: Path) -> None:
        self.run_dir = path.parent
        self.source = f"replay of {path}"
        try:
            with np.load(path) as data:
                self.arrays = {name: data[name] for name in data.files}
        except (OSError, ValueError) as exc:
            raise ReplayError(f"{path}: cannot read: {exc}") from None
        if "t" not in self.arrays or "p_ned" not in self.arrays or not len(self.arrays["t"]):
            raise ReplayError(f"{path}: no states to replay (arrays t and p_ned)")
        self.t = self.arrays["t"].astype(float)
        self.followers = list(range(1, self.arrays["p_ned"].shape[1] + 1))
        self.t_start_s, self.t_end_s = float(self.t[0]), float(self.t[-1])

    def rows_at(self, t: float) -> list[dict]:
        """Snapshot-like rows (the keys :func:`gcs_tools.web.fleet_view.vehicle_view` reads) at ``t`` s."""
        a = self.arrays
        k = max(_last_at(self.t, t), 0)
        rows = []
        for i, sysid in enumerate(self.followers):
            def at(name: str, i: int = i) -> list[float] | None:
                return [round(float(x), 4) for x in a[name][k, i]] if name in a else None

            error = float(a["formation_error"][k, i]) if "formation_error" in a else math.nan
            rows.append({"id": sysid, "kind": "follower", "mode": "FORMATION", "armed": True,
                         "position_ned_m": at("p_ned"), "velocity_ned_mps": at("v_ned"), "attitude_rad": at("euler"),
                         "slot_ned_m": at("delta"),
                         "formation_error_m": round(error, 4) if math.isfinite(error) else None,
                         "link": {"heartbeat_age_s": None, "lost": False},
                         "link_time_s": round(float(self.t[k]), 3)})
        if "leader" in a:
            rows.append({"id": LEADER_SYSTEM_ID, "kind": "leader", "mode": "LEADER", "armed": False,
                         "position_ned_m": [round(float(x), 4) for x in a["leader"][k, 0:3]],
                         "link": {"heartbeat_age_s": None, "lost": False}, "link_time_s": round(float(self.t[k]), 3)})
        return rows

    def frame_at(self, t: float, seq: int = 0) -> dict:
        """The frame at ``t`` s (clamped to the record)."""
        t = min(max(float(t), self.t_start_s), self.t_end_s)
        return build_frame(self.rows_at(t), t, self.source, link_time_s=t, seq=seq)

    def error_series(self, max_points: int = MAX_SERIES_POINTS) -> dict[str, list[list[float]]]:
        """Each follower's formation error over the run (``formation_error`` of the record)."""
        if "formation_error" not in self.arrays:
            return {}
        errors = self.arrays["formation_error"]
        return {str(sysid): _decimated(self.t, errors[:, i].astype(float), max_points)
                for i, sysid in enumerate(self.followers)}

    def info(self) -> dict:
        return {"kind": self.kind, "run": str(self.run_dir), "t_start_s": round(self.t_start_s, 3),
                "t_end_s": round(self.t_end_s, 3), "vehicles": self.followers,
                "leader": LEADER_SYSTEM_ID if "leader" in self.arrays else None}


def load_replay(path: Path) -> TlogReplay | NpzReplay:
    """The replay of a run directory: its telemetry (``tlogs/``) when it has some, else its
    ``timeseries.npz``; ``path`` may also name a ``timeseries.npz``.

    Raises
    ------
    ReplayError
        ``path`` does not exist or holds neither (the message says what was looked for).
    """
    path = Path(path)
    if path.is_file() and path.suffix == ".npz":
        return NpzReplay(path)
    if not path.is_dir():
        raise ReplayError(f"{path}: no such run directory")
    if any(_TLOG_NAME.match(p.name) for p in (path / "tlogs").glob("vehicle_*.tlog")):
        return TlogReplay(path)
    if (path / "timeseries.npz").is_file():
        return NpzReplay(path / "timeseries.npz")
    raise ReplayError(f"{path}: not a run directory: no tlogs/vehicle_<I>.tlog and no timeseries.npz (record "
                      "one with heli-fleet up --out DIR, heli-fleet demo --out DIR or heli-fleet sim --out DIR)")
