"""The world's clock: stepping the plant in lockstep with the participants, or by the wall clock.

Lockstep: per step ``k`` the due participants get the state of ``t_k = k dt``
(:meth:`sitl.world_hil.HilFace.send_ticks`), the world waits for their answers stamped ``t_k``
and the plant takes one step with their inputs. Several worlds of one fleet also keep the
fleet clock (:mod:`sitl.fleet_clock`) at every outer tick. Realtime: the wall clock paces the
steps and the inputs are the latest received. A silent participant ends the run
(``on_timeout = "fail"``) or is dropped (``"drop"``: zero inputs) and may rejoin.

Who is blamed: a follower whose answer is late because it waits for a neighbour's state says
so on its HIL link (:func:`heliform.hil.waiting_text`); the log then names the neighbour it
waits for, and the follower gets one more ``step_timeout_s`` (its own wait, ``[fleet]
neighbour_timeout_s``, is shorter than the step timeout, so it answers) instead of being dropped
in the neighbour's place.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from heliform.airframe import Airframe
from heliform.fleet import Fleet
from heliform.hil import controls_to_inputs
from heliform.schedule import LoopSchedule
from sitl.fleet import FleetPlant
from sitl.world_hil import HilFace
from sitl.world_participants import Participant, names
from sitl.world_record import Recorder

if TYPE_CHECKING:
    from sitl.fleet_clock import FleetClock
    from sitl.world_gate import WorldGate

__all__ = ["PROGRESS_S", "Outcome", "Stepper"]

#: Wall seconds between progress lines on the log.
PROGRESS_S = 2.0


@dataclass
class Outcome:
    """How the run is going: ``status`` (new, running, ok, stopped, failed), ``exit_code``, ``reason``."""

    status: str = "new"
    reason: str | None = None
    exit_code: int = 0

    def fail(self, reason: str) -> None:
        """The run failed (exit status 1) for ``reason``."""
        self.status, self.exit_code, self.reason = "failed", 1, reason


class Stepper:
    """Steps a world's plant on its clock (lockstep or realtime) with the inputs of its HIL face.

    Parameters
    ----------
    fleet : Fleet
        Clock, speed, timeouts, exchange, spin wait.
    plant : FleetPlant
    dt_us : int
        The plant step, us (``plant.dt`` is ``dt_us * 1e-6``).
    airframe : Airframe
        The airframe the controls are mapped with (``heliform.hil.controls_to_inputs``).
    schedule : LoopSchedule
        Which steps the followers' and the leader's loops run at.
    hil : HilFace
        The participants' links.
    outcome : Outcome
        Set to failed when a participant or a peer world ends the run.
    log : callable
        ``log(text)``.
    recorder : Recorder or None
        Records every ``record_every``-th step.
    connect_timeout_s : float
        The fleet clock's wait before every peer world has been heard, s.

    Attributes
    ----------
    u : ndarray, shape (N, 4)
        The inputs for the next step (N and rad, plant rows).
    late_steps, max_late_s
        Realtime: steps that ended more than one step late, the largest lateness (s).
    gate : WorldGate or None
        Lockstep: the mission gate (:mod:`sitl.world_gate`): no states of a time at or past it
        are sent until a ground station opens it further (None: no gate).
    """

    def __init__(self, fleet: Fleet, plant: FleetPlant, dt_us: int, airframe: Airframe, schedule: LoopSchedule,
                 hil: HilFace, outcome: Outcome, log: Callable[[str], None], recorder: Recorder | None,
                 record_every: int, connect_timeout_s: float) -> None:
        self.fleet = fleet
        self.plant = plant
        self.dt_us = dt_us
        self.dt = dt_us * 1e-6
        self.airframe = airframe
        self.schedule = schedule
        self.hil = hil
        self.outcome = outcome
        self.log = log
        self.recorder = recorder
        self.record_every = record_every
        self.connect_timeout_s = connect_timeout_s
        self.u = plant.u_applied.copy()
        self.late_steps = 0
        self.max_late_s = 0.0
        self._t0 = 0.0
        self._next_progress = 0.0
        self._peers_heard = False
        self.gate: WorldGate | None = None

    def run(self, steps: int | None, t0: float, fleet_clock: FleetClock | None) -> None:
        """Step until ``steps`` plant steps (None: until stopped) or a failure; ``t0`` is the
        ``perf_counter`` at the first step (pacing and progress)."""
        self._t0 = t0
        self._next_progress = t0 + PROGRESS_S
        if self.fleet.clock == "lockstep":
            self._run_lockstep(steps, fleet_clock)
        else:
            self._run_realtime(steps)

    # -- inputs and participants -------------------------------------------------------------------
    def _set_inputs(self) -> None:
        u = self.u
        af = self.airframe
        for p in self.hil.lockstep:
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
        self.hil.lockstep.remove(p)
        p.link.expect(None)
        p.link.release(f"dropped at t={t_s:.3f} s: {reason}")  # a restarted controller may take the link over
        if p.row is not None:
            self.u[p.row] = 0.0

    def _admit_rejoined(self, t_us: int) -> None:
        """Take back dropped participants whose controller is up again (a restarted heli-fcs).

        The participant gets states again from this step on, in its original place in the
        lockstep; its helicopter is wherever the drop left it (on the ground, after a fall) and
        keeps zero inputs until the controller answers. Flying again is the operator's call: a
        restarted heli-fcs starts disarmed (docs/reliability.md).
        """
        hil = self.hil
        hil.rejoining = False
        back = [p for p in hil.participants if p.status == "dropped" and p.link.up]
        if not back:
            return
        for p in back:
            p.status = "flying"
            p.used_controls = p.link.controls  # the dead controller's last command is not applied again
            p.rejoins += 1
            p.heard_wall, p.heard_count = time.perf_counter(), p.link.counters.controls
            p.link.expect(None)
            self.log(f"{p.label} rejoined at t={t_us / 1e6:.3f} s")
            hil.announce(f"world: {p.label} rejoined at t={t_us / 1e6:.3f} s", exclude=p)
        hil.lockstep = [p for p in hil.participants if p.status == "flying"]

    def _waited_for(self, p: Participant, t_us: int) -> str | None:
        """Whom ``p`` said its answer to ``t_us`` waits for (``vehicle 1, leader 100``), or None."""
        note = p.link.waiting_for
        if note is None or note[1] != t_us or not p.link.up:
            return None
        by_id = {q.system_id: q.label for q in self.hil.participants}
        return ", ".join(by_id.get(s, f"system {s}") for s in note[0])

    def _waiters(self, late: list[Participant], t_us: int) -> list[Participant]:
        """The late participants that said they wait for a neighbour's state: the neighbour is
        blamed on the log, not they (their wait is shorter than the step timeout)."""
        waiters = []
        for p in late:
            if (whom := self._waited_for(p, t_us)) is not None:
                waiters.append(p)
                self.log(f"{p.label}: its answer for t={t_us / 1e6:.6f} s waits for {whom}'s state: {whom} stalled,"
                         f" not {p.label} (waiting {self.fleet.step_timeout_s:g} s more)")
        return waiters

    def _silent(self, late: list[Participant], t_us: int) -> bool:
        """Handle participants that did not answer in time; False ends the run."""
        t_s = t_us / 1e6
        timeout = self.fleet.step_timeout_s
        why = {}
        for p in late:
            whom = self._waited_for(p, t_us)
            why[id(p)] = "disconnected" if not p.link.up else \
                "did not answer" if whom is None else f"did not answer, waiting for {whom}"
        for p in late:
            self.hil.announce(f"world: {p.label} {why[id(p)]} at t={t_s:.3f} s", exclude=p)
            self.log(f"{p.label}: no HIL_ACTUATOR_CONTROLS for t={t_s:.6f} s within {timeout:g} s"
                     f" ({why[id(p)]}); on_timeout = {self.fleet.on_timeout}")
        if self.fleet.on_timeout == "fail":
            for p in late:
                p.status, p.event_t_s, p.reason = "timeout", t_s, why[id(p)]
            self.outcome.fail(f"{names(late)} did not answer at t={t_s:.3f} s (step_timeout_s = {timeout:g})")
            return False
        for p in late:
            self._drop(p, t_s, why[id(p)])
            self.log(f"{p.label} dropped at t={t_s:.3f} s" + (": zero inputs, it falls" if p.row is not None else ""))
        if not self.hil.lockstep:
            self.outcome.fail(f"no participant left at t={t_s:.3f} s")
            return False
        return True

    def _due(self, t_us: int) -> list[Participant]:
        """The participants that need the state of ``t_us`` (heliform.schedule): followers when one
        of their loops runs, the leader at the outer ticks. The others hold their inputs."""
        if self.fleet.exchange == "every_step":
            return self.hil.lockstep
        follower = self.schedule.follower_due(t_us)
        leader = self.schedule.leader_due(t_us)
        return [p for p in self.hil.lockstep if (leader if p.row is None else follower)]

    # -- steps -------------------------------------------------------------------------------------
    def _progress(self) -> None:
        """A progress line on the log every ``PROGRESS_S`` wall seconds ("t = X s", parsed by launchers)."""
        now = time.perf_counter()
        if now >= self._next_progress:
            self._next_progress = now + PROGRESS_S
            wall = now - self._t0
            self.log(f"t = {self.plant.t:.3f} s, x{self.plant.t / wall:.2f} real time" if wall > 0 else
                     f"t = {self.plant.t:.3f} s")

    def _record(self, k: int) -> None:
        rec = self.recorder
        if rec is not None and k % self.record_every == 0:
            rec.add(self.plant.t, self.plant.x, self.u, self.plant.on_ground)

    def _integrate(self, k: int) -> int:
        """Apply the latest inputs, record step ``k``, integrate it; return ``k + 1``."""
        self._set_inputs()
        self._record(k)
        self.plant.step(self.u)
        k += 1
        if not k % 32:  # often enough that a slowed world still logs its progress
            self._progress()
        return k

    def _run_lockstep(self, steps: int | None, fleet_clock: FleetClock | None) -> None:
        plant = self.plant
        hil = self.hil
        dt_us = self.dt_us
        speed = self.fleet.speed
        timeout = self.fleet.step_timeout_s
        k = plant.steps
        outer_us = self.schedule.outer_us
        spin_s = self.fleet.spin_wait_us * 1e-6  # poll for the answers before sleeping (heliform.busy_poll)
        gate = self.gate
        while k != steps and not hil.stopping:
            t_us = k * dt_us
            if gate is not None and gate.blocks(t_us) and not self._hold(gate, t_us):
                return
            if fleet_clock is not None and t_us % outer_us == 0 and not self._keep_fleet_clock(fleet_clock, t_us):
                return
            if hil.rejoining:
                self._admit_rejoined(t_us)
            due = self._due(t_us)
            if due:
                hil.send_ticks(t_us, t_us, due)
            late = hil.wait_answers(due, timeout, spin_s)
            if late and (waiters := self._waiters(late, t_us)):
                stalled = [p for p in late if p not in waiters]
                if stalled and not self._silent(stalled, t_us):
                    return
                late = hil.wait_answers(waiters, timeout, spin_s)  # their neighbour wait is bounded: they answer
            if late is None or (late and not self._silent(late, t_us)):
                return
            if speed > 0.0:  # the clock reaches t_{k+1} no earlier than wall t_{k+1} / speed
                hil.sleep_until(self._t0 + (t_us + dt_us) * 1e-6 / speed)
                if hil.stopping:
                    break
            k = self._integrate(k)

    def _hold(self, gate: WorldGate, t_us: int) -> bool:
        """Hold before the states of ``t_us`` until the mission gate opens past it; False ends the
        run (stopped, or a stall: nobody opened it for ``gate.stall_s`` wall s). The pacing of
        ``speed`` starts again after the hold (a held world does not sprint to catch up)."""
        started = time.perf_counter()
        why = gate.hold(t_us, lambda timeout_s: self.hil.poll(timeout_s), lambda: self.hil.stopping)
        self._t0 += time.perf_counter() - started
        if why is not None:
            self.hil.announce(f"world: {why}")
            self.outcome.fail(why)
            return False
        return not self.hil.stopping

    def _keep_fleet_clock(self, clock: FleetClock, t_us: int) -> bool:
        """Several worlds: say this one is at ``t_us``, and wait while a peer is too far behind.

        Until every peer has been heard the wait is the connect timeout (the others may still
        be starting); after, ``step_timeout_s``. A peer still behind then ends the run, named
        (a world cannot be dropped: its vehicles would be lost to everyone)."""
        clock.reached(t_us)
        if not self._peers_heard:
            self._peers_heard = len(clock.heard()) == len(clock.peers)
        if not clock.behind(t_us):
            return True
        timeout = self.fleet.step_timeout_s if self._peers_heard else self.connect_timeout_s
        waited = time.perf_counter()
        late = []
        while not self.hil.stopping:
            late = clock.wait(t_us, min(0.1, timeout))
            if not late or time.perf_counter() - waited >= timeout:
                break
            self.hil.poll(0.0)  # keep the links and the GCS heartbeat served meanwhile
        if self.hil.stopping:
            return False
        if not late:
            return True
        world_names = ", ".join(f"world {w!r}" for w in late)
        text = f"world: {world_names} behind at t={t_us / 1e6:.3f} s (fleet clock, {timeout:g} s)"
        self.hil.announce(text)
        self.log(text)
        self.outcome.fail(f"{world_names} did not keep the fleet clock at t={t_us / 1e6:.3f} s")
        return False

    def _run_realtime(self, steps: int | None) -> None:
        plant = self.plant
        hil = self.hil
        dt = self.dt
        dt_us = self.dt_us
        timeout = self.fleet.step_timeout_s
        t0 = self._t0
        for p in hil.lockstep:
            p.heard_wall, p.heard_count = t0, p.link.counters.controls
        k = plant.steps
        while k != steps and not hil.stopping:
            t_us = k * dt_us
            if hil.rejoining:
                self._admit_rejoined(t_us)
            hil.send_ticks(t_us, None, self._due(t_us))
            target = t0 + (k + 1) * dt
            hil.sleep_until(target)
            if hil.stopping:
                break
            now = time.perf_counter()
            late_by = now - target
            if late_by > dt:
                self.late_steps += 1
            self.max_late_s = max(self.max_late_s, late_by)
            silent = [p for p in hil.lockstep if _silent_since(p, now, timeout)]
            if silent and not self._silent(silent, t_us):
                return
            k = self._integrate(k)


def _silent_since(p: Participant, now: float, timeout: float) -> bool:
    """Note a new answer of ``p`` at ``now``; True if it has been silent for more than ``timeout`` s."""
    count = p.link.counters.controls
    if count != p.heard_count:
        p.heard_count, p.heard_wall = count, now
        return False
    return now - p.heard_wall > timeout

