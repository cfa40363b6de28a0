"""heli-fcs for one follower: the Part 2 controller behind the MAVLink face a GCS expects.

Per state from the world (lockstep: simulated time; real time: the wall clock):

1. automatic mode transitions (takeoff complete, landed);
2. at every outer-loop tick, share the own state over Zenoh (p, v at this tick, commanded
   acceleration of the previous outer sample); in FORMATION wait, bounded, for the
   in-neighbours' and the leader's states of the tick the ``[neighbours] tick`` rule names
   (docs/neighbours.md section 3), so a lockstep run is reproducible bit for bit:
   ``same``: this tick's (published before waiting); ``previous``: the previous tick's,
   predicted over one outer period (published after the answer to the world, so nobody
   waits on anybody inside a tick);
3. run :class:`fcs.control.vehicle.FollowerController` unchanged: on the fleet's graph in
   FORMATION, on the vehicle's own reference in TAKEOFF, HOLD and LAND;
4. answer with the inputs (zeros while disarmed).

These are the steps of the tick protocol (:class:`fcs.tick.StateSteps`): 1 and 2 up to the
wait in :meth:`VehicleService.begin`, the rest in :meth:`VehicleService.control`, the
``previous`` rule's publish in :meth:`VehicleService.after_answer`.

The service wires the parts that serve the ground, each a module of its own, into the node's
dispatch table keyed by MAVLink message id (:attr:`fcs.node.MavlinkNode.handlers`):

- :mod:`fcs.commander`: arming, mode requests and setpoints (on the pure
  :class:`fcs.modes.ModeMachine`) and the ground-station failsafe; commands follow
  conventions.md section 3 (one COMMAND_ACK each; refusals carry a STATUSTEXT saying why);
- :mod:`fcs.param_protocol`: the parameter messages over :class:`fcs.params.ParamStore`
  (every gain and rate);
- :mod:`fcs.vehicle_mission`: the mission protocol and the vehicle's own mission (mode MISSION);
- :mod:`fcs.formation_protocol`: formation changes from the ground (the heliform dialect; the
  pure part is :mod:`fcs.formation_change`), which replace the graph and reshape the slots at
  a fleet-agreed link-clock time (:meth:`VehicleService.activate_due_formation`);
- :mod:`fcs.vehicle_telemetry`: the streams, ``HELIFORM_FORMATION_STATUS`` (the vehicle's
  formation state) and the loop-timing values.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import ClassVar, TextIO

import numpy as np

from fcs.audit import AuditLog, source_of
from fcs.commander import Commander
from fcs.control.graph import CommGraph, GraphError, without_lost
from fcs.control.offsets import FormationSlots, Reshape
from fcs.control.prediction import predict_previous_tick
from fcs.control.vehicle import LEADER_FIELDS, FollowerController
from fcs.formation_change import FormationRequests
from fcs.formation_clamp import clamp_formation_inputs
from fcs.formation_protocol import FORMATION_MSG_IDS, FormationProtocol
from fcs.home import Home
from fcs.loop_timing import LoopTiming
from fcs.modes import Mode, ModeMachine
from fcs.neighbours import NeighbourLink, Plausibility
from fcs.node import MavlinkNode
from fcs.param_protocol import ParamProtocol
from fcs.params import ParamStore
from fcs.plant_link import PlantLink, PlantSample
from fcs.plant_sensing import attach_estimator
from fcs.realtime_check import GroundLoop
from fcs.shared_session import SharedSession
from fcs.vehicle_mission import VehicleMission
from fcs.vehicle_telemetry import VEHICLE_STREAMS_US, VehicleTelemetry
from heliform.controller_config import controller_tree
from heliform.fleet import Fleet
from heliform.hil import waiting_text
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["VehicleService"]

MSG = mavlink
STATUS_ARMED, STATUS_FORMATION, STATUS_HOLDING = 1, 2, 4
#: Wall seconds of a neighbour wait after which the world is told whom the vehicle waits for.
WAIT_NOTE_S = 0.2


class VehicleService(MavlinkNode):
    """The flight controller of follower ``system_id`` (1..n).

    Parameters
    ----------
    fleet : Fleet
        The fleet file.
    system_id : int
        MAVLink system id = follower index + 1.
    autostart : str, optional
        ``"formation"``: armed and in FORMATION from the first sample (scenario runs, whose
        initial state is airborne).
    log : file, optional
        Event log.
    plant : PlantLink, optional
        The link to the world (default: the fleet's port for this vehicle).
    session : SharedSession, optional
        A Zenoh session shared with the other nodes of this process (:mod:`fcs.shared_session`;
        default: a session of its own).
    audit_path : Path, optional
        The audit log (:mod:`fcs.audit`; default: none kept).
    state_source : {"truth", "ekf"}, optional
        What the vehicle flies on: ``ODOMETRY`` or the onboard estimator (:func:`fcs.plant_sensing.attach_estimator`).
    """

    default_streams_us: ClassVar[dict[int, int]] = VEHICLE_STREAMS_US

    def __init__(self, fleet: Fleet, system_id: int, autostart: str | None = None, log: TextIO | None = None,
                 plant: PlantLink | None = None, session: SharedSession | None = None,
                 audit_path: Path | None = None, state_source: str | None = None) -> None:
        scenario = fleet.scenario
        if not 1 <= system_id <= scenario.n:
            raise ValueError(f"--id {system_id}: the fleet has followers 1..{scenario.n}")
        super().__init__(fleet, system_id, scenario.nominal, log, plant)
        self.index = system_id - 1
        self.nominal = scenario.nominal
        override = scenario.table("controller") if "controller" in scenario.root else None
        self.audit = AuditLog(audit_path, system_id)
        self.params = ParamStore(controller_tree(override), fleet.params_dir / f"vehicle_{system_id}.json")
        for warning in self.params.warnings:  # a bad parameter file: defaults, said aloud
            self.statustext(warning[:150], MSG.MAV_SEVERITY_WARNING)
        self.graph = CommGraph(scenario.adjacency, scenario.leader_links)
        self.slots = FormationSlots(
            scenario.slots_ned_m, [Reshape(r.start_s, r.duration_s, r.slots_ned_m) for r in scenario.reshapes]
        )
        self.modes = ModeMachine(formation_ready=self._formation_ready)
        self.controller = self.new_controller()
        self.neighbour_ids = [int(j) + 1 for j in self.graph.in_neighbours(self.index)]
        self.uses_leader = bool(self.graph.leader[self.index] > 0)
        self.formation_clamps = 0  # formation inputs moved into the envelope (fcs.formation_clamp)
        self.formations = FormationRequests(scenario.n, fleet.leader_system_id)
        outer_us = self.params.config.rates.periods_us()[1]
        # lockstep: nobody is more than a tick or two ahead of one world, and another world of the fleet at most its
        # fleet-clock lookahead more (sitl.fleet_clock); real time: allow a second of lag
        ticks = 2 + (fleet.world_lookahead_ticks if fleet.world_peers else 0)
        ahead_us = ticks * outer_us if fleet.clock == "lockstep" else 1_000_000
        self.link = NeighbourLink(system_id, fleet, session=session, max_ahead_us=ahead_us,
                                  plausibility=Plausibility())
        # every follower hears the leader (for its formation error), but waits only for the graph's senders
        self.link.subscribe(self.neighbour_ids, leader=True)
        self.x = np.zeros(12)
        #: home, NED m: the first position the plant reports, then where the vehicle last armed (PX4's rule)
        self.home_ned: np.ndarray | None = None
        self.ground_loop = GroundLoop(self.new_controller)  # real time, on the ground (fcs.realtime_check)
        self.u = np.zeros(4)
        self.ref = np.zeros(LEADER_FIELDS)
        self.heading_hold = 0.0
        self.setpoint: np.ndarray | None = None
        self.neighbour_waits_failed = 0
        self.outer_us = self.params.config.rates.periods_us()[1]
        self.previous_rule = self.params.config.neighbour_tick == "previous"
        self._shared = np.zeros(9)  # own state for the neighbours: p, v, commanded acceleration
        self._unpublished: int | None = None  # tick whose sample after_answer publishes
        self._heard: tuple[int, np.ndarray] | None = None  # (tick, neighbour rows) last waited for
        self._lost: tuple[frozenset[int], bool] = (frozenset(), False)  # followers (0-based), leader
        #: holding because the graph lost its spanning tree, or states went missing
        self.loss_hold = False
        #: ... because states went missing (resumes when they flow again)
        self.missing_hold = False
        # follower id -> [wall s of the loss, its last seq then, restarted (None: not yet known)]
        self._lost_since: dict[int, list] = {}
        self._live_seen = -1  # the link's liveliness_version last looked at
        self.timing = {"neighbour_wait_s": 0.0, "neighbour_waits": 0}
        inner_us, outer_us, _ = self.params.config.rates.periods_us()
        self.loop_timing = {"inner": LoopTiming("inner", inner_us * 1e-6, inner_us * 1e-6),
                            "outer": LoopTiming("outer", outer_us * 1e-6, outer_us * 1e-6)}
        self._due_loops: tuple[float, bool, bool] | None = None  # (started, inner, outer) of this state
        self._prepared: tuple[int, bool, int] = (0, False, 0)  # (t_us, outer due, tick waited for) of begin
        self.state_source = attach_estimator(self.plant, fleet, state_source, inner_us, self.nominal.g_mps2, self.log)
        self._wire_ground()
        if autostart == "formation":
            self.modes.force_formation()
            self.log("autostart: armed, in FORMATION")
            self.audit_event("mode", None, None, mode="FORMATION", reason="autostart (--autostart formation)")
        elif autostart is not None:
            raise ValueError(f"autostart {autostart!r}: only 'formation'")

    def _wire_ground(self) -> None:
        """The parts that serve the ground, and their messages in the dispatch table (by MAVLink id)."""
        self.commander = Commander(self)
        self.home = Home(self)
        self.commander.add_command(MSG.MAV_CMD_DO_SET_HOME, self.home.do_set_home)
        self.telemetry_streams = VehicleTelemetry(self)
        self.param_protocol = ParamProtocol(self)
        self.formation_protocol = FormationProtocol(self)
        self.vehicle_mission = VehicleMission(self)
        for msg_id, handler in [*self.param_protocol.handlers().items(), *self.vehicle_mission.handlers().items()]:
            self.handle(handler, msg_id)
        self.handle(self.formation_protocol.on_message, *FORMATION_MSG_IDS)
        self.handle(self.commander.on_setpoint, MSG.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)
        self.handle(self.commander.on_set_mode, MSG.MAVLINK_MSG_ID_SET_MODE)
        self.handle(self.commander.guided.on_global_setpoint, MSG.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT)

    # -- controller ------------------------------------------------------------------------
    def new_controller(self) -> FollowerController:
        """A fresh controller with the current parameters (observers start from the next sample)."""
        return FollowerController(self.params.config, self.nominal, self.index, self.graph, self.slots)

    def _formation_ready(self) -> tuple[bool, str]:
        if not self.plant.up:
            return False, "plant link down"
        return True, ""

    def _start_solo(self) -> None:
        if not self.controller.solo:
            self.controller.set_solo(True)

    # -- per sample ------------------------------------------------------------------------
    def begin(self, sample: PlantSample) -> None:
        """Steps 1 and 2 up to the wait: mode transitions, and at an outer tick the own sample
        shared (published now under the ``same`` rule) and the neighbours' losses followed."""
        started = time.perf_counter()
        t_us, x = sample.t_us, sample.x
        self.x = x
        if self.home_ned is None:
            self.home_ned = x[0:3].copy()
        if self.formations.pending is not None:
            self.activate_due_formation(t_us)
        t = t_us * 1e-6
        message = self.modes.update(t, x[0:3], x[3:6])
        self.vehicle_mission.progress(t)
        if message:
            self.statustext(message)
            self.audit_event("mode", None, None, mode=self.modes.mode.name, reason=message)
        controller = self.controller
        outer_due = controller.outer_due(t_us)
        self._due_loops = (started, t_us % controller.inner_us == 0, outer_due)
        # the sample of an outer tick waited for: this one, or (previous rule) the one before
        wait_us = t_us - self.outer_us if self.previous_rule and t_us >= self.outer_us else t_us
        if outer_due:
            nearby = None
            if self.modes.mode == Mode.FORMATION and self.neighbour_ids:
                nearby = self.link.latest_neighbours(self.neighbour_ids)[0][:, 0:3]
            self.commander.check_envelope(t, x, nearby)
            self._share(t_us, x, now=wait_us == t_us)
            if self.modes.mode == Mode.FORMATION:
                self._check_conflicts(t, x)
            if self.modes.mode == Mode.FORMATION or self.loss_hold:
                self._follow_losses(t, x)
        self._prepared = (t_us, outer_due, wait_us)

    def control(self, sample: PlantSample) -> tuple[np.ndarray, bool]:
        """Steps 2 (the wait) to 4 on the state :meth:`begin` has begun (the tick protocol's order)."""
        t_us, outer_due, wait_us = self._prepared
        x = sample.x
        t = t_us * 1e-6
        controller = self.controller
        mode = self.modes.mode
        if mode == Mode.FORMATION:
            controller.solo = False
            neighbours = leader = None
            if outer_due:
                arrived = self._wait_neighbours(wait_us)
                if not arrived and self._follow_losses(t, x):  # one died while we waited
                    arrived = self.modes.mode == Mode.FORMATION and self._wait_neighbours(wait_us)
                if self.modes.mode != Mode.FORMATION:
                    pass  # the losses made it hold
                elif arrived:
                    neighbours = self.link.neighbour_array(self.neighbour_ids)
                    leader = self.link.leader_array() if self.uses_leader else np.zeros(LEADER_FIELDS)
                    if wait_us != t_us:
                        self._predict(wait_us, neighbours, leader)
                    neighbours, leader = self._clamp_formation(t, neighbours, leader)
                else:
                    self.neighbour_waits_failed += 1
                    missing = ", ".join(str(m) for m in self.link.missing() if m in self.waited_ids())
                    self.loss_hold = self.missing_hold = True  # resumes when they flow again
                    self._hold_here(t, x, f"neighbour states missing at t={t:.3f} s ({missing}): holding")
            if self.modes.mode == Mode.FORMATION:
                self.u = controller.step(t_us, x, neighbours, leader)
                return self.u, True
        if self.modes.solo:
            self._start_solo()
            p, v, a = self.modes.reference(t)
            if mode in (Mode.HOLD, Mode.TAKEOFF, Mode.MISSION):  # never fly a reference outside the envelope
                inside = self.commander.envelope().clamp(p, floor=mode != Mode.TAKEOFF)
                if not np.array_equal(inside, p):
                    p, v, a = inside, np.zeros(3), np.zeros(3)
            self.ref[0:3], self.ref[3:6], self.ref[6:9], self.ref[9] = p, v, a, self.heading_hold
            self.u = controller.step(t_us, x, None, self.ref)
            return self.u, True
        if self.rt_skips is not None:
            self.ground_loop.step(t_us, x)
        self.u = np.zeros(4)
        return self.u, self.modes.armed
    def _clamp_formation(self, t: float, neighbours: np.ndarray, leader: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The law's inputs with the formation reference inside the envelope (:mod:`fcs.formation_clamp`)."""
        nb, lead, clamped = clamp_formation_inputs(self.commander.envelope(), self.slots.sample(t)[0], self.index,
                                                   [j - 1 for j in self.neighbour_ids], neighbours,
                                                   leader if self.uses_leader else None)
        self.formation_clamps += clamped
        return nb, (lead if self.uses_leader else leader)

    # -- neighbour loss (docs/neighbours.md section 4) -------------------------------------------
    def waited_ids(self) -> list[int]:
        return [*self.neighbour_ids, *([self.fleet.leader_system_id] if self.uses_leader else [])]

    def _wait_neighbours(self, wait_us: int) -> bool:
        """Wait for the neighbours' states of ``wait_us``, at most ``NB_TIMEOUT_S`` bounded by the
        fleet's ``neighbour_timeout_s`` (shorter than the world's step timeout). A wait past
        :data:`WAIT_NOTE_S` tells the world whom it waits for (:func:`heliform.hil.waiting_text`),
        so a late answer blames the neighbour, not this vehicle (docs/world.md, "Who is blamed")."""
        waited = time.perf_counter()
        timeout = min(self.params.service("neighbour_timeout_s"), self.fleet.neighbour_timeout_s)
        senders = self.waited_ids()
        first = min(timeout, WAIT_NOTE_S)
        arrived = self.link.wait_for(wait_us, first, give_up_on_lost=True, senders=senders)
        if not arrived and timeout > first:
            missing = [m for m in self.link.missing() if m in senders]
            if missing and all(self.link.alive(m) for m in missing):  # not lost: worth the rest of the wait
                self.plant.send_statustext(waiting_text(missing, self._prepared[0]))
                arrived = self.link.wait_for(wait_us, timeout - first, give_up_on_lost=True, senders=senders)
        self.timing["neighbour_wait_s"] += time.perf_counter() - waited
        self.timing["neighbour_waits"] += 1
        return arrived

    def _follow_losses(self, t: float, x: np.ndarray) -> bool:
        """Fly the graph the live fleet still has; return True if the neighbour set changed.

        A follower whose liveliness token is gone is lost: its out-edges are dropped and the
        degree terms recomputed (``fcs.control.graph.without_lost``) when every survivor is
        still reachable from the leader; otherwise, or when the leader is lost, the vehicle
        holds where it is. A lost follower that comes back is taken back, and a vehicle that
        held only because of a loss returns to FORMATION once the graph is whole again.
        """
        version = self.link.liveliness_version
        sick = self._unhealthy(round(t * 1e6))
        if version == self._live_seen and not self._lost_since and not self.missing_hold and not sick \
                and not any(self._lost):
            return False  # no token came or went, nobody sick, no return pending: nothing to decide
        self._live_seen = version
        gone = {i - 1: "lost" for i in self.fleet.system_ids if i != self.system_id and self._is_lost(i)}
        reasons = {**{j - 1: why for j, why in sick.items() if j != self.fleet.leader_system_id}, **gone}
        lost = frozenset(reasons)
        leader = self.fleet.leader_system_id
        leader_why = "is lost" if not self.link.alive(leader) else sick.get(leader)
        leader_lost = leader_why is not None
        if (lost, leader_lost) == self._lost:
            if self.missing_hold and self.modes.mode == Mode.HOLD and self._states_flow(round(t * 1e6)):
                self.missing_hold = self.loss_hold = False
                self.modes.formation()
                self.statustext("neighbour states back: formation resumed")
                return True
            return False
        self._lost = (lost, leader_lost)
        by_reason: dict[str, list[str]] = {}
        for j in sorted(lost):
            by_reason.setdefault(reasons[j], []).append(str(j + 1))
        names = "; ".join(f"{', '.join(ids)} {why}" for why, ids in by_reason.items())
        try:
            if leader_lost:
                raise GraphError(f"the leader {leader_why}")
            graph = without_lost(self.graph, set(lost)) if lost else self.graph
        except GraphError as exc:
            if self.modes.mode == Mode.FORMATION:
                self.loss_hold = True
                because = f"follower(s) {names}: " if lost and not leader_lost else ""
                self._hold_here(t, x, f"{because}{exc}: holding")
            return True
        self._fly_graph(graph)
        if lost:
            self.statustext(f"follower(s) {names}: flying the remaining graph, neighbours {self.neighbour_ids}",
                            MSG.MAV_SEVERITY_WARNING)
        else:
            self.statustext("every follower is back: flying the full graph")
        if self.loss_hold and self.modes.mode == Mode.HOLD:
            self.loss_hold = self.missing_hold = False
            self.modes.formation()
            self.statustext("formation resumed")
        return True

    def _unhealthy(self, t_us: int) -> dict[int, str]:
        """The in-neighbours (system ids, the leader's included) the law must not follow now, with why.

        A follower whose newest sample says it is not armed, holding, or not flying FORMATION
        (landing, taking off, standing by), and any sender whose recent sample was refused as
        implausible (:class:`fcs.neighbour_store.Plausibility`), leaves the graph of this vehicle
        until its samples say it flies FORMATION again. The leader (virtual, always flying) leaves
        only for implausible states, and only for the vehicles that follow it directly.
        """
        wait_us = t_us - self.outer_us if self.previous_rule else t_us
        since_us = wait_us - 3 * self.outer_us  # refusals of ticks already waited for
        sick: dict[int, str] = {}
        for sender in self.link.subscribed:
            if sender == self.fleet.leader_system_id and not self.uses_leader:
                continue  # heard for the formation error only, not waited for (its samples may come late)
            if self.link.implausible(sender, since_us, wait_us):
                sick[sender] = "sends implausible states"
                continue
            if sender == self.fleet.leader_system_id:
                continue
            last = self.link.latest(sender)
            if last is None:
                continue  # never heard: the wait decides
            if not last.sample.armed:
                sick[sender] = "disarmed"
            elif last.sample.holding:
                sick[sender] = "holding"
            elif not last.sample.in_formation:
                sick[sender] = "not in FORMATION"
        return sick

    def _check_conflicts(self, t: float, x: np.ndarray) -> None:
        """Two different samples for one sender and time: somebody forges; hold if the law uses that sender."""
        waited = set(self.waited_ids())
        for sender, t_us in self.link.take_conflicts():
            who = "the leader" if sender == self.fleet.leader_system_id else f"follower {sender}"
            self.log(f"conflicting states from {who} for t={t_us * 1e-6:.3f} s")
            if sender in waited and self.modes.mode == Mode.FORMATION:
                self.loss_hold = self.missing_hold = False  # no automatic return: the operator decides
                self._hold_here(t, x, f"two different states from {who} for t={t_us * 1e-6:.3f} s: "
                                      "forged, holding")

    def _states_flow(self, t_us: int) -> bool:
        """Whether every sender the graph waits for has sent its sample of the previous outer tick."""
        return all(self.link.has(s, t_us - self.outer_us) for s in self.waited_ids())

    def _is_lost(self, sender: int) -> bool:
        """Whether follower ``sender`` counts as lost for the graph.

        Lost: its liveliness token is gone. When the token is back, an in-neighbour (whose
        samples this vehicle hears) is taken back at its first new sample if that sample
        continues its sequence numbers (the same process: a router restart or a link outage).
        A restarted process counts its sequence from 0 again: it comes up disarmed, on the
        ground where its helicopter fell, and its state must not pull its out-neighbours out of
        their slots, so it stays lost until a sample of it says it flies in FORMATION
        (docs/reliability.md).
        """
        now = time.monotonic()
        loss = self._lost_since.get(sender)
        if not self.link.alive(sender):
            if loss is None:
                last = self.link.latest(sender) if sender in self.link.subscribed else None
                self._lost_since[sender] = [now, last.sample.seq if last is not None else None, None]
            return True
        if loss is None:
            return False
        if sender in self.link.subscribed:
            since, seq, restarted = loss
            last = self.link.latest(sender)
            if last is None or now - last.age_s <= since:
                return True  # nothing heard from it since the loss
            if restarted is None:  # decided on its first sample after the loss
                restarted = loss[2] = seq is None or last.sample.seq <= seq
            if restarted and not last.sample.in_formation:
                return True
        del self._lost_since[sender]
        return False

    def _fly_graph(self, graph: CommGraph) -> None:
        """Fly row ``index`` of ``graph``: the controller's edges and the senders waited for."""
        self.controller.set_graph(graph)
        self.neighbour_ids = [int(j) + 1 for j in graph.in_neighbours(self.index)]
        self.uses_leader = bool(graph.leader[self.index] > 0)
        self._heard = None  # the prediction's history belongs to the old neighbour set

    def _predict(self, heard_us: int, neighbours: np.ndarray, leader: np.ndarray) -> None:
        """The previous rule: carry the states of tick ``heard_us`` to the next tick, in place."""
        before = self._heard[1] if self._heard and self._heard[0] == heard_us - self.outer_us else None
        self._heard = (heard_us, neighbours.copy())
        predict_previous_tick(neighbours, before, leader, self.outer_us * 1e-6, neighbours, leader)

    def _share(self, t_us: int, x: np.ndarray, now: bool) -> None:
        """Form this outer tick's sample; publish it now, or after the answer to the world."""
        shared = self._shared
        shared[0:6] = x[0:6]
        shared[6:9] = self.controller.a_cmd
        if now:
            self.link.publish(t_us, shared, self._status_bits())
        else:
            self._unpublished = t_us

    def on_tick(self) -> None:
        """Once per loop pass: the ground-station failsafe (:meth:`fcs.commander.Commander.check_failsafe`), and
        a HOME_POSITION when the home changed (:meth:`fcs.home.Home.on_tick`)."""
        self.commander.check_failsafe()
        self.home.on_tick()
        self.vehicle_mission.poll()

    def after_answer(self) -> None:
        if self._due_loops is not None:
            started, inner, outer = self._due_loops
            spent = self.answered_at - started  # state in -> answer out
            if inner:
                self.loop_timing["inner"].tick(started, spent)
            if outer:
                self.loop_timing["outer"].tick(started, spent)
            self._due_loops = None
        if self._unpublished is not None:
            t_us, self._unpublished = self._unpublished, None
            self.link.publish(t_us, self._shared, self._status_bits())

    def _status_bits(self) -> int:
        bits = STATUS_ARMED if self.modes.armed else 0
        if self.modes.mode == Mode.FORMATION:
            bits |= STATUS_FORMATION
        if self.modes.mode == Mode.HOLD:
            bits |= STATUS_HOLDING
        return bits

    def _hold_here(self, t: float, x: np.ndarray, why: str) -> None:
        self.controller.set_solo(True)
        self.modes.hold(t, x[0:3])
        self.heading_hold = float(x[8])
        self.statustext(why, MSG.MAV_SEVERITY_WARNING)

    # -- commands, formation changes (fcs.commander, fcs.formation_protocol) -------------------
    def on_command(self, command: int, params: list[float], msg) -> tuple[int, str]:
        """The follower's commands (:class:`fcs.commander.Commander`), each in the audit log."""
        before, controller = self.modes.mode, self.controller
        result, reason = self.commander.command(command, params)
        _, address = self.command_origin
        self.audit_event("command", address, msg, command=int(command), params=list(params), result=int(result),
                         reason=reason, mode_before=before.name, mode_after=self.modes.mode.name,
                         rebuilt_controller=self.controller is not controller)
        return result, reason

    # -- audit log, envelope (fcs.audit, fcs.envelope) ----------------------------------------
    def audit_event(self, kind: str, address, msg, **fields) -> None:
        """One line of the audit log: ``kind`` by the sender of ``msg`` at ``address`` (None: the vehicle)."""
        source = source_of(msg, address) if msg is not None else None
        self.audit.record(self.clock_us * 1e-6, kind, source, **fields)

    def source_text(self) -> str:
        """The sender of the command being handled, in words (system/component, address)."""
        msg, address = self.command_origin
        if msg is None:
            return "the vehicle"
        where = f" at {address[0]}:{address[1]}" if address else ""
        return f"system {msg.get_srcSystem()}/{msg.get_srcComponent()}{where}"

    def slot_check(self, slots_ned_m: np.ndarray) -> tuple[list[int], str] | None:
        """The formation slots under the leader's last heard position against the envelope (rule 11 of
        :mod:`fcs.formation_change`); without a leader state, the slots from the leader at the floor."""
        envelope = self.commander.envelope()
        fields, _ = self.link.latest_leader()
        leader = np.asarray(fields[0:3], dtype=float) if np.all(np.isfinite(fields[0:3])) else None
        bad, why = [], ""
        for i, slot in enumerate(slots_ned_m):
            base = leader if leader is not None else np.array([0.0, 0.0, -envelope.alt_min_m])
            refusal = envelope.refusal(base + slot)
            if refusal is not None:
                bad.append(i + 1)
                why = why or refusal
        return (bad, why) if bad else None

    def activate_due_formation(self, t_us: int) -> None:
        """Put the pending formation in force at its activation tick: new graph, slots reshaping."""
        change = self.formations.due(t_us)
        if change is None:
            return
        t = t_us * 1e-6
        current, _, _ = self.slots.sample(t)
        self.slots = FormationSlots(current.copy(), [Reshape(t, change.transition_s, change.slots_ned_m)])
        self.graph = change.graph
        self.controller.slots = self.slots
        self._fly_graph(self.graph)
        self._lost = (frozenset(), False)  # lost followers are taken out of the new graph at the next outer tick
        self._live_seen = -1
        self.statustext(f"formation {change.formation_id} in force at t={t:.3f} s, reshaping over "
                        f"{change.transition_s:g} s")

    # -- telemetry (fcs.vehicle_telemetry) ---------------------------------------------------
    def heartbeat_modes(self) -> tuple[int, int, int]:
        return self.telemetry_streams.heartbeat_modes()

    def telemetry(self, msg_id: int, time_boot_ms: int):
        return self.telemetry_streams.message(msg_id, time_boot_ms)

    def warm_up(self) -> None:
        """Compile (or load from the cache) every kernel of the controller before joining the lockstep.

        A first call compiles for seconds; in lockstep the world would time out waiting for it.
        """
        scratch = self.new_controller()
        x = np.zeros(12)
        x[2] = -10.0
        neighbours = np.zeros((len(self.neighbour_ids), 9))
        leader = np.zeros(LEADER_FIELDS)
        scratch.step(0, x, neighbours, leader)
        scratch.set_solo(True)
        scratch.step(scratch.outer_us * scratch.inner_us, x, None, leader)
        self.log("kernels ready")

    def close(self) -> None:
        waits = self.timing["neighbour_waits"]
        if waits:
            mean_us = 1e6 * self.timing["neighbour_wait_s"] / waits
            self.log(f"timing: {self.samples} states, control {self.compute_s:.3f} s, "
                     f"{waits} neighbour waits averaging {mean_us:.0f} us")
        loops = {key: timing.summary() for key, timing in self.loop_timing.items()}
        self.log("loop timing: " + json.dumps({"clock": self.fleet.clock, "skipped_states": self.skipped_states,
                                              "loops": loops}))
        if self.plant.sensing is not None:
            self.log("estimation: " + json.dumps(self.plant.sensing.summary()))
        self.audit.close()
        try:
            self.link.close()
        finally:
            super().close()
