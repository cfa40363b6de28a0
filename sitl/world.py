"""The world: one process simulating a whole fleet, one MAVLink HIL link per participant.

``World(fleet)`` builds the plant exactly as the in-process runner does
(:func:`gcs_tools.sim.inprocess.run_inprocess`: the scenario's true airframe, its disturbances from
``disturbance_from_table(root, n, seed, dt)``, the same initial states), adds the ground of
:mod:`sitl.ground`, and serves one :class:`sitl.hil_link.HilLink` per follower (system ids 1..n)
plus one for the virtual leader (``fleet.leader_system_id``: no helicopter, only the clock).

Lockstep (``clock = "lockstep"``), one fleet clock; per step k, ``t_k = k dt``:

1. every participant in the lockstep set gets its messages for ``t_k`` (followers: the due
   ``HIL_SENSOR``/``HIL_GPS``/``HIL_STATE_QUATERNION``, then ``ODOMETRY``; the leader: an
   ``ODOMETRY`` of zeros with an identity quaternion);
2. the world waits until every one of them has answered ``HIL_ACTUATOR_CONTROLS`` with
   ``time_usec == t_k`` (other times are counted as stale and ignored);
3. the followers' inputs are set from their controls (``heliform.hil.controls_to_inputs``;
   a non-finite channel holds the previous command, as the actuators' NaN guard would) and
   the plant takes one RK4 step.

A participant that does not answer within ``fleet.step_timeout_s`` wall seconds is named on
stderr and in a ``STATUSTEXT`` (CRITICAL) to every GCS endpoint and every other link; then
``on_timeout = "fail"`` ends the run (exit status 1), ``"drop"`` removes it from the lockstep
set and gives its helicopter zero inputs (it falls to the ground).

``clock = "realtime"`` paces steps by the wall clock and never waits for answers: the inputs
are the latest received (held); a participant silent for longer than ``step_timeout_s`` is
handled as above. ``speed`` paces lockstep at that many times real time (0: as fast as possible).
"""

from __future__ import annotations

import contextlib
import math
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from heliform.busy_poll import wait_readable
from heliform.config import ConfigError, key_lines
from heliform.fleet import Fleet
from heliform.hil import controls_to_inputs
from heliform.link_budget import check_budget, fleet_link_budget
from heliform.mavframe import pack_message
from heliform.schedule import LoopSchedule
from heliform.serial_port import SerialEndpoint
from sitl.disturbances import FleetRows, disturbance_from_table
from sitl.fleet import FleetPlant
from sitl.start_state import START_MODES, initial_states, leader_start_ned  # re-exported

if TYPE_CHECKING:
    from sitl.fleet_clock import FleetClock
from sitl.hil_link import (
    MSG_HIL_SENSOR,
    MSG_HIL_STATE_QUATERNION,
    WORLD_COMPONENT_ID,
    WORLD_SYSTEM_ID,
    HilLink,
    Home,
    specific_force_body,
)

__all__ = [
    "START_MODES", "Participant", "Recorder", "World", "initial_states", "leader_start_ned",
]

#: Wall seconds between progress lines on the log.
PROGRESS_S = 2.0
_ZERO_ROW = [0.0] * 12
_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL


def _fleet_error(fleet: Fleet, field_name: str, message: str) -> ConfigError:
    line = None
    with contextlib.suppress(OSError):
        line = key_lines(Path(fleet.source).read_text(encoding="utf-8")).get(field_name)
    return ConfigError(fleet.source, line, field_name, message)


@dataclass
class Participant:
    """One lockstep participant: a follower (with a helicopter row) or the virtual leader.

    Attributes
    ----------
    status : str
        ``waiting`` (not connected yet), ``flying``, ``dropped``, ``timeout`` (ended the run)
        or ``missing`` (never connected). A dropped participant whose controller connects
        again flies again (``rejoins`` counts it).
    event_t_s : float or None
        Simulated time of the (last) drop or timeout, s.
    """

    system_id: int
    role: str
    row: int | None
    link: HilLink
    status: str = "waiting"
    event_t_s: float | None = None
    reason: str | None = None
    last_tick: bytes = b""
    heard_wall: float = 0.0
    heard_count: int = 0
    used_controls: tuple | None = None
    rejoins: int = 0

    @property
    def label(self) -> str:
        """``vehicle 3`` or ``leader 100``."""
        return _label(self.role, self.system_id)


def _label(role: str, system_id: int) -> str:
    return f"{'leader' if role == 'leader' else 'vehicle'} {system_id}"


class Recorder:
    """Recorded samples in growing chunks: ``t (K,)``, ``x (K, N, 12)``, ``u (K, N, 4)``, ``on_ground (K, N)``."""

    def __init__(self, n: int, chunk: int = 4096) -> None:
        self.n = n
        self.chunk = chunk
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self._k = chunk

    def add(self, t: float, x: np.ndarray, u: np.ndarray, on_ground: np.ndarray) -> None:
        """Append one sample (copies)."""
        if self._k == self.chunk:
            n = self.n
            self._chunks.append((np.empty(self.chunk), np.empty((self.chunk, n, 12)),
                                 np.empty((self.chunk, n, 4)), np.empty((self.chunk, n), dtype=bool)))
            self._k = 0
        ct, cx, cu, cg = self._chunks[-1]
        k = self._k
        ct[k] = t
        cx[k] = x
        cu[k] = u
        cg[k] = on_ground
        self._k = k + 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples as contiguous arrays."""
        if not self._chunks:
            n = self.n
            return {"t": np.empty(0), "x": np.empty((0, n, 12)), "u": np.empty((0, n, 4)),
                    "on_ground": np.empty((0, n), dtype=bool)}
        parts = [tuple(a[: self.chunk if i < len(self._chunks) - 1 else self._k] for a in c)
                 for i, c in enumerate(self._chunks)]
        keys = ("t", "x", "u", "on_ground")
        return {key: np.concatenate([p[j] for p in parts]) for j, key in enumerate(keys)}


@dataclass
class _Schedule:
    """A message rate on the simulated clock, in whole microseconds."""

    period_us: int
    next_us: int = 0

    def due(self, t_us: int) -> bool:
        if t_us < self.next_us:
            return False
        self.next_us = t_us - t_us % self.period_us + self.period_us
        return True


@dataclass
class _Stats:
    wait_s: float = 0.0
    late_steps: int = 0
    max_late_s: float = 0.0
    gcs_tx: int = 0
    gcs_errors: int = 0


def _stderr(text: str) -> None:
    print(f"heli-sitl: {text}", file=sys.stderr, flush=True)


class World:
    """The fleet's plant behind one MAVLink HIL link per participant, on one clock.

    Parameters
    ----------
    fleet : Fleet
        A validated fleet file (scenario, ports, clock, timeouts, GCS endpoints, home).
    start : {"scenario", "ground"}
        ``scenario``: airborne at the scenario's initial conditions, actuators at hover trim
        (as the in-process runner); ``ground``: every vehicle on the ground below its initial
        position, level, at rest, rotor idle (zero inputs).
    connect_timeout_s : float
        Wall seconds to wait for every participant to connect (HEARTBEAT) before stepping.
    record_every : int
        Record every k-th plant sample (0: record nothing).
    log : callable, optional
        ``log(text)``, default: ``heli-sitl: text`` on stderr, flushed.
    serial_links : dict of int -> SerialEndpoint, optional
        Participants whose HIL link is a serial line instead of the fleet's TCP/UDP port
        (hardware in the loop). Each is checked against the link budget
        (:mod:`heliform.link_budget`): a line too slow for the configured rates raises
        ``LinkBudgetError`` with the numbers.

    Attributes
    ----------
    plant : FleetPlant
        This world's followers (``[world] vehicles``: all of them unless the fleet is split
        across worlds; rows in system-id order), with the ground on.
    participants : list of Participant
        Those followers, then the leader (if ``[world] leader``).
    dt_us : int
        Plant step, us.
    """

    def __init__(self, fleet: Fleet, start: str = "scenario", *, connect_timeout_s: float = 30.0,
                 record_every: int = 0, log: Callable[[str], None] | None = None,
                 serial_links: dict[int, SerialEndpoint] | None = None) -> None:
        if start not in START_MODES:
            raise ValueError(f"start = {start!r}: expected one of {START_MODES}")
        if not connect_timeout_s > 0.0:
            raise ValueError(f"connect_timeout_s = {connect_timeout_s}: must be > 0")
        if record_every < 0:
            raise ValueError(f"record_every = {record_every}: must be >= 0")
        self.fleet = fleet
        self.start = start
        self.connect_timeout_s = float(connect_timeout_s)
        self.log = log or _stderr
        sc = fleet.scenario
        #: the followers this world simulates (``[world] vehicles``; all of them unless the fleet
        #: is split across worlds), in plant-row order
        self.vehicles = list(fleet.world_vehicles)
        rows = [i - 1 for i in self.vehicles]
        n = len(rows)
        self.dt_us = round(1e6 / sc.plant_rate_hz)
        self.dt = self.dt_us * 1e-6
        self.airframe = sc.true_airframe
        disturbance = disturbance_from_table(sc.root, sc.n, fleet.seed, self.dt)
        if n != sc.n:  # one world of several: every vehicle gets what it would in one world
            disturbance = FleetRows(disturbance, sc.n, rows)
        u0 = None if start == "scenario" else np.zeros((n, 4))
        self.plant = FleetPlant([sc.true_airframe] * n, initial_states(sc, start)[rows], dt=self.dt,
                                disturbance=disturbance, u0=u0, ground=True)
        self._u = self.plant.u_applied.copy()
        self.schedule = LoopSchedule.from_scenario(sc)
        _warm_up(self.plant)
        self.gcs_endpoints = list(fleet.gcs_addresses)
        self.home = Home(fleet.home_lat_deg, fleet.home_lon_deg, fleet.home_alt_m)
        g = self.airframe.g_mps2
        self.participants: list[Participant] = []
        ids = [(i, "follower", row) for row, i in enumerate(self.vehicles)]
        if fleet.world_leader:
            ids.append((fleet.leader_system_id, "leader", None))
        serial_links = dict(serial_links or {})
        unknown = sorted(set(serial_links) - {sid for sid, _, _ in ids})
        if unknown:
            raise ValueError(f"--vehicle-link for system ids {unknown}: the fleet has {[sid for sid, _, _ in ids]}")
        if serial_links:
            budget = fleet_link_budget(fleet)
            for endpoint in serial_links.values():
                check_budget(budget, endpoint)  # LinkBudgetError (a ValueError) with the numbers
        for sid, role, row in ids:
            serial = serial_links.get(sid)
            link = HilLink(sid, fleet.world_listen_host, fleet.plant_port(sid), "serial" if serial else fleet.transport,
                           home=self.home, g=g, name=_label(role, sid), on_change=self._sockets_changed,
                           on_up=self._link_up, log=self.log, serial=serial, resolve=self._link_of)
            self.participants.append(Participant(sid, role, row, link))
        self._by_link = {p.link: p for p in self.participants}
        self._links = {p.system_id: p.link for p in self.participants}
        self._lockstep: list[Participant] = []
        self._rejoining = False  # a dropped participant's controller is up again
        self._sensor = _Schedule(max(1, round(1e6 / fleet.hil_sensor_hz)))
        self._gps = _Schedule(max(1, round(1e6 / fleet.hil_gps_hz)))
        self._state = _Schedule(max(1, round(1e6 / fleet.hil_state_hz)))
        self.record_every = int(record_every)
        self.recorder = Recorder(n) if record_every else None
        self._rlist: list[socket.socket] | None = None
        self._owners: dict[socket.socket, HilLink | None] = {}
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._gcs: socket.socket | None = None
        self._gcs_mav = mavlink.MAVLink(None, WORLD_SYSTEM_ID, WORLD_COMPONENT_ID)
        self._next_hb = 0.0
        self._system_status = mavlink.MAV_STATE_STANDBY
        self._stop = False
        self._running = False
        self._stats = _Stats()
        self.status = "new"
        self.reason: str | None = None
        self.exit_code = 0
        self._opened = False
        self._run_start: float | None = None  # perf_counter at run(), at the first and after the last step
        self._step_start: float | None = None
        self._step_end: float | None = None
        self._cpu_start = 0.0  # process_time over the stepping
        self._cpu_end: float | None = None
        self._next_progress = 0.0
        #: the other worlds' clocks when the fleet is split across worlds (sitl.fleet_clock)
        self.fleet_clock: FleetClock | None = None
        self._peers_heard = False

    # -- life cycle --------------------------------------------------------------------------------
    def open(self) -> None:
        """Bind every link and the GCS socket; OSError names the participant and the port."""
        if self._opened:
            return
        try:
            for p in self.participants:
                try:
                    p.link.open()
                except OSError as exc:
                    where = f"{self.fleet.transport} {self.fleet.world_listen_host}:{p.link.port}"
                    raise OSError(exc.errno, f"{p.label}: cannot listen on {where}: {exc.strerror or exc}") from None
            self._wake_r, self._wake_w = socket.socketpair()
            self._wake_r.setblocking(False)
            self._wake_w.setblocking(False)
            self._gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._gcs.setblocking(False)
        except OSError:
            self.close()
            raise
        if self.fleet.world_peers and self.fleet.clock == "lockstep" and self.fleet_clock is None:
            import zenoh

            from sitl.fleet_clock import FleetClock

            try:
                self.fleet_clock = FleetClock(self.fleet, self.schedule.outer_us)
            except zenoh.ZError as exc:
                self.close()
                raise OSError(f"fleet clock: no Zenoh router at {', '.join(self.fleet.zenoh_connect)}: {exc}") from None
            self.log(f"world {self.fleet.world_name!r}: fleet clock with {', '.join(self.fleet.world_peers)} "
                     f"(lookahead {self.fleet.world_lookahead_ticks} outer ticks)")
        self._opened = True
        self._sockets_changed()
        kind = self.fleet.transport
        ports = ", ".join(f"{p.label} {p.link.port}" for p in self.participants)
        self.log(f"world listening ({kind} {self.fleet.world_listen_host}): {ports}")

    def close(self) -> None:
        """Close every socket (idempotent)."""
        for p in self.participants:
            p.link.close()
        for s in (self._wake_r, self._wake_w, self._gcs):
            if s is not None:
                s.close()
        self._wake_r = self._wake_w = self._gcs = None
        if self.fleet_clock is not None:
            self.fleet_clock.close()
            self.fleet_clock = None
        self._opened = False
        self._rlist = None

    def __enter__(self) -> World:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stop(self) -> None:
        """Ask the run to end after the current step (safe from a signal handler or another thread)."""
        self._stop = True
        w = self._wake_w
        if w is not None:
            with contextlib.suppress(OSError):
                w.send(b"x")

    @property
    def t(self) -> float:
        """Current simulated time, s."""
        return self.plant.t

    # -- sockets -----------------------------------------------------------------------------------
    def _link_of(self, system_id: int) -> HilLink | None:
        """The link of a participant (for a shared connection, :mod:`sitl.hil_link`)."""
        return self._links.get(system_id)

    def _sockets_changed(self) -> None:
        self._rlist = None

    def _rebuild(self) -> list[socket.socket]:
        owners: dict[socket.socket, HilLink | None] = {}
        for p in self.participants:
            for s in p.link.sockets:
                owners[s] = p.link
        if self._wake_r is not None:
            owners[self._wake_r] = None
        self._owners = owners
        self._rlist = list(owners)
        return self._rlist

    def _poll(self, timeout: float, spin_s: float = 0.0) -> None:
        """Wait up to ``timeout`` s for input and handle it (polling without sleeping for the first
        ``spin_s``: :mod:`heliform.busy_poll`); sends the GCS heartbeat when due."""
        now = time.perf_counter()
        if now >= self._next_hb:
            self._heartbeat(now)
        timeout = min(timeout, self._next_hb - now)
        rlist = self._rlist if self._rlist is not None else self._rebuild()
        for p in self._lockstep:
            if p.link.has_backlog:
                p.link.flush()
        try:
            ready = wait_readable(rlist, max(0.0, timeout), spin_s)
        except (OSError, ValueError):  # a socket closed under us: rebuild next time
            self._rlist = None
            ready = []
        self._stats.wait_s += time.perf_counter() - now
        owners = self._owners
        for s in ready:
            link = owners.get(s)
            if link is not None:
                link.on_readable(s)
            elif s is self._wake_r:
                with contextlib.suppress(OSError):
                    s.recv(4096)

    def _sleep_until(self, target: float) -> None:
        while not self._stop:
            now = time.perf_counter()
            if now >= target:
                return
            self._poll(target - now)

    def _heartbeat(self, now: float) -> None:
        self._next_hb = now + 1.0
        mav = self._gcs_mav
        self._to_gcs(pack_message(mav, mav.heartbeat_encode(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID,
                                                            0, 0, self._system_status)))

    def _to_gcs(self, data: bytes) -> None:
        if self._gcs is None:
            return
        for addr in self.gcs_endpoints:
            try:
                self._gcs.sendto(data, addr)
                self._stats.gcs_tx += 1
            except OSError:
                self._stats.gcs_errors += 1

    def announce(self, text: str, exclude: Participant | None = None) -> None:
        """Log ``text`` and send it as a CRITICAL STATUSTEXT to the GCS and every other link."""
        self.log(text)
        mav = self._gcs_mav
        self._to_gcs(pack_message(mav, mav.statustext_encode(_CRITICAL, text[:50].encode("ascii", "replace"))))
        for p in self.participants:
            if p is not exclude and p.link.connected:
                p.link.statustext(_CRITICAL, text)

    def _link_up(self, link: HilLink) -> None:
        p = self._by_link[link]
        if self._running:
            self.log(f"{p.label}: controller up again at t={self.t:.3f} s")
            if p in self._lockstep and not link.answered and p.last_tick:
                link.send(p.last_tick)  # it missed this step's messages
            elif p.status == "dropped":
                self._rejoining = True  # taken back at the next step (_admit_rejoined)
        else:
            self.log(f"{p.label}: up (HEARTBEAT seen)")

    # -- the run -----------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> dict:
        """Wait for every participant, then step until ``duration_s`` simulated seconds or :meth:`stop`.

        Parameters
        ----------
        duration_s : float, optional
            Simulated seconds to run (rounded to whole steps); None runs until :meth:`stop`.

        Returns
        -------
        dict
            The summary (see :meth:`summary`); :attr:`exit_code` is 0 unless the run failed.
        """
        if duration_s is not None and not duration_s > 0.0:
            raise ValueError(f"duration_s = {duration_s}: must be > 0")
        self.open()
        steps = None if duration_s is None else round(duration_s / self.dt)
        self._run_start = time.perf_counter()
        self.status = "running"
        try:
            if self._await_participants():
                self._running = True
                self._system_status = mavlink.MAV_STATE_ACTIVE
                self._stats.wait_s = 0.0  # count only the waits of the stepping
                self._step_start = time.perf_counter()
                self._next_progress = self._step_start + PROGRESS_S
                self._cpu_start = time.process_time()
                if self.fleet.clock == "lockstep":
                    self._run_lockstep(steps)
                else:
                    self._run_realtime(steps)
                if self.status == "running":
                    self.status = "stopped" if self._stop else "ok"
        except BaseException as exc:
            self.status, self.exit_code = "failed", 1
            self.reason = f"internal error: {exc!r}"
            raise
        finally:
            self._running = False
            self._step_end = time.perf_counter()
            self._cpu_end = time.process_time()
            with contextlib.suppress(Exception):
                self.log(self._final_line())
        return self.summary()

    def _fail(self, reason: str) -> None:
        self.status, self.exit_code, self.reason = "failed", 1, reason

    def _await_participants(self) -> bool:
        fleet = self.fleet
        now = time.perf_counter()
        deadline = now + self.connect_timeout_s
        next_note = now
        while True:
            missing = [p for p in self.participants if not p.link.up]
            if not missing:
                break
            if self._stop:
                self.status = "stopped"
                self.reason = "stopped while waiting for " + _names(missing)
                for p in missing:
                    p.status = "missing"
                return False
            now = time.perf_counter()
            if now >= deadline:
                for p in missing:
                    p.status = "missing"
                text = f"world: {_names(missing)} did not connect"
                self.announce(text)
                self._fail(f"{_names(missing)} did not connect within {self.connect_timeout_s:g} s")
                self.log(self.reason)
                return False
            if now >= next_note:
                self.log(f"waiting for {_names(missing)} ({fleet.transport} {fleet.world_listen_host}, "
                         f"{_ports(missing)}; {deadline - now:.0f} s left)")
                next_note = now + 5.0
            self._poll(min(deadline, next_note) - now)
        for p in self.participants:
            p.status = "flying"
        self._lockstep = list(self.participants)
        self.log(f"all {len(self.participants)} participants up: {self.fleet.clock} clock"
                 + (f", speed {fleet.speed:g}" if fleet.clock == "lockstep" else "")
                 + (f", polling {fleet.spin_wait_us} us for answers" if fleet.spin_wait_us else "")
                 + f", dt {self.dt_us} us, start {self.start}")
        return True

    def _due(self, t_us: int) -> list[Participant]:
        """The participants that need the state of ``t_us`` (heliform.schedule): followers when one
        of their loops runs, the leader at the outer ticks. The others hold their inputs."""
        if self.fleet.exchange == "every_step":
            return self._lockstep
        follower = self.schedule.follower_due(t_us)
        leader = self.schedule.leader_due(t_us)
        return [p for p in self._lockstep if (leader if p.row is None else follower)]

    def _send_ticks(self, t_us: int, expect: int | None, due: list[Participant]) -> None:
        plant = self.plant
        sensor = self._sensor.due(t_us)
        gps = self._gps.due(t_us)
        state = self._state.due(t_us)
        a_rows = None
        if (sensor or state) and any(p.link.sends(MSG_HIL_SENSOR) or p.link.sends(MSG_HIL_STATE_QUATERNION)
                                     for p in due if p.row is not None):
            d = plant.derivative_now()
            a = d[:, 3:6]
            a[plant.on_ground] = 0.0  # the ground holds it: no acceleration
            a_rows = a.tolist()
        rows = plant.x.tolist()
        for p in due:  # a shared connection takes its links' messages of this tick in one write
            p.link.cork()
        for p in due:
            link = p.link
            link.expect(expect)
            if p.row is None:
                p.last_tick = link.tick(t_us, _ZERO_ROW)
            else:
                p.last_tick = link.tick(t_us, rows[p.row], a_rows[p.row] if a_rows else None,
                                        sensor=sensor, gps=gps, state=state)
        for p in due:
            p.link.uncork()

    def _set_inputs(self) -> None:
        u = self._u
        af = self.airframe
        for p in self._lockstep:
            if p.row is None:
                continue
            c = p.link.controls
            if c is p.used_controls:
                continue
            p.used_controls = c
            row = controls_to_inputs(c, af)
            if not p.link.controls_finite:  # a non-finite channel holds the previous command
                for j in range(4):
                    if not math.isfinite(c[j]):
                        row[j] = u[p.row, j]
            u[p.row] = row

    def _drop(self, p: Participant, t_s: float, reason: str) -> None:
        p.status, p.event_t_s, p.reason = "dropped", t_s, reason
        self._lockstep.remove(p)
        p.link.expect(None)
        if p.row is not None:
            self._u[p.row] = 0.0

    def _admit_rejoined(self, t_us: int) -> None:
        """Take back dropped participants whose controller is up again (a restarted heli-fcs).

        The participant gets states again from this step on, in its original place in the
        lockstep; its helicopter is wherever the drop left it (on the ground, after a fall) and
        keeps zero inputs until the controller answers. Flying again is the operator's call: a
        restarted heli-fcs starts disarmed (docs/reliability.md).
        """
        self._rejoining = False
        back = [p for p in self.participants if p.status == "dropped" and p.link.up]
        if not back:
            return
        for p in back:
            p.status = "flying"
            p.used_controls = p.link.controls  # the dead controller's last command is not applied again
            p.rejoins += 1
            p.heard_wall, p.heard_count = time.perf_counter(), p.link.counters.controls
            p.link.expect(None)
            self.log(f"{p.label} rejoined at t={t_us / 1e6:.3f} s")
            self.announce(f"world: {p.label} rejoined at t={t_us / 1e6:.3f} s", exclude=p)
        self._lockstep = [p for p in self.participants if p.status == "flying"]

    def _silent(self, late: list[Participant], t_us: int) -> bool:
        """Handle participants that did not answer in time; False ends the run."""
        t_s = t_us / 1e6
        timeout = self.fleet.step_timeout_s
        why = {id(p): "did not answer" if p.link.up else "disconnected" for p in late}
        for p in late:
            self.announce(f"world: {p.label} {why[id(p)]} at t={t_s:.3f} s", exclude=p)
            self.log(f"{p.label}: no HIL_ACTUATOR_CONTROLS for t={t_s:.6f} s within {timeout:g} s"
                     f" ({why[id(p)]}); on_timeout = {self.fleet.on_timeout}")
        if self.fleet.on_timeout == "fail":
            for p in late:
                p.status, p.event_t_s, p.reason = "timeout", t_s, why[id(p)]
            self._fail(f"{_names(late)} did not answer at t={t_s:.3f} s (step_timeout_s = {timeout:g})")
            return False
        for p in late:
            self._drop(p, t_s, why[id(p)])
            self.log(f"{p.label} dropped at t={t_s:.3f} s" + (": zero inputs, it falls" if p.row is not None else ""))
        if not self._lockstep:
            self._fail(f"no participant left at t={t_s:.3f} s")
            return False
        return True

    def _progress(self) -> None:
        """A progress line on the log every ``PROGRESS_S`` wall seconds ("t = X s", parsed by launchers)."""
        now = time.perf_counter()
        if now >= self._next_progress:
            self._next_progress = now + PROGRESS_S
            wall = now - self._step_start
            self.log(f"t = {self.plant.t:.3f} s, x{self.plant.t / wall:.2f} real time" if wall > 0 else
                     f"t = {self.plant.t:.3f} s")

    def _record(self, k: int) -> None:
        rec = self.recorder
        if rec is not None and k % self.record_every == 0:
            rec.add(self.plant.t, self.plant.x, self._u, self.plant.on_ground)

    def _integrate(self, k: int) -> int:
        """Apply the latest inputs, record step ``k``, integrate it; return ``k + 1``."""
        self._set_inputs()
        self._record(k)
        self.plant.step(self._u)
        k += 1
        if not k % 32:  # often enough that a slowed world still logs its progress
            self._progress()
        return k

    def _run_lockstep(self, steps: int | None) -> None:
        plant = self.plant
        dt_us = self.dt_us
        speed = self.fleet.speed
        timeout = self.fleet.step_timeout_s
        t0 = self._step_start
        k = plant.steps
        outer_us = self.schedule.outer_us
        spin_s = self.fleet.spin_wait_us * 1e-6  # poll for the answers before sleeping (heliform.busy_poll)
        while k != steps and not self._stop:
            t_us = k * dt_us
            if self.fleet_clock is not None and t_us % outer_us == 0 and not self._keep_fleet_clock(t_us):
                return
            if self._rejoining:
                self._admit_rejoined(t_us)
            due = self._due(t_us)
            if due:
                self._send_ticks(t_us, t_us, due)
            deadline = time.perf_counter() + timeout
            while due:
                late = [p for p in due if not p.link.answered]
                if not late:
                    break
                if self._stop:  # SIGINT/SIGTERM while waiting: end without this step
                    return
                now = time.perf_counter()
                if now >= deadline:
                    if not self._silent(late, t_us):
                        return
                    break
                self._poll(deadline - now, spin_s)
            if speed > 0.0:  # the clock reaches t_{k+1} no earlier than wall t_{k+1} / speed
                self._sleep_until(t0 + (t_us + dt_us) * 1e-6 / speed)
                if self._stop:
                    break
            k = self._integrate(k)

    def _keep_fleet_clock(self, t_us: int) -> bool:
        """Several worlds: say this one is at ``t_us``, and wait while a peer is too far behind.

        Until every peer has been heard the wait is the connect timeout (the others may still
        be starting); after, ``step_timeout_s``. A peer still behind then ends the run, named
        (a world cannot be dropped: its vehicles would be lost to everyone)."""
        clock = self.fleet_clock
        clock.reached(t_us)
        if not self._peers_heard:
            self._peers_heard = len(clock.heard()) == len(clock.peers)
        if not clock.behind(t_us):
            return True
        timeout = self.fleet.step_timeout_s if self._peers_heard else self.connect_timeout_s
        waited = time.perf_counter()
        late = []
        while not self._stop:
            late = clock.wait(t_us, min(0.1, timeout))
            if not late or time.perf_counter() - waited >= timeout:
                break
            self._poll(0.0)  # keep the links and the GCS heartbeat served meanwhile
        if self._stop:
            return False
        if not late:
            return True
        names = ", ".join(f"world {w!r}" for w in late)
        text = f"world: {names} behind at t={t_us / 1e6:.3f} s (fleet clock, {timeout:g} s)"
        self.announce(text)
        self.log(text)
        self._fail(f"{names} did not keep the fleet clock at t={t_us / 1e6:.3f} s")
        return False

    def _run_realtime(self, steps: int | None) -> None:
        plant = self.plant
        dt = self.dt
        timeout = self.fleet.step_timeout_s
        t0 = self._step_start
        for p in self._lockstep:
            p.heard_wall, p.heard_count = t0, p.link.counters.controls
        k = plant.steps
        while k != steps and not self._stop:
            t_us = k * self.dt_us
            if self._rejoining:
                self._admit_rejoined(t_us)
            self._send_ticks(t_us, None, self._due(t_us))
            target = t0 + (k + 1) * dt
            self._sleep_until(target)
            if self._stop:
                break
            now = time.perf_counter()
            late_by = now - target
            if late_by > dt:
                self._stats.late_steps += 1
            self._stats.max_late_s = max(self._stats.max_late_s, late_by)
            silent = []
            for p in self._lockstep:
                count = p.link.counters.controls
                if count != p.heard_count:
                    p.heard_count, p.heard_wall = count, now
                elif now - p.heard_wall > timeout:
                    silent.append(p)
            if silent and not self._silent(silent, t_us):
                return
            k = self._integrate(k)

    # -- results -----------------------------------------------------------------------------------
    def recording(self) -> dict[str, np.ndarray]:
        """Recorded samples: ``t (K,) s``, ``x (K, N, 12)`` (state at t, before the step),
        ``u (K, N, 4)`` (inputs commanded for the step from t, N and rad), ``on_ground (K, N)``,
        ``system_ids (N,)`` and ``dt_s`` (the plant step)."""
        if self.recorder is None:
            raise RuntimeError("this world records nothing (record_every = 0)")
        out = self.recorder.arrays()
        out["system_ids"] = np.array(self.vehicles)
        out["dt_s"] = np.array(self.dt)
        return out

    def save_record(self, path: str | Path) -> None:
        """Write :meth:`recording` to an ``.npz`` file."""
        np.savez(path, **self.recording())

    def summary(self) -> dict:
        """The run's outcome as a JSON-ready dict.

        Keys: ``status`` (ok, stopped, failed), ``exit_code``, ``reason``, ``culprits`` (system
        ids that timed out, were dropped or never connected), ``steps``, ``sim_time_s``,
        ``wall_s`` (stepping), ``startup_s``, ``real_time_factor``, ``us_per_step``,
        ``world_us_per_step`` (the world's own work: wall minus time blocked waiting),
        ``wait_us_per_step``, ``cpu_us_per_step`` (CPU time of the world process per step),
        ``clock``, ``speed``, ``transport``, ``start``, ``dt_s``, ``late_steps``, ``max_late_s``
        (realtime), ``gcs_tx``, ``gcs_errors``, ``vehicles`` (one dict per participant:
        ``system_id``, ``role``, ``status``, ``answered``, ``event_t_s``, ``reason``,
        ``on_ground``, ``z_m``, ``counters``), ``counters`` (every link counter summed) and
        ``fleet_clock`` (several worlds: this world's name, its peers, how often and how long
        it waited for them, malformed clock samples; None for a world of its own).
        Per-step figures are None before the first step.
        """
        steps = self.plant.steps
        now = time.perf_counter()
        start, end = self._step_start, self._step_end or now
        wall = end - start if start is not None else 0.0
        startup = (start or end) - self._run_start if self._run_start is not None else 0.0
        cpu = (self._cpu_end or time.process_time()) - self._cpu_start if start is not None else 0.0
        wait = self._stats.wait_s if start is not None else 0.0
        sim = steps * self.dt
        vehicles = []
        totals: dict[str, int] = {}
        for p in self.participants:
            counters = p.link.counters.as_dict()
            for key, value in counters.items():
                totals[key] = totals.get(key, 0) + value
            v = {"system_id": p.system_id, "role": p.role, "status": p.status,
                 "answered": p.link.counters.controls, "event_t_s": p.event_t_s, "reason": p.reason,
                 "rejoins": p.rejoins,
                 "on_ground": None, "z_m": None, "counters": counters}
            if p.row is not None:
                v["on_ground"] = bool(self.plant.on_ground[p.row])
                v["z_m"] = float(self.plant.x[p.row, 2])
            vehicles.append(v)
        culprits = [p.system_id for p in self.participants
                    if p.status in ("timeout", "dropped", "missing") or p.rejoins]
        per = 1e6 / steps if steps else math.nan
        return {
            "status": self.status, "exit_code": self.exit_code, "reason": self.reason, "culprits": culprits,
            "steps": steps, "sim_time_s": sim, "wall_s": wall, "startup_s": startup,
            "real_time_factor": sim / wall if wall > 0 else None,
            "us_per_step": _num(wall * per), "world_us_per_step": _num(max(0.0, wall - wait) * per),
            "wait_us_per_step": _num(wait * per), "cpu_us_per_step": _num(cpu * per),
            "clock": self.fleet.clock, "speed": self.fleet.speed, "transport": self.fleet.transport,
            "start": self.start, "dt_s": self.dt, "late_steps": self._stats.late_steps,
            "max_late_s": self._stats.max_late_s, "gcs_tx": self._stats.gcs_tx,
            "gcs_errors": self._stats.gcs_errors, "vehicles": vehicles, "counters": totals,
            "fleet_clock": None if not self.fleet.world_peers else {
                "world": self.fleet.world_name, "peers": list(self.fleet.world_peers),
                **({"waits": self.fleet_clock.waits, "wait_s": self.fleet_clock.wait_s,
                    "malformed": self.fleet_clock.malformed} if self.fleet_clock is not None else {})},
        }

    def _final_line(self) -> str:
        s = self.summary()
        text = f"world {s['status']}: {s['steps']} steps, t = {s['sim_time_s']:.3f} s in {s['wall_s']:.3f} s"
        if s["steps"]:
            text += (f" (x{s['real_time_factor']:.2f} real time; world {s['world_us_per_step']:.1f} us/step busy,"
                     f" {s['cpu_us_per_step']:.1f} us/step CPU)")
        return text + (f"; {self.reason}" if self.reason else "")


def _warm_up(plant: FleetPlant) -> None:
    """Compile (or load) the plant's kernels now, not in the first lockstep step.

    A spare one-vehicle plant takes a step (actuators, RK4, ground); the real plant's
    derivative samples the disturbance at its current time, which does not advance it.
    """
    spare = FleetPlant(plant.airframes[:1], plant.x[:1].copy(), dt=plant.dt, u0=plant.u_applied[:1], ground=True)
    spare.step(plant.u_applied[:1].copy())
    a_ned = plant.derivative_now()[0, 3:6].tolist()
    specific_force_body(plant.x[0].tolist(), a_ned, 9.81, np.zeros((3, 3)))


def _num(value: float) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    return value if math.isfinite(value) else None


def _names(ps: list[Participant]) -> str:
    """``vehicle 2``, ``vehicles 2, 4 and leader 100``."""
    followers = [str(p.system_id) for p in ps if p.role != "leader"]
    parts = []
    if followers:
        word = "vehicle" if len(followers) == 1 else "vehicles"
        parts.append(f"{word} {', '.join(followers)}")
    parts += [p.label for p in ps if p.role == "leader"]
    return " and ".join(parts)


def _ports(ps: list[Participant]) -> str:
    return "port" + ("s " if len(ps) > 1 else " ") + ", ".join(str(p.link.port) for p in ps)


