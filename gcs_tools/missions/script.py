"""Mission scripts: what a ground-station operator does, step by step, as data (TOML).

A mission is a list of steps, each one ``heli-gcs`` command or a wait, flown through a
:class:`gcs_tools.station.ground_station.GroundStation` (the same MAVLink the command line speaks)::

    [mission]
    name = "demo"
    description = "arm, take off, wedge, leader path, line, land"
    followers = 4              # optional: refuse to start with another number of followers
    on_failure = "land"        # land (default), hold or none: what a failed step leaves behind

    [[step]]
    action = "arm"

    [[step]]
    action = "takeoff"
    alt_m = 10.0

    [[step]]
    action = "wait"
    until = "mode"
    mode = "HOLD"
    timeout_s = 40.0

========================  ===========================================================================
action                    fields (defaults)
========================  ===========================================================================
``arm``, ``disarm``,      ``ids`` (every follower)
``land``, ``hold``
``takeoff``               ``alt_m``; ``ids``
``mode``                  ``mode`` (HOLD, FORMATION, LAND); ``ids``
``param``                 ``name``, ``value``; ``ids``
``formation``             ``shape`` (line, wedge, square, circle or a file), ``spacing_m`` (4),
                          ``graph`` (current; chain, star, tree or a file), ``at`` ("+2"),
                          ``transition_s`` (5), ``down_m`` (0)
``leader_goto``           ``north_m``, ``east_m``, ``down_m``; ``speed_mps`` (the leader's)
``leader_circle``         ``radius_m``, ``speed_mps``, ``ramp_s`` (5)
``leader_figure8``        ``a_m`` (10), ``b_m`` (6), ``speed_mps`` (1), ``ramp_s`` (5)
``leader_path``           ``waypoints_ned_m`` and ``speed_mps``, or ``file`` (a path file); ``wait`` (true)
``wait``                  ``seconds``; or ``until`` = ``mode`` (with ``mode``), ``formed`` (every follower
                          in FORMATION, no reshape pending or moving, error under ``tolerance_m``, 0.3)
                          or ``disarmed``; ``timeout_s`` (60)
========================  ===========================================================================

Times (``seconds``, ``timeout_s``, ``at``) are on the fleet's link clock: simulated seconds in
lockstep, whatever the pacing. With a gated lockstep world (:mod:`gcs_tools.missions.world_gate`,
what ``heli-fleet up --mission`` and ``heli-fleet demo`` run) every step acts while the world holds
at a simulated time, and waits look at the fleet every :data:`~gcs_tools.missions.world_gate.QUANTUM_S`
simulated seconds: the same mission file and seed fly the same run. Files named in steps are
relative to the mission file. Every field is validated on load; an error names the file, the line
and the field.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from gcs_tools.missions.deadline import STALL_S, raw_link_time_us
from gcs_tools.missions.world_gate import QUANTUM_S, MissionGate
from gcs_tools.station.formation_shapes import GRAPHS, SHAPES, load_path
from gcs_tools.station.ground_station import Answer, FleetUnreachableError, GroundStation
from heliform.config import Table
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode

__all__ = ["ACTIONS", "Mission", "MissionRunner", "Step", "StepResult", "load_mission", "shipped_mission"]

M = mavlink
FOLLOWER_ACTIONS = ("arm", "disarm", "land", "hold", "takeoff", "mode", "param")
LEADER_ACTIONS = ("leader_goto", "leader_circle", "leader_figure8", "leader_path")
ACTIONS = (*FOLLOWER_ACTIONS, "formation", *LEADER_ACTIONS, "wait")
WAITS = ("mode", "formed", "disarmed")
ON_FAILURE = ("land", "hold", "none")
LINK_SILENCE_S = 5.0
"""Seconds without a heartbeat from any follower after which a step fails (fleet gone): simulated
seconds of the link clock in lockstep (with the wall-clock stall guard of
:data:`gcs_tools.missions.deadline.STALL_S`), wall seconds in real time."""


@dataclass(frozen=True)
class Step:
    """One validated step: ``action`` and its fields (units in the names), where it was written."""

    index: int
    action: str
    args: dict
    line: int | None

    @property
    def label(self) -> str:
        """``takeoff alt_m=10`` for messages."""
        shown = {k: v for k, v in self.args.items() if k not in ("waypoints_ned_m",)}
        if "waypoints_ned_m" in self.args:
            shown["waypoints"] = len(self.args["waypoints_ned_m"])
        return " ".join([self.action, *(f"{k}={_short(v)}" for k, v in shown.items())])


def _short(value: object) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return ",".join(map(str, value))
    return str(value)


@dataclass(frozen=True)
class Mission:
    """A validated mission script."""

    name: str
    description: str
    followers: int | None
    on_failure: str
    steps: list[Step]
    source: str


def shipped_mission(name: str) -> Path:
    """Path of a mission shipped with the package (``heliform/missions/<name>.toml``)."""
    return Path(str(resources.files("heliform") / "missions" / f"{name}.toml"))


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file.

    Raises
    ------
    heliform.config.ConfigError
        The first problem, with file, line and field.
    """
    path = Path(path)
    root = Table.from_file(path)
    root.reject_unknown({"mission", "step"})
    head = root.table("mission")
    head.reject_unknown({"name", "description", "followers", "on_failure"})
    followers = head.integer("followers", 0, ge=0, le=64) or None
    tables = root.tables("step")
    if not tables:
        raise root.error("step", "a mission needs at least one [[step]]")
    steps = [_step(k, t, path.parent) for k, t in enumerate(tables)]
    return Mission(head.string("name", path.stem), head.string("description", ""), followers,
                   head.string("on_failure", "land", choices=ON_FAILURE), steps, str(path))


def _ids(t: Table) -> list[int] | None:
    if "ids" not in t:
        return None
    ids = t.vector("ids")
    if not ids or any(v != int(v) or not 1 <= v <= 64 for v in ids):
        raise t.error("ids", f"= {t.data['ids']!r}: follower system ids 1..64")
    return [int(v) for v in ids]


def _step(k: int, t: Table, base: Path) -> Step:
    action = t.string("action", choices=ACTIONS)
    common = {"action", "ids"} if action in FOLLOWER_ACTIONS else {"action"}
    args: dict = {}
    if action in FOLLOWER_ACTIONS and (ids := _ids(t)) is not None:
        args["ids"] = ids

    def allow(*names: str) -> None:
        t.reject_unknown(common | set(names))

    if action in ("arm", "disarm", "land", "hold"):
        allow()
    elif action == "takeoff":
        allow("alt_m")
        args["alt_m"] = t.number("alt_m", gt=0.0, le=500.0)
    elif action == "mode":
        allow("mode")
        args["mode"] = t.string("mode", choices=("HOLD", "FORMATION", "LAND"))
    elif action == "param":
        allow("name", "value")
        args["name"], args["value"] = t.string("name"), t.number("value")
    elif action == "formation":
        allow("shape", "spacing_m", "graph", "at", "transition_s", "down_m")
        shape = t.string("shape")
        if shape.endswith(".toml"):
            shape = str(_resolve(t, "shape", shape, base))
        elif shape not in SHAPES:
            raise t.error("shape", f"= {shape!r}: one of {', '.join(SHAPES)} or a .toml file")
        graph = t.string("graph", "current")
        if graph.endswith(".toml"):
            graph = str(_resolve(t, "graph", graph, base))
        elif graph not in (*GRAPHS, "current"):
            raise t.error("graph", f"= {graph!r}: one of {', '.join(GRAPHS)}, current or a .toml file")
        at = t.string("at", "+2").strip()
        try:
            float(at[1:] if at.startswith("+") else at)
        except ValueError:
            raise t.error("at", f"= {at!r}: +S (seconds from now) or S (link time)") from None
        args.update(shape=shape, spacing_m=t.number("spacing_m", 4.0, gt=0.0, le=1000.0), graph=graph, at=at,
                    transition_s=t.number("transition_s", 5.0, gt=0.0, le=600.0), down_m=t.number("down_m", 0.0))
    elif action == "leader_goto":
        allow("north_m", "east_m", "down_m", "speed_mps")
        args.update(north_m=t.number("north_m"), east_m=t.number("east_m"), down_m=t.number("down_m"))
        if "speed_mps" in t:
            args["speed_mps"] = t.number("speed_mps", gt=0.0, le=20.0)
    elif action == "leader_circle":
        allow("radius_m", "speed_mps", "ramp_s")
        args.update(radius_m=t.number("radius_m", gt=0.0), speed_mps=t.number("speed_mps"),
                    ramp_s=t.number("ramp_s", 5.0, ge=0.0))
    elif action == "leader_figure8":
        allow("a_m", "b_m", "speed_mps", "ramp_s")
        args.update(a_m=t.number("a_m", 10.0, gt=0.0), b_m=t.number("b_m", 6.0, gt=0.0),
                    speed_mps=t.number("speed_mps", 1.0, gt=0.0), ramp_s=t.number("ramp_s", 5.0, ge=0.0))
    elif action == "leader_path":
        allow("waypoints_ned_m", "speed_mps", "file", "wait")
        if "file" in t:
            if "waypoints_ned_m" in t:
                raise t.error("file", "give either file or waypoints_ned_m, not both")
            points, speed = load_path(_resolve(t, "file", t.string("file"), base))
            args["file"] = t.string("file")
        else:
            points = np.array(t.matrix("waypoints_ned_m"), dtype=float)
            if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
                raise t.error("waypoints_ned_m", f"has shape {points.shape}, expected (k, 3) with k >= 1")
            speed = t.number("speed_mps", gt=0.0, le=20.0)
        args.update(waypoints_ned_m=points.tolist(), speed_mps=speed, wait=t.boolean("wait", True))
    else:  # wait
        allow("seconds", "until", "mode", "tolerance_m", "timeout_s")
        if ("seconds" in t) == ("until" in t):
            raise t.error("seconds" if "seconds" in t else "until", "a wait needs exactly one of seconds or until")
        if "seconds" in t:
            args["seconds"] = t.number("seconds", ge=0.0, le=3600.0)
        else:
            until = args["until"] = t.string("until", choices=WAITS)
            if until == "mode":
                args["mode"] = t.string("mode", choices=tuple(m.name for m in Mode))
            if until == "formed":
                args["tolerance_m"] = t.number("tolerance_m", 0.3, gt=0.0)
            args["timeout_s"] = t.number("timeout_s", 60.0, gt=0.0, le=3600.0)
    return Step(k, action, args, t.line())


def _resolve(t: Table, key: str, name: str, base: Path) -> Path:
    path = Path(name) if Path(name).is_absolute() else base / name
    if not path.is_file():
        raise t.error(key, f"= {name!r}: no such file ({path})")
    return path


@dataclass
class StepResult:
    """How one step went: link-clock times (s), wall seconds, what the vehicles answered."""

    index: int
    label: str
    line: int | None
    ok: bool = False
    t_start_s: float = 0.0
    t_end_s: float = 0.0
    wall_s: float = 0.0
    answers: list[str] = field(default_factory=list)
    detail: str = ""

    def as_dict(self) -> dict:
        return {"index": self.index, "step": self.label, "line": self.line, "ok": self.ok,
                "t_start_s": round(self.t_start_s, 3), "t_end_s": round(self.t_end_s, 3),
                "wall_s": round(self.wall_s, 3), "answers": self.answers, "detail": self.detail}


class MissionRunner:
    """Fly a :class:`Mission` through a ground station.

    Parameters
    ----------
    gs : GroundStation
        Connected to the fleet (its followers discovered).
    mission : Mission
    say : callable
        Receives one line per event (step started, answered, done, failed) for the console.
    status : callable, optional
        Called about twice a wall second during waits with a one-line fleet summary (live view).
    should_stop : callable, optional
        Polled while waiting; True ends the mission (Ctrl-C in the launcher).
    lockstep : bool
        The fleet's clock is lockstep: a silent follower is judged on the link clock (simulated s),
        and only a link clock that does not advance for ``stall_s`` wall seconds is a stall.
    stall_s : float
        Lockstep: wall seconds without the link clock advancing that fail a wait.
    clock : callable, optional
        Wall clock, s (default ``time.monotonic``).
    gate : MissionGate, optional
        A gated lockstep world: every step acts while it holds, and waits advance it by
        :data:`~gcs_tools.missions.world_gate.QUANTUM_S` simulated seconds at a time (None: the
        world runs on its own and the waits pump wall time).
    """

    def __init__(self, gs: GroundStation, mission: Mission, say: Callable[[str], None],
                 status: Callable[[str], None] | None = None,
                 should_stop: Callable[[], bool] | None = None, lockstep: bool = False,
                 stall_s: float = STALL_S, clock: Callable[[], float] = time.monotonic,
                 gate: MissionGate | None = None) -> None:
        self.gs = gs
        self.gate = gate
        self.lockstep, self.stall_s, self.clock = lockstep, stall_s, clock
        self._heard: dict[int, tuple[float, int]] = {}  # follower -> (heartbeat_wall, link us then)
        self._progress = (0, clock())  # (newest link stamp, wall time it was first seen)
        self.mission = mission
        self.say = say
        self.status = status
        self.should_stop = should_stop or (lambda: False)
        self.results: list[StepResult] = []
        self.followers: list[int] = []
        self._last_status = 0.0
        self._formation_id: int | None = None  # the last formation this mission put in force

    # -- the whole mission ---------------------------------------------------------------------
    def run(self) -> bool:
        """Fly every step in order; stop at the first that fails (then apply ``on_failure``).

        Returns True when every step succeeded. :attr:`results` holds one entry per step tried.
        """
        gs = self.gs
        self.followers = gs.followers()
        expected = self.mission.followers
        if expected is not None and len(self.followers) != expected:
            raise FleetUnreachableError(f"mission {self.mission.name!r} is for {expected} followers; "
                                        f"heard {len(self.followers)}: {self.followers}")
        if not self.followers:
            raise FleetUnreachableError("no follower heard")
        for step in self.mission.steps:
            result = StepResult(step.index, step.label, step.line, t_start_s=gs.link_time_us() * 1e-6)
            self.results.append(result)
            self.say(f"[t={result.t_start_s:7.2f} s] step {step.index + 1}/{len(self.mission.steps)}: {step.label}")
            started = time.monotonic()
            try:
                if self.should_stop():  # Ctrl-C or a dead process between two steps
                    raise _StoppedError
                result.ok, result.detail = self._do(step, result)
            except _StoppedError:
                result.ok, result.detail = False, "stopped"
            except (FleetUnreachableError, ValueError) as exc:  # ConfigError is a ValueError
                result.ok, result.detail = False, str(exc)
            result.t_end_s = gs.link_time_us() * 1e-6
            result.wall_s = time.monotonic() - started
            if not result.ok:
                self.say(f"[t={result.t_end_s:7.2f} s] step {step.index + 1} failed: {result.detail}")
                self._on_failure()
                return False
            if result.detail:
                self.say(f"[t={result.t_end_s:7.2f} s]   {result.detail}")
        return True

    def _on_failure(self) -> None:
        what = self.mission.on_failure
        if what == "none" or self.should_stop():
            return
        flying = [s for s in self.followers if s in self.gs.vehicles and self.gs.vehicles[s].armed]
        if not flying:
            return
        answers = self.gs.action.land(flying) if what == "land" else self.gs.action.hold(flying)
        self.say(f"on_failure = {what}: " + "; ".join(a.describe() for a in answers))

    # -- one step --------------------------------------------------------------------------------
    def _answered(self, result: StepResult, answers: list[Answer]) -> tuple[bool, str]:
        result.answers = [a.describe() for a in answers]
        bad = [a for a in answers if not a.accepted]
        if bad:
            return False, "; ".join(a.describe() for a in bad)
        return True, f"accepted by {', '.join(str(a.system_id) for a in answers)}"

    def _do(self, step: Step, result: StepResult) -> tuple[bool, str]:
        gs, a = self.gs, step.args
        ids = a.get("ids", self.followers)
        if step.action in FOLLOWER_ACTIONS:
            gs.require(ids)
        action = step.action
        if action == "arm":
            return self._answered(result, gs.action.arm(ids))
        if action == "disarm":
            return self._answered(result, gs.action.disarm(ids))
        if action == "takeoff":
            return self._answered(result, gs.action.takeoff(ids, a["alt_m"]))
        if action == "land":
            return self._answered(result, gs.action.land(ids))
        if action == "hold":
            return self._answered(result, gs.action.hold(ids))
        if action == "mode":
            return self._answered(result, gs.action.set_mode(ids, Mode[a["mode"]]))
        if action == "param":
            return self._answered(result, [gs.param.set(s, a["name"], a["value"]) for s in ids])
        if action == "formation":
            return self._formation(step, result)
        if action in LEADER_ACTIONS:
            return self._leader(step, result)
        return self._wait(step)

    def _formation(self, step: Step, result: StepResult) -> tuple[bool, str]:
        from fcs.control.graph import GraphError
        from gcs_tools.station.fleet_commands import formation_order, send_formation

        a = step.args
        order = formation_order(self.gs, self.followers, a["shape"], a["spacing_m"], a["graph"], a["at"],
                                a["transition_s"], a["down_m"])
        try:
            order.graph()
        except GraphError as exc:
            return False, f"graph refused before sending: {exc}"
        ok, detail = self._answered(result, send_formation(self.gs, order))
        if ok:
            self._formation_id = self.gs.formation.last_id
            detail += f"; formation {self.gs.formation.last_id} in force at t={order.activation_us / 1e6:.2f} s"
        return ok, detail

    def _leader(self, step: Step, result: StepResult) -> tuple[bool, str]:
        from gcs_tools.station.fleet_commands import fly_leader_path

        gs, a = self.gs, step.args
        gs.leader()  # raises FleetUnreachableError before any step of a leader that is not heard
        if step.action == "leader_goto":
            answers = []
            if "speed_mps" in a:
                answers = gs.leader_path.set_speed(a["speed_mps"])
                if not all(x.accepted for x in answers):
                    return self._answered(result, answers)
            return self._answered(result, [*answers, gs.leader_path.goto([a["north_m"], a["east_m"], a["down_m"]])])
        if step.action == "leader_circle":
            return self._answered(result, gs.leader_path.circle(a["radius_m"], a["speed_mps"], a["ramp_s"]))
        if step.action == "leader_figure8":
            return self._answered(result, gs.leader_path.figure8(a["a_m"], a["b_m"], a["speed_mps"], a["ramp_s"]))
        points = np.array(a["waypoints_ned_m"], dtype=float)

        def reached(k: int) -> None:
            self.say(f"[t={gs.link_time_us() * 1e-6:7.2f} s]   leader: waypoint {k + 1}/{len(points)} reached")

        try:
            run = fly_leader_path(gs, points, a["speed_mps"], a["wait"], reached, pump=self._pump_or_stop)
        except _StoppedError:
            return False, "stopped"
        result.answers = [x.describe() for x in run.answers]
        if not run.completed:
            return False, run.reason
        return True, f"{len(run.reached)} of {len(points)} waypoints reached" if a["wait"] else "path started"

    def _wait(self, step: Step) -> tuple[bool, str]:
        gs, a = self.gs, step.args
        start = gs.link_time_us()
        if "seconds" in a:
            end_us, until, timeout = start + int(a["seconds"] * 1e6), None, a["seconds"]
        else:
            until, timeout = a["until"], a["timeout_s"]
            end_us = start + int(timeout * 1e6)
        while True:
            if self.should_stop():
                return False, "stopped"
            if until is not None:
                done, why = self._condition(step)
                if done:
                    return True, why
            now = gs.link_time_us()
            if now >= end_us:
                if until is None:
                    return True, ""
                return False, f"not {until} within {timeout:g} s: {self._condition(step)[1]}"
            silence = self.silence()
            if silence:
                return False, silence
            self._pump_with_status(min(QUANTUM_S, (end_us - now) * 1e-6))

    def silence(self) -> str:
        """Why the fleet counts as gone ("" while it does not): no follower heard for
        :data:`LINK_SILENCE_S` (link-clock seconds in lockstep, wall seconds in real time), or in
        lockstep the link clock not advancing for ``stall_s`` wall seconds."""
        gs = self.gs
        if not self.lockstep:
            if min((gs.vehicles[s].heartbeat_age_s() for s in self.followers), default=math.inf) > LINK_SILENCE_S:
                return f"no follower heard for {LINK_SILENCE_S:g} s"
            return ""
        now_wall, link_us = self.clock(), raw_link_time_us(gs.vehicles)
        if link_us > self._progress[0]:
            self._progress = (link_us, now_wall)
        for s in self.followers:
            v = gs.vehicles.get(s)
            if v is not None and v.heartbeat is not None and self._heard.get(s, (None,))[0] != v.heartbeat_wall:
                self._heard[s] = (v.heartbeat_wall, link_us)
        newest = max((us for _, us in self._heard.values()), default=None)
        if newest is not None and link_us - newest > LINK_SILENCE_S * 1e6:
            return f"no follower heard for {LINK_SILENCE_S:g} simulated s (link clock t={link_us / 1e6:.1f} s)"
        if now_wall - self._progress[1] >= self.stall_s:
            return (f"no progress for {self.stall_s:g} wall s: the fleet's link clock stalled at "
                    f"t={self._progress[0] / 1e6:.1f} s")
        return ""

    def _condition(self, step: Step) -> tuple[bool, str]:
        """(met, the state in words) of a wait's ``until``."""
        a = step.args
        vs = [self.gs.vehicles[s] for s in self.followers]
        until = a["until"]
        if until == "mode":
            off = [f"{v.system_id}:{v.mode}" for v in vs if v.mode != a["mode"]]
            return not off, f"every follower in {a['mode']}" if not off else f"not yet in {a['mode']}: {', '.join(off)}"
        if until == "disarmed":
            armed = [str(v.system_id) for v in vs if v.armed]
            return not armed, "every follower disarmed" if not armed else f"still armed: {', '.join(armed)}"
        busy = M.HELIFORM_FORMATION_FLAGS_PENDING | M.HELIFORM_FORMATION_FLAGS_TRANSITION
        errors, waiting = [], []
        for v in vs:
            f = v.formation
            if (v.mode != "FORMATION" or f is None or f.flags & busy or not math.isfinite(f.formation_error)
                    or (self._formation_id is not None and f.formation_id != self._formation_id)):
                waiting.append(str(v.system_id))
            else:
                errors.append(float(f.formation_error))
        worst = max(errors, default=math.nan)
        if not waiting and worst < a["tolerance_m"]:
            return True, f"formed: largest formation error {worst:.3f} m"
        return False, (f"waiting for {', '.join(waiting)}" if waiting else f"largest formation error {worst:.3f} m")

    # -- live view --------------------------------------------------------------------------------
    def _pump_with_status(self, seconds: float) -> None:
        """Receive for ``seconds``: wall seconds, or with a gate simulated seconds of the world."""
        if self.gate is not None:
            self.gate.advance(seconds)
        else:
            self.gs.pump(seconds)
        now = time.monotonic()
        if self.status is not None and now - self._last_status >= 0.5:
            self._last_status = now
            self.status(self.fleet_line())

    def _pump_or_stop(self, seconds: float) -> None:
        self._pump_with_status(seconds)
        if self.should_stop():
            raise _StoppedError

    def fleet_line(self) -> str:
        """One line: link time, each follower's mode and formation error, the leader's position."""
        parts = [f"t={self.gs.link_time_us() * 1e-6:7.2f} s"]
        for s in self.followers:
            v = self.gs.vehicles.get(s)
            if v is None:
                continue
            f = v.formation
            alt = f" alt {-v.position_ned_m[2]:.1f}" if v.position_ned_m is not None else ""
            err = f" err {f.formation_error:.2f}" if f is not None and math.isfinite(f.formation_error) \
                and v.mode == "FORMATION" else ""
            parts.append(f"{s}:{v.mode}{alt}{err}")
        leader = self.gs.vehicles.get(100)
        if leader is not None and leader.position_ned_m is not None:
            p = leader.position_ned_m
            parts.append(f"leader N {p[0]:.1f} E {p[1]:.1f} alt {-p[2]:.1f} (m)")
        return "  ".join(parts)


class _StoppedError(Exception):
    """Raised out of a wait inside :func:`fly_leader_path` when the mission is stopped."""
