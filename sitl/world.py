"""The world: one process simulating a whole fleet, one MAVLink HIL link per participant.

``World(fleet)`` builds the plant exactly as the in-process runner does
(:func:`gcs_tools.sim.inprocess.run_inprocess`: the scenario's true airframe, its disturbances from
``disturbance_from_table(root, n, seed, dt)``, the same initial states), adds the ground of
:mod:`sitl.ground`, and serves one :class:`sitl.hil_link.HilLink` per follower (system ids 1..n)
plus one for the virtual leader (``fleet.leader_system_id``: no helicopter, only the clock).

Lockstep (``clock = "lockstep"``), one fleet clock; per step k, ``t_k = k dt``:

1. every participant in the lockstep set gets its messages for ``t_k`` (followers: the due
   ``HIL_SENSOR``/``HIL_GPS``/``HIL_STATE_QUATERNION``, then ``ODOMETRY``; the leader: an
   ``ODOMETRY`` of zeros with an identity quaternion). With a scenario ``[sensors] profile``
   other than ``truth``, ``HIL_SENSOR`` (every inner-loop sample: the IMU rate) and ``HIL_GPS``
   (when a fix is delivered) carry the followers' seeded sensor models (:class:`sitl.sensors.FleetSensors`),
   stamped on the sensors' clock, which starts ``PREROLL_S`` earlier: before the first step the
   world sends that pre-roll's readings of every follower held at its start state, so the
   onboard estimators align (:meth:`sitl.world_hil.HilFace.preroll`);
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

:class:`World` wires the parts, one module each: the participants' links and the waits for their
answers (:mod:`sitl.world_hil`), the clock and the stepping (:mod:`sitl.world_stepping`; several
worlds of one fleet also keep :mod:`sitl.fleet_clock`), the recorder of true states
(:mod:`sitl.world_record`), the world's own MAVLink stream to the GCS (:mod:`sitl.world_gcs`) and
the participant records (:mod:`sitl.world_participants`).
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from heliform.fleet import Fleet
from heliform.link.endpoints import SerialEndpoint
from heliform.schedule import LoopSchedule
from heliform.sensor_profiles import load_sensor_profile
from sitl.disturbances import FleetRows, disturbance_from_table
from sitl.fleet import FleetPlant
from sitl.hil_messages import Home, specific_force_body
from sitl.sensors import FleetSensors
from sitl.start_state import START_MODES, initial_states, leader_start_ned  # re-exported
from sitl.world_connect import CONNECT_STALL_S, ConnectWait
from sitl.world_gcs import GcsStream
from sitl.world_hil import HilFace
from sitl.world_participants import Participant, names, ports
from sitl.world_record import Recorder, RecordStream, save_npz, stream_path
from sitl.world_stepping import PROGRESS_S, Outcome, Stepper

if TYPE_CHECKING:
    from sitl.fleet_clock import FleetClock

__all__ = [
    "PROGRESS_S", "START_MODES", "Participant", "Recorder", "World", "initial_states", "leader_start_ned",
]

@dataclass
class _Times:
    """``perf_counter`` at run(), at the first and after the last step; ``process_time`` over the stepping."""

    run_start: float | None = None
    step_start: float | None = None
    step_end: float | None = None
    cpu_start: float = 0.0
    cpu_end: float | None = None


def _stderr(text: str) -> None:
    print(f"heli-sitl: {text}", file=sys.stderr, flush=True)


class World:
    """The fleet's plant behind one MAVLink HIL link per participant, on one clock.

    Wires the plant, the HIL face (:class:`sitl.world_hil.HilFace`), the GCS stream
    (:class:`sitl.world_gcs.GcsStream`), the clock (:class:`sitl.world_stepping.Stepper`) and
    the recorder (:class:`sitl.world_record.Recorder`), and reports the run.

    Parameters
    ----------
    fleet : Fleet
        A validated fleet file (scenario, ports, clock, timeouts, GCS endpoints, home).
    start : {"scenario", "ground"}
        ``scenario``: airborne at the scenario's initial conditions, actuators at hover trim
        (as the in-process runner); ``ground``: every vehicle on the ground below its initial
        position, level, at rest, rotor idle (zero inputs).
    connect_timeout_s : float
        Before stepping, wall seconds **without progress** (no new participant's first HEARTBEAT)
        after which the world gives up waiting (:mod:`sitl.world_connect`; default 120). Each
        participant that connects starts the count again, so a slow start is slower, not a failure.
    record_every : int
        Record every k-th plant sample (0: record nothing).
    log : callable, optional
        ``log(text)``, default: ``heli-sitl: text`` on stderr, flushed.
    serial_links : dict of int -> SerialEndpoint, optional
        Participants whose HIL link is a serial line instead of the fleet's TCP/UDP port
        (hardware in the loop). Each is checked against the link budget
        (:mod:`heliform.link_budget`): a line too slow for the configured rates raises
        ``LinkBudgetError`` with the numbers.
    clock : callable, optional
        Wall clock of the connect wait, s (default ``time.perf_counter``; a test injects one).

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

    def __init__(self, fleet: Fleet, start: str = "scenario", *, connect_timeout_s: float = CONNECT_STALL_S,
                 record_every: int = 0, log: Callable[[str], None] | None = None,
                 serial_links: dict[int, SerialEndpoint] | None = None,
                 clock: Callable[[], float] = time.perf_counter, gate: bool = False) -> None:
        if start not in START_MODES:
            raise ValueError(f"start = {start!r}: expected one of {START_MODES}")
        if not connect_timeout_s > 0.0:
            raise ValueError(f"connect_timeout_s = {connect_timeout_s}: must be > 0")
        if record_every < 0:
            raise ValueError(f"record_every = {record_every}: must be >= 0")
        self.fleet = fleet
        self.start = start
        self.connect_timeout_s = float(connect_timeout_s)
        self.clock = clock
        self.log = log or _stderr
        #: the followers this world simulates (``[world] vehicles``; all of them unless the fleet
        #: is split across worlds), in plant-row order
        self.vehicles = list(fleet.world_vehicles)
        self.dt_us = round(1e6 / fleet.scenario.plant_rate_hz)
        self.dt = self.dt_us * 1e-6
        self.airframe = fleet.scenario.true_airframe
        self.plant = _build_plant(fleet, self.vehicles, start, self.dt)
        self.schedule = LoopSchedule.from_scenario(fleet.scenario)
        warm_up_plant(self.plant)
        self.gcs_endpoints = list(fleet.gcs_addresses)
        self.home = Home(fleet.home_lat_deg, fleet.home_lon_deg, fleet.home_alt_m)
        self.gcs = GcsStream(self.gcs_endpoints)
        profile = load_sensor_profile(fleet.scenario.sensor_profile)
        #: the followers' sensor models (None for the ``truth`` profile: HIL_SENSOR/HIL_GPS carry exact values)
        self.sensors = None if profile.exact else FleetSensors(
            profile, [i - 1 for i in self.vehicles], fleet.seed, self.schedule.inner_us, g=self.airframe.g_mps2)
        self.hil = HilFace(fleet, self.vehicles, self.plant, self.home, self.airframe.g_mps2, self.gcs, self.log,
                           dict(serial_links or {}), sensors=self.sensors)
        self.participants: list[Participant] = self.hil.participants
        self.record_every = int(record_every)
        self.recorder = Recorder(len(self.vehicles)) if record_every else None
        self.outcome = Outcome()
        self.stepper = Stepper(fleet, self.plant, self.dt_us, self.airframe, self.schedule, self.hil, self.outcome,
                               self.log, self.recorder, self.record_every, self.connect_timeout_s)
        if gate and fleet.clock == "lockstep":  # (real time is the wall clock's: nothing to gate)
            from sitl.world_gate import WorldGate

            self.stepper.gate = WorldGate(self.gcs)
        self._times = _Times()
        self._opened = False
        #: the other worlds' clocks when the fleet is split across worlds (sitl.fleet_clock)
        self.fleet_clock: FleetClock | None = None

    @property
    def status(self) -> str:
        """``new``, ``running``, ``ok``, ``stopped`` or ``failed``."""
        return self.outcome.status

    @property
    def reason(self) -> str | None:
        """Why the run failed or stopped early, or None."""
        return self.outcome.reason

    @property
    def exit_code(self) -> int:
        """0, or 1 when the run failed."""
        return self.outcome.exit_code

    @property
    def t(self) -> float:
        """Current simulated time, s."""
        return self.plant.t

    # -- life cycle --------------------------------------------------------------------------------
    def open(self) -> None:
        """Bind every link and the GCS socket; OSError names the participant and the port."""
        if self._opened:
            return
        try:
            self.hil.open()
            self.gcs.open()
        except OSError:
            self.close()
            raise
        fleet = self.fleet
        if fleet.world_peers and fleet.clock == "lockstep" and self.fleet_clock is None:
            import zenoh

            from sitl.fleet_clock import FleetClock

            try:
                self.fleet_clock = FleetClock(fleet, self.schedule.outer_us)
            except zenoh.ZError as exc:
                self.close()
                raise OSError(f"fleet clock: no Zenoh router at {', '.join(fleet.zenoh_connect)}: {exc}") from None
            self.log(f"world {fleet.world_name!r}: fleet clock with {', '.join(fleet.world_peers)} "
                     f"(lookahead {fleet.world_lookahead_ticks} outer ticks)")
        self._opened = True
        listening = ", ".join(f"{p.label} {p.link.port}" for p in self.participants)
        self.log(f"world listening ({fleet.transport} {fleet.world_listen_host}): {listening}")

    def close(self) -> None:
        """Close every socket (idempotent)."""
        self.hil.close()
        self.gcs.close()
        if self.fleet_clock is not None:
            self.fleet_clock.close()
            self.fleet_clock = None
        self._opened = False

    def __enter__(self) -> World:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stop(self) -> None:
        """Ask the run to end after the current step (safe from a signal handler or another thread)."""
        self.hil.stop()

    def announce(self, text: str, exclude: Participant | None = None) -> None:
        """Log ``text`` and send it as a CRITICAL STATUSTEXT to the GCS and every other link."""
        self.hil.announce(text, exclude)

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
        times, outcome, hil = self._times, self.outcome, self.hil
        times.run_start = time.perf_counter()
        outcome.status = "running"
        try:
            if self._await_participants():
                hil.preroll()
                hil.running = True
                hil.wait_s = 0.0  # count only the waits of the stepping
                times.step_start = time.perf_counter()
                times.cpu_start = time.process_time()
                self.stepper.run(steps, times.step_start, self.fleet_clock)
                if outcome.status == "running":
                    outcome.status = "stopped" if hil.stopping else "ok"
        except BaseException as exc:
            outcome.status, outcome.exit_code = "failed", 1
            outcome.reason = f"internal error: {exc!r}"
            raise
        finally:
            hil.running = False
            times.step_end = time.perf_counter()
            times.cpu_end = time.process_time()
            with contextlib.suppress(Exception):
                self.log(self._final_line())
        return self.summary()

    def _await_participants(self) -> bool:
        """Serve the links until every participant is up (:class:`sitl.world_connect.ConnectWait`:
        fails only after ``connect_timeout_s`` wall seconds in which none came up)."""
        fleet = self.fleet
        wait = ConnectWait(self.connect_timeout_s, self.clock)
        next_note = wait.last_progress
        while True:
            missing = [p for p in self.participants if not p.link.up]
            if not missing:
                break
            if self.hil.stopping:
                self.outcome.status = "stopped"
                self.outcome.reason = "stopped while waiting for " + names(missing)
                for p in missing:
                    p.status = "missing"
                return False
            left = wait.update(len(self.participants) - len(missing))
            now = self.clock()
            if left <= 0.0:
                for p in missing:
                    p.status = "missing"
                text = f"world: {names(missing)} did not connect"
                self.announce(text)
                self.outcome.fail(wait.stalled_text(names(missing)))
                self.log(self.reason)
                return False
            if now >= next_note:
                self.log(f"waiting for {names(missing)} ({fleet.transport} {fleet.world_listen_host}, "
                         f"{ports(missing)}; not connected yet: starting or compiling kernels; "
                         f"gives up after {left:.0f} wall s more without progress)")
                next_note = now + 5.0
            self.hil.poll(max(0.0, min(left, next_note - now)))
        for p in self.participants:
            p.status = "flying"
        self.hil.lockstep = list(self.participants)
        self.log(f"all {len(self.participants)} participants up: {fleet.clock} clock"
                 + (f", speed {fleet.speed:g}" if fleet.clock == "lockstep" else "")
                 + (f", polling {fleet.spin_wait_us} us for answers" if fleet.spin_wait_us else "")
                 + f", dt {self.dt_us} us, start {self.start}")
        return True

    # -- results -----------------------------------------------------------------------------------
    def recording(self) -> dict[str, np.ndarray]:
        """Recorded samples: ``t (K,) s``, ``x (K, N, 12)`` (state at t, before the step),
        ``u (K, N, 4)`` (inputs commanded for the step from t, N and rad), ``on_ground (K, N)``,
        ``system_ids (N,)`` and ``dt_s`` (the plant step)."""
        if self.recorder is None:
            raise RuntimeError("this world records nothing (record_every = 0)")
        return self.recorder.recording(self.vehicles, self.dt)

    def stream_record(self, path: str | Path) -> None:
        """Stream every recorded sample to ``path``'s raw stream (:func:`sitl.world_record.stream_path`)
        as it is taken, so a killed world leaves all but its last simulated second
        (:meth:`save_record` turns it into the ``.npz``)."""
        if self.recorder is None:
            raise RuntimeError("this world records nothing (record_every = 0)")
        try:
            self.recorder.stream = RecordStream(stream_path(path), self.vehicles, self.dt)
        except OSError as exc:
            raise ValueError(f"--record {path}: {exc.strerror or exc}") from None

    def save_record(self, path: str | Path) -> None:
        """Write :meth:`recording` to an ``.npz`` file (and remove its stream, closed)."""
        if self.recorder is not None and self.recorder.stream is not None:
            self.recorder.stream.close()
        save_npz(path, self.recording())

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
        it waited for them, malformed clock samples; None for a world of its own), ``gate``
        (``--gate``: how often and how many wall s it held at the mission gate, bad commands; else None).
        Per-step figures are None before the first step.
        """
        steps = self.plant.steps
        now = time.perf_counter()
        tm = self._times
        start, end = tm.step_start, tm.step_end or now
        wall = end - start if start is not None else 0.0
        startup = (start or end) - tm.run_start if tm.run_start is not None else 0.0
        cpu = (tm.cpu_end or time.process_time()) - tm.cpu_start if start is not None else 0.0
        wait = self.hil.wait_s if start is not None else 0.0
        sim = steps * self.dt
        vehicles, totals = _vehicle_rows(self.participants, self.plant)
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
            "start": self.start, "dt_s": self.dt, "late_steps": self.stepper.late_steps,
            "max_late_s": self.stepper.max_late_s, "gcs_tx": self.gcs.tx,
            "gcs_errors": self.gcs.errors, "vehicles": vehicles, "counters": totals,
            "fleet_clock": None if not self.fleet.world_peers else {
                "world": self.fleet.world_name, "peers": list(self.fleet.world_peers),
                **({"waits": self.fleet_clock.waits, "wait_s": self.fleet_clock.wait_s,
                    "malformed": self.fleet_clock.malformed} if self.fleet_clock is not None else {})},
            "gate": None if (g := self.stepper.gate) is None else {
                "holds": g.holds, "hold_wall_s": g.hold_s, "malformed": g.malformed, "ignored": g.ignored},
        }

    def _final_line(self) -> str:
        s = self.summary()
        text = f"world {s['status']}: {s['steps']} steps, t = {s['sim_time_s']:.3f} s in {s['wall_s']:.3f} s"
        if s["steps"]:
            text += (f" (x{s['real_time_factor']:.2f} real time; world {s['world_us_per_step']:.1f} us/step busy,"
                     f" {s['cpu_us_per_step']:.1f} us/step CPU)")
        return text + (f"; {self.reason}" if self.reason else "")


def _build_plant(fleet: Fleet, vehicles: list[int], start: str, dt: float) -> FleetPlant:
    """The plant of ``vehicles`` (plant rows in that order) as the in-process runner builds it, ground on."""
    sc = fleet.scenario
    rows = [i - 1 for i in vehicles]
    n = len(rows)
    disturbance = disturbance_from_table(sc.root, sc.n, fleet.seed, dt)
    if n != sc.n:  # one world of several: every vehicle gets what it would in one world
        disturbance = FleetRows(disturbance, sc.n, rows)
    u0 = None if start == "scenario" else np.zeros((n, 4))
    return FleetPlant([sc.true_airframe] * n, initial_states(sc, start)[rows], dt=dt,
                      disturbance=disturbance, u0=u0, ground=True)


def _vehicle_rows(participants: list[Participant], plant: FleetPlant) -> tuple[list[dict], dict[str, int]]:
    """The summary's ``vehicles`` (one dict per participant) and ``counters`` (every link counter summed)."""
    vehicles = []
    totals: dict[str, int] = {}
    for p in participants:
        counters = p.link.counters.as_dict()
        for key, value in counters.items():
            totals[key] = totals.get(key, 0) + value
        v = {"system_id": p.system_id, "role": p.role, "status": p.status,
             "answered": p.link.counters.controls, "event_t_s": p.event_t_s, "reason": p.reason,
             "rejoins": p.rejoins,
             "on_ground": None, "z_m": None, "counters": counters}
        if p.row is not None:
            v["on_ground"] = bool(plant.on_ground[p.row])
            v["z_m"] = float(plant.x[p.row, 2])
        vehicles.append(v)
    return vehicles, totals


def warm_up_plant(plant: FleetPlant) -> None:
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


