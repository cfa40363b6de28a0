"""The fleet as the web view shows it: JSON frames built from ground-station snapshots (pure).

A *frame* is one picture of the fleet at one time. The live source (a
:class:`gcs_tools.station.ground_station.GroundStation`, :mod:`gcs_tools.web.server`) and the replay of a
recorded run (:mod:`gcs_tools.web.replay`) both produce the rows of
:meth:`gcs_tools.station.ground_station.GroundStation.snapshot` (what ``heli-gcs status --json`` prints);
:func:`build_frame` turns such rows into the frame the page draws, so the page cannot tell the two
apart except by its controls. The keys are listed in ``docs/web.md``.

Frames: positions are metres, NED from home (north, east, down); the page draws north up, east
to the right, and altitude as ``-down``. Headings are degrees clockwise from north (0..360).

Each vehicle's fence is its ``GF_*`` parameters as the ground station heard them (PARAM_VALUE),
never assumed: :func:`fence_view` gives the limits (None for those not heard) and
:func:`fence_status` checks the position against the limits heard with
:meth:`fcs.envelope.Envelope.refusal`, the vehicle's own check.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections import deque
from collections.abc import Iterable, Mapping, Sequence

from fcs.envelope import Envelope, EnvelopeAction
from gcs_tools.station.ground_station import HEARTBEAT_LOST_S
from heliform.mavlink import heliform_dialect as mavlink
from heliform.param_table import LEADER_PARAMS, PARAMS

__all__ = [
    "ERROR_WINDOW_S",
    "FENCE_PARAMS",
    "LEADER_FENCE_PARAMS",
    "LOST_AFTER_S",
    "NEAR_FENCE_M",
    "SILENT_AFTER_S",
    "ErrorHistory",
    "build_frame",
    "fence_status",
    "fence_view",
    "heading_deg",
    "no_vehicle_message",
    "vehicle_view",
]

SILENT_AFTER_S = 3.0
"""A vehicle is shown LOST when nothing at all has been heard from it for this many seconds (its
position and attitude stream at 10 Hz of link time, so even a fleet at a tenth of real time
sends one every second), or when its heartbeat is older than :data:`HEARTBEAT_LOST_S`, 4.5 s
(``heli-gcs status``'s rule: the 1 Hz heartbeat follows the link clock, so 3 s of heartbeat
would flicker on a fleet slower than real time)."""
LOST_AFTER_S = HEARTBEAT_LOST_S
ERROR_WINDOW_S = 60.0
"""The formation-error chart shows this many seconds back from the frame's time."""
FENCE_PARAMS = tuple(p.name for p in PARAMS if p.name.startswith("GF_"))
"""A follower's envelope parameters (:mod:`fcs.envelope`), which the live view reads from each vehicle."""
LEADER_FENCE_PARAMS = tuple(p.name for p in LEADER_PARAMS if p.name.startswith("GF_"))
"""The virtual leader's: floor, ceiling and horizontal fence of its reference."""
NEAR_FENCE_M = 2.0
"""A vehicle is *near* its fence within this many metres of a floor, ceiling or horizontal limit."""
_FENCE_KEYS = {"GF_ALT_MIN": "alt_min_m", "GF_ALT_MAX": "alt_max_m", "GF_MAX_HOR_DIST": "max_hor_dist_m",
               "GF_MIN_SEP": "min_sep_m"}
_FLOOR_MODES = ("HOLD", "FORMATION", "MISSION")  # where the vehicle applies GF_ALT_MIN (fcs.commander)
_FRESH = mavlink.HELIFORM_FORMATION_FLAGS_NEIGHBOURS_FRESH
_LEADER_HEARD = mavlink.HELIFORM_FORMATION_FLAGS_LEADER_HEARD


def heading_deg(attitude_rad: Sequence[float] | None) -> float | None:
    """Heading from (roll, pitch, yaw) in rad: yaw as degrees clockwise from north, in [0, 360).

    Returns None without an attitude or with a non-finite yaw.
    """
    if attitude_rad is None or len(attitude_rad) < 3 or not math.isfinite(attitude_rad[2]):
        return None
    return round(math.degrees(attitude_rad[2]) % 360.0, 2)


def _flag(flags: int | None, bit: int) -> bool | None:
    return None if flags is None else bool(flags & bit)


def fence_view(params: Mapping[str, float] | None) -> dict | None:
    """The fence of one vehicle from the parameters heard from it.

    Parameters
    ----------
    params : mapping of str to float, optional
        Parameter values by name (``VehicleState.params``); only ``GF_*`` are read.

    Returns
    -------
    dict or None
        ``alt_min_m``, ``alt_max_m`` (floor and ceiling, m above the ground), ``max_hor_dist_m``
        (radius around home, m), ``min_sep_m`` (m), ``action`` (``GF_ACTION``'s name: WARN, HOLD,
        LAND, RTL); each None while its parameter is not heard (or not a finite, known value).
        None when no ``GF_*`` parameter is heard at all: the fence is unknown.
    """
    params = params or {}

    def value(name: str) -> float | None:
        x = params.get(name)
        return float(x) if x is not None and math.isfinite(x) else None

    fence = {key: value(name) for name, key in _FENCE_KEYS.items()}
    action = value("GF_ACTION")
    fence["action"] = None if action is None else {a.value: a.name for a in EnvelopeAction}.get(int(action))
    return fence if any(v is not None for v in fence.values()) else None


def _envelope(fence: dict) -> Envelope:
    """An :class:`Envelope` of the limits heard; a limit not heard checks nothing."""
    def limit(key: str, none: float) -> float:
        return none if fence[key] is None else fence[key]

    return Envelope(limit("alt_min_m", -math.inf), limit("alt_max_m", math.inf), limit("max_hor_dist_m", math.inf),
                    limit("min_sep_m", 0.0), EnvelopeAction.WARN)


def fence_status(fence: dict | None, position_ned_m: Sequence[float] | None, mode: str = "?", armed: bool = False,
                 others_ned_m: Sequence[Sequence[float]] = ()) -> tuple[str, str | None]:
    """Where a vehicle is against its fence: ``(status, reason)``.

    Parameters
    ----------
    fence : dict or None
        :func:`fence_view`.
    position_ned_m : (3,) float, optional
        m, NED from home.
    mode : str
        The vehicle's mode: the floor counts as the vehicle applies it, armed in HOLD,
        FORMATION or MISSION (not in TAKEOFF, LAND, RTL, nor on the ground).
    armed : bool
    others_ned_m : (M, 3) float
        The other vehicles' positions, m NED (for ``GF_MIN_SEP``).

    Returns
    -------
    status : str
        ``unknown`` (no fence heard, or no position), ``breach`` (outside, or closer than
        ``GF_MIN_SEP`` to another vehicle), ``near`` (inside, within :data:`NEAR_FENCE_M` of a
        limit), ``inside``.
    reason : str or None
        The limit, in the vehicle's words (:meth:`fcs.envelope.Envelope.refusal`), for a breach or near.
    """
    if fence is None or position_ned_m is None:
        return "unknown", None
    envelope = _envelope(fence)
    floor = armed and mode in _FLOOR_MODES
    breach = envelope.refusal(position_ned_m, floor=floor)
    if breach is None and len(others_ned_m):
        close = envelope.too_close(position_ned_m, others_ned_m)
        if close is not None:
            breach = f"{close[1]:.2f} m from another vehicle, below GF_MIN_SEP {envelope.min_sep_m:g} m"
    if breach is not None:
        return "breach", breach
    inner = dataclasses.replace(envelope, alt_min_m=envelope.alt_min_m + NEAR_FENCE_M,
                                alt_max_m=envelope.alt_max_m - NEAR_FENCE_M,
                                max_hor_dist_m=envelope.max_hor_dist_m - NEAR_FENCE_M)
    near = inner.refusal(position_ned_m, floor=floor)
    if near is None:
        return "inside", None
    # "28.5 m from home beyond GF_MAX_HOR_DIST 28 m" of the inner envelope: said of the vehicle's own limit
    what, _, name = re.match(r"(.*) (below|above|beyond) (GF_\w+) ", near).groups()
    return "near", f"{what}, within {NEAR_FENCE_M:g} m of {name} {fence[_FENCE_KEYS[name]]:g} m"


def vehicle_view(row: dict, leader_position_ned_m: Sequence[float] | None = None,
                 params: Mapping[str, float] | None = None, others_ned_m: Sequence[Sequence[float]] = ()) -> dict:
    """One vehicle of a frame from one snapshot row.

    Parameters
    ----------
    row : dict
        A row of :meth:`GroundStation.snapshot` (keys of ``heli-gcs status --json``); keys it
        lacks count as unknown (None).
    leader_position_ned_m : (3,) float, optional
        The leader's position, m NED. With it and the row's slot (an offset from the leader, m
        NED), ``slot_position_ned_m`` is where the vehicle's slot is now.
    params : mapping of str to float, optional
        The parameters heard from the vehicle (its ``GF_*`` make ``fence``).
    others_ned_m : (M, 3) float
        The other vehicles' positions, m NED (``GF_MIN_SEP``).

    Returns
    -------
    dict
        ``id``, ``kind``, ``mode``, ``armed``, ``lost`` (see :data:`SILENT_AFTER_S`), ``heartbeat_age_s``
        and ``last_message_age_s`` (s), ``position_ned_m``
        and ``velocity_ned_mps`` (m, m/s, NED), ``heading_deg``, ``slot_ned_m``,
        ``slot_position_ned_m``, ``formation_id``, ``formation_error_m``, ``neighbours``,
        ``in_neighbours``, ``leader_link``, ``neighbour_age_max_ms``, ``neighbours_fresh``,
        ``leader_heard``, ``link_time_s``, ``fence`` (:func:`fence_view`), ``fence_status`` and
        ``fence_reason`` (:func:`fence_status`).
    """
    link = row.get("link") or {}
    silent = link.get("last_message_age_s")
    silent = None if silent is None else float(silent)
    slot = row.get("slot_ned_m")
    slot_position = None
    if slot is not None and leader_position_ned_m is not None:
        slot_position = [round(float(a) + float(b), 3) for a, b in zip(leader_position_ned_m, slot, strict=True)]
    flags = row.get("formation_flags")
    fence = fence_view(params)
    status, reason = fence_status(fence, row.get("position_ned_m"), row.get("mode", "?"), bool(row.get("armed")),
                                  others_ned_m)
    return {
        "id": row["id"],
        "kind": row.get("kind", "follower"),
        "mode": row.get("mode", "?"),
        "armed": bool(row.get("armed", False)),
        "lost": bool(link.get("lost", False) or (silent is not None and silent > SILENT_AFTER_S)),
        "heartbeat_age_s": link.get("heartbeat_age_s"),
        "last_message_age_s": silent,
        "position_ned_m": row.get("position_ned_m"),
        "velocity_ned_mps": row.get("velocity_ned_mps"),
        "heading_deg": heading_deg(row.get("attitude_rad")),
        "slot_ned_m": slot,
        "slot_position_ned_m": slot_position,
        "formation_id": row.get("formation_id"),
        "formation_error_m": row.get("formation_error_m"),
        "neighbours": row.get("neighbours"),
        "in_neighbours": row.get("in_neighbours"),
        "leader_link": row.get("leader_link"),
        "neighbour_age_max_ms": row.get("neighbour_age_max_ms"),
        "neighbours_fresh": _flag(flags, _FRESH),
        "leader_heard": _flag(flags, _LEADER_HEARD),
        "link_time_s": row.get("link_time_s"),
        "fence": fence,
        "fence_status": status,
        "fence_reason": reason,
    }


def no_vehicle_message(source: str, rows: Sequence[dict], quiet_s: float | None = None) -> str:
    """The banner when no vehicle is heard.

    Parameters
    ----------
    source : str
        Where the view listens, e.g. ``udp 127.0.0.1:14550``.
    rows : sequence of dict
        The snapshot rows (every one lost, or none).
    quiet_s : float, optional
        Seconds the view has listened without hearing anything (when ``rows`` is empty).
    """
    if not rows:
        waited = f" for {quiet_s:.0f} s" if quiet_s is not None and quiet_s >= 1.0 else " yet"
        return (f"No vehicle heard on {source}{waited}: is the fleet up (heli-fleet up --vehicles 4) and "
                f"streaming to this address?")
    ages = [r["link"]["heartbeat_age_s"] for r in rows if (r.get("link") or {}).get("heartbeat_age_s") is not None]
    since = f" for {min(ages):.0f} s" if ages else ""
    return f"No vehicle heard on {source}{since}: all {len(rows)} nodes heard before are lost"


def build_frame(rows: Sequence[dict], t_s: float, source: str, *, link_time_s: float | None = None,
                quiet_s: float | None = None, seq: int = 0,
                params: Mapping[int, Mapping[str, float]] | None = None) -> dict:
    """The frame the page draws, from the snapshot rows of one time.

    Parameters
    ----------
    rows : sequence of dict
        :meth:`GroundStation.snapshot` rows (followers and the leader).
    t_s : float
        The frame's time on the view's clock, s (live: wall s since the server started; replay:
        link-clock s of the run).
    source : str
        What the frames come from (``udp 127.0.0.1:14550``, ``replay of DIR``).
    link_time_s : float, optional
        The fleet's link clock, s (live: :meth:`GroundStation.link_time_us`).
    quiet_s : float, optional
        Seconds listened without hearing any node (for the banner).
    seq : int
        Sequence number of the frame (the SSE event id).
    params : mapping of int to mapping, optional
        The parameters heard from each node, by system id (``VehicleState.params``): its fence.

    Returns
    -------
    dict
        ``seq``, ``t_s``, ``link_time_s``, ``source``, ``heard`` (a vehicle or the leader is not
        lost), ``message`` (the banner text, or None), ``vehicles`` (followers, by id; see
        :func:`vehicle_view`), ``leader`` (the leader's view, or None), ``counts``.
    """
    leader_row = next((r for r in rows if r.get("kind") == "leader"), None)
    # a lost leader's last position still places the slots (drawn as they were)
    leader_position = None if leader_row is None else leader_row.get("position_ned_m")
    params = params or {}
    follower_rows = [r for r in rows if r.get("kind") == "follower"]
    placed = [(r["id"], r["position_ned_m"]) for r in follower_rows  # the others heard, for GF_MIN_SEP
              if r.get("position_ned_m") is not None and not (r.get("link") or {}).get("lost")]
    followers = [vehicle_view(r, leader_position, params.get(r["id"]),
                              [p for i, p in placed if i != r["id"]]) for r in follower_rows]
    leader = vehicle_view(leader_row, params=params.get(leader_row["id"])) if leader_row is not None else None
    heard = any(not v["lost"] for v in followers) or (leader is not None and not leader["lost"])
    return {
        "seq": int(seq),
        "t_s": round(float(t_s), 3),
        "link_time_s": None if link_time_s is None else round(float(link_time_s), 3),
        "source": source,
        "heard": heard,
        "message": None if heard else no_vehicle_message(source, rows, quiet_s),
        "vehicles": followers,
        "leader": leader,
        "counts": {"followers": len(followers), "lost": sum(v["lost"] for v in followers),
                   "armed": sum(v["armed"] for v in followers)},
    }


class ErrorHistory:
    """The formation error of every follower over the last ``window_s`` of frame time.

    The live server keeps one, so a page that connects gets the last minute at once (then adds
    each frame itself).

    Parameters
    ----------
    window_s : float
        How far back to keep, s of frame time.
    """

    def __init__(self, window_s: float = ERROR_WINDOW_S) -> None:
        self.window_s = float(window_s)
        self._series: dict[int, deque[tuple[float, float]]] = {}

    def add(self, frame: dict) -> None:
        """Append each follower's formation error of ``frame`` (unknown errors are skipped) and
        forget what is older than the window."""
        t = float(frame["t_s"])
        for v in frame["vehicles"]:
            error = v.get("formation_error_m")
            if error is not None and not v["lost"]:
                self._series.setdefault(int(v["id"]), deque()).append((t, float(error)))
        horizon = t - self.window_s
        for points in self._series.values():
            while points and points[0][0] < horizon:
                points.popleft()

    def series(self) -> dict[str, list[list[float]]]:
        """``{"<id>": [[t_s, error_m], ...]}``, oldest first (JSON object keys are strings)."""
        return {str(k): [[t, e] for t, e in points] for k, points in sorted(self._series.items()) if points}

    def extend(self, frames: Iterable[dict]) -> None:
        """:meth:`add` each frame in order."""
        for frame in frames:
            self.add(frame)
