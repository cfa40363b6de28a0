"""Metrics of a mission run from its telemetry: formation error per follower and per step, the leader's track.

Read from the run's ``tlogs/`` (:mod:`gcs_tools.sim.tlog`): each follower's
``HELIFORM_FORMATION_STATUS`` and the leader's ``LOCAL_POSITION_NED``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gcs_tools.sim.tlog import read_tlog
from heliform.protocol import Mode

__all__ = ["FORMATION_MODE", "formation_series", "leader_track", "mission_metrics", "write_mission_timeseries"]

FORMATION_MODE = int(Mode.FORMATION)  # HELIFORM_FORMATION_STATUS.mode (heliform's own numbering)


def formation_series(tlog_dir: Path, followers: list[int]) -> dict[int, np.ndarray]:
    """Per follower, ``(k, 3)`` rows of (link time s, formation error m, mode) from its tlog's
    HELIFORM_FORMATION_STATUS, sorted by time (an empty array when the log is missing)."""
    series: dict[int, np.ndarray] = {}
    for sysid in followers:
        path = tlog_dir / f"vehicle_{sysid}.tlog"
        rows = []
        if path.is_file():
            for _stamp, msg in read_tlog(path, {"HELIFORM_FORMATION_STATUS"}):
                if msg.get_srcSystem() == sysid:
                    rows.append((msg.time_usec * 1e-6, msg.formation_error, msg.mode))
        data = np.array(sorted(rows), dtype=float).reshape(-1, 3)
        series[sysid] = data
    return series


def mission_metrics(series: dict[int, np.ndarray], steps: list[dict]) -> dict:
    """Formation errors by step (added to each step dict as ``formation_error_max_m``) and overall.

    Only samples in FORMATION count. Keys: ``mission_steps_ok`` ("k/n"),
    ``formation_error_max_in_formation_m``, ``formation_error_max_during_leader_path_m`` and
    ``formation_error_final_m`` (largest over the followers of each one's last FORMATION sample).
    """
    def in_formation(t0: float, t1: float) -> list[float]:
        values = []
        for data in series.values():
            if len(data):
                sel = (data[:, 0] >= t0) & (data[:, 0] <= t1) & (data[:, 2] == FORMATION_MODE)
                values.extend(v for v in data[sel, 1] if math.isfinite(v))
        return values

    path_errors: list[float] = []
    for step in steps:
        values = in_formation(step["t_start_s"], step["t_end_s"])
        step["formation_error_max_m"] = round(max(values), 4) if values else None
        if step["step"].startswith("leader_path"):
            path_errors.extend(values)
    everything = in_formation(-math.inf, math.inf)
    finals = []
    for data in series.values():
        formation = data[data[:, 2] == FORMATION_MODE] if len(data) else data
        if len(formation) and math.isfinite(formation[-1, 1]):
            finals.append(float(formation[-1, 1]))
    ok = sum(1 for s in steps if s["ok"])
    return {
        "mission_steps_ok": f"{ok}/{len(steps)}",
        "formation_error_max_in_formation_m": round(max(everything), 4) if everything else None,
        "formation_error_max_during_leader_path_m": round(max(path_errors), 4) if path_errors else None,
        "formation_error_final_m": round(max(finals), 4) if finals else None,
    }


def write_mission_timeseries(path: Path, record_path: Path, series: dict[int, np.ndarray],
                             leader_track: np.ndarray) -> None:
    """``timeseries.npz`` of a mission run: the world's ``t``, ``p_ned (K, N, 3)``, ``on_ground``;
    ``formation_<id> (k, 3)`` per follower; ``leader_track (k, 4)`` (t, p NED) from its telemetry."""
    arrays: dict[str, np.ndarray] = {}
    if record_path.exists():
        data = np.load(record_path)
        arrays.update(t=data["t"], p_ned=data["x"][:, :, 0:3], on_ground=data["on_ground"],
                      system_ids=data["system_ids"])
    for sysid, values in series.items():
        arrays[f"formation_{sysid}"] = values
    arrays["leader_track"] = leader_track
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def leader_track(tlog_dir: Path, leader_id: int) -> np.ndarray:
    """``(k, 4)`` rows (link time s, north, east, down m) of the leader's LOCAL_POSITION_NED telemetry."""
    path = tlog_dir / f"leader_{leader_id}.tlog"
    rows = []
    if path.is_file():
        for _stamp, msg in read_tlog(path, {"LOCAL_POSITION_NED"}):
            if msg.get_srcSystem() == leader_id:
                rows.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z))
    return np.array(sorted(rows), dtype=float).reshape(-1, 4)
