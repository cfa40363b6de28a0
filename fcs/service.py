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

Parameters (``fcs.params``) cover every gain and rate; commands follow conventions.md
section 3 (one COMMAND_ACK each; refusals carry a STATUSTEXT saying why). Formation changes
from the ground (the heliform dialect, :mod:`fcs.formation_change`) replace the graph and
reshape the slots at a fleet-agreed link-clock time; ``HELIFORM_FORMATION_STATUS`` streams the
vehicle's formation state.
"""

from __future__ import annotations

import json
import math
import time
from typing import ClassVar, TextIO

import numpy as np

from fcs.control.attitude import AttitudeController
from fcs.control.formation import FormationLaw
from fcs.control.graph import CommGraph, GraphError, without_lost
from fcs.control.offsets import FormationSlots, Reshape
from fcs.control.prediction import predict_previous_tick
from fcs.control.vehicle import LEADER_FIELDS, FollowerController
from fcs.formation_change import FormationChange, FormationRefusedError, FormationRequests, SlotRow, mask_of
from fcs.gcs_failsafe import FailsafeAction, GcsFailsafe
from fcs.loop_timing import LoopTiming
from fcs.modes import Mode, ModeMachine, RefusedError
from fcs.neighbours import NeighbourLink
from fcs.node import DEFAULT_STREAMS_US, MavlinkNode
from fcs.params import ParamError, ParamStore
from fcs.plant_link import PlantLink, PlantSample
from fcs.shared_session import SharedSession
from heliform.controller_config import controller_tree
from heliform.fleet import Fleet
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["VehicleService"]

MSG = mavlink
STATUS_ARMED, STATUS_FORMATION, STATUS_HOLDING = 1, 2, 4
FORMATION_STATUS_US = 250_000
"""Default period of HELIFORM_FORMATION_STATUS (4 Hz of link time)."""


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
    """

    default_streams_us: ClassVar[dict[int, int]] = {
        **DEFAULT_STREAMS_US, MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS: FORMATION_STATUS_US}

    def __init__(self, fleet: Fleet, system_id: int, autostart: str | None = None, log: TextIO | None = None,
                 plant: PlantLink | None = None, session: SharedSession | None = None) -> None:
        scenario = fleet.scenario
        if not 1 <= system_id <= scenario.n:
            raise ValueError(f"--id {system_id}: the fleet has followers 1..{scenario.n}")
        super().__init__(fleet, system_id, scenario.nominal, log, plant)
        self.index = system_id - 1
        self.nominal = scenario.nominal
        override = scenario.table("controller") if "controller" in scenario.root else None
        self.params = ParamStore(controller_tree(override), fleet.params_dir / f"vehicle_{system_id}.json")
        self.graph = CommGraph(scenario.adjacency, scenario.leader_links)
        self.slots = FormationSlots(
            scenario.slots_ned_m, [Reshape(r.start_s, r.duration_s, r.slots_ned_m) for r in scenario.reshapes]
        )
        self.modes = ModeMachine(formation_ready=self._formation_ready)
        self.controller = self._new_controller()
        self.neighbour_ids = [int(j) + 1 for j in self.graph.in_neighbours(self.index)]
        self.uses_leader = bool(self.graph.leader[self.index] > 0)
        self.formations = FormationRequests(scenario.n, fleet.leader_system_id)
        self.link = NeighbourLink(system_id, fleet, session=session)
        # every follower hears the leader (for its formation error), but waits only for the graph's senders
        self.link.subscribe(self.neighbour_ids, leader=True)
        self.x = np.zeros(12)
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
        self._loss_hold = False  # holding because the graph lost its spanning tree, or states went missing
        self._missing_hold = False  # ... because states went missing (resumes when they flow again)
        # follower id -> [wall s of the loss, its last seq then, restarted (None: not yet known)]
        self._lost_since: dict[int, list] = {}
        self._live_seen = -1  # the link's liveliness_version last looked at
        self.gcs_failsafe = GcsFailsafe()
        self._next_failsafe_check = 0.0
        self.timing = {"neighbour_wait_s": 0.0, "neighbour_waits": 0}
        inner_us, outer_us, _ = self.params.config.rates.periods_us()
        self.loop_timing = {"inner": LoopTiming("inner", inner_us * 1e-6, inner_us * 1e-6),
                            "outer": LoopTiming("outer", outer_us * 1e-6, outer_us * 1e-6)}
        self._due_loops: tuple[float, bool, bool] | None = None  # (started, inner, outer) of this state
        self._prepared: tuple[int, bool, int] | None = None  # (t_us, outer due, tick waited for) of prepare
        if autostart == "formation":
            self.modes.force_formation()
            self.log("autostart: armed, in FORMATION")
        elif autostart is not None:
            raise ValueError(f"autostart {autostart!r}: only 'formation'")

    # -- controller ------------------------------------------------------------------------
    def _new_controller(self) -> FollowerController:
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
    def prepare(self, sample: PlantSample) -> None:
        """Steps 1 and 2 up to the wait: mode transitions, and at an outer tick the own sample
        shared (published now under the ``same`` rule) and the neighbours' losses followed."""
        started = time.perf_counter()
        t_us, x = sample.t_us, sample.x
        self.x = x
        if self.formations.pending is not None:
            self._activate_due_formation(t_us)
        t = t_us * 1e-6
        message = self.modes.update(t, x[0:3], x[3:6])
        if message:
            self.statustext(message)
        controller = self.controller
        outer_due = controller.outer_due(t_us)
        self._due_loops = (started, t_us % controller.inner_us == 0, outer_due)
        # the sample of an outer tick waited for: this one, or (previous rule) the one before
        wait_us = t_us - self.outer_us if self.previous_rule and t_us >= self.outer_us else t_us
        if outer_due:
            self._share(t_us, x, now=wait_us == t_us)
            if self.modes.mode == Mode.FORMATION or self._loss_hold:
                self._follow_losses(t, x)
        self._prepared = (t_us, outer_due, wait_us)

    def on_sample(self, sample: PlantSample) -> tuple[np.ndarray, bool]:
        """Steps 2 (the wait) to 4 on a state :meth:`prepare` has seen (it runs it first if not)."""
        if self._prepared is None or self._prepared[0] != sample.t_us:
            self.prepare(sample)
        t_us, outer_due, wait_us = self._prepared
        self._prepared = None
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
                else:
                    self.neighbour_waits_failed += 1
                    missing = ", ".join(str(m) for m in self.link.missing() if m in self._waited_ids())
                    self._loss_hold = self._missing_hold = True  # resumes when they flow again
                    self._hold_here(t, x, f"neighbour states missing at t={t:.3f} s ({missing}): holding")
            if self.modes.mode == Mode.FORMATION:
                self.u = controller.step(t_us, x, neighbours, leader)
                return self.u, True
        if self.modes.solo:
            self._start_solo()
            p, v, a = self.modes.reference(t)
            self.ref[0:3], self.ref[3:6], self.ref[6:9], self.ref[9] = p, v, a, self.heading_hold
            self.u = controller.step(t_us, x, None, self.ref)
            return self.u, True
        self.u = np.zeros(4)
        return self.u, self.modes.armed

    # -- neighbour loss (docs/neighbours.md section 4) -------------------------------------------
    def _waited_ids(self) -> list[int]:
        return [*self.neighbour_ids, *([self.fleet.leader_system_id] if self.uses_leader else [])]

    def _wait_neighbours(self, wait_us: int) -> bool:
        waited = time.perf_counter()
        arrived = self.link.wait_for(wait_us, self.params.service("neighbour_timeout_s"), give_up_on_lost=True,
                                     senders=self._waited_ids())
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
        if version == self._live_seen and not self._lost_since and not self._missing_hold:
            return False  # no token came or went, no return pending: nothing to decide
        self._live_seen = version
        lost = frozenset(i - 1 for i in self.fleet.system_ids if i != self.system_id and self._is_lost(i))
        leader_lost = not self.link.alive(self.fleet.leader_system_id)
        if (lost, leader_lost) == self._lost:
            if self._missing_hold and self.modes.mode == Mode.HOLD and self._states_flow(round(t * 1e6)):
                self._missing_hold = self._loss_hold = False
                self.modes.formation()
                self.statustext("neighbour states back: formation resumed")
                return True
            return False
        self._lost = (lost, leader_lost)
        names = ", ".join(str(j + 1) for j in sorted(lost))
        try:
            if leader_lost:
                raise GraphError("the leader is lost")
            graph = without_lost(self.graph, set(lost)) if lost else self.graph
        except GraphError as exc:
            if self.modes.mode == Mode.FORMATION:
                self._loss_hold = True
                self._hold_here(t, x, f"{exc}: holding")
            return True
        self._fly_graph(graph)
        if lost:
            self.statustext(f"follower(s) {names} lost: flying the remaining graph, neighbours {self.neighbour_ids}",
                            MSG.MAV_SEVERITY_WARNING)
        else:
            self.statustext("every follower is back: flying the full graph")
        if self._loss_hold and self.modes.mode == Mode.HOLD:
            self._loss_hold = self._missing_hold = False
            self.modes.formation()
            self.statustext("formation resumed")
        return True

    def _states_flow(self, t_us: int) -> bool:
        """Whether every sender the graph waits for has sent its sample of the previous outer tick."""
        return all(self.link.has(s, t_us - self.outer_us) for s in self._waited_ids())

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
        """The ground-station link-loss failsafe (:mod:`fcs.gcs_failsafe`), checked every 0.1 wall s."""
        now = time.monotonic()
        if now < self._next_failsafe_check:
            return
        self._next_failsafe_check = now + 0.1
        flying = self.modes.armed and self.modes.mode in (Mode.TAKEOFF, Mode.HOLD, Mode.FORMATION)
        timeout = self.params.service("gcs_failsafe_timeout_s")
        event = self.gcs_failsafe.check(now, self.gcs.last_gcs_heartbeat, timeout, flying)
        if event == "regained":
            self.statustext("ground station link regained")
        elif event == "lost":
            action = FailsafeAction(int(self.params.service("gcs_failsafe_action")))
            t = self.clock_us * 1e-6
            why = f"ground station link lost for {timeout:g} s"
            if action == FailsafeAction.HOLD:
                self._loss_hold = self._missing_hold = False  # the pilot's failsafe: no automatic resume
                self.modes.hold(t, self.x[0:3])
                self.heading_hold = float(self.x[8])
                self.statustext(f"{why}: holding (GCS_FS_ACT 1)", MSG.MAV_SEVERITY_CRITICAL)
            elif action == FailsafeAction.LAND:
                self.modes.land(t, self.x[0:3], self.params.service("land_speed_mps"))
                self.heading_hold = float(self.x[8])
                self.statustext(f"{why}: landing (GCS_FS_ACT 2)", MSG.MAV_SEVERITY_CRITICAL)
            else:
                self.statustext(f"{why}: continuing (GCS_FS_ACT 0)", MSG.MAV_SEVERITY_WARNING)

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

    # -- commands --------------------------------------------------------------------------
    def on_command(self, command: int, params: list[float], msg) -> tuple[int, str]:
        self._loss_hold = self._missing_hold = False  # the pilot decides from here on
        t = self.clock_us * 1e-6
        altitude = -float(self.x[2])
        try:
            if command == MSG.MAV_CMD_COMPONENT_ARM_DISARM:
                if params[0] == 1.0:
                    self.modes.arm(self.plant.up)
                    self.controller = self._new_controller()
                elif params[0] == 0.0:
                    self.modes.disarm(altitude, force=params[1] == 21196.0)
                else:
                    return MSG.MAV_RESULT_DENIED, f"arm/disarm: param1 must be 0 or 1, got {params[0]}"
            elif command == MSG.MAV_CMD_NAV_TAKEOFF:
                target = params[6] if math.isfinite(params[6]) and params[6] != 0.0 else None
                if target is None and not math.isnan(params[6]):
                    target = self.params.service("takeoff_alt_m")
                if target is None:
                    return MSG.MAV_RESULT_DENIED, "takeoff refused: altitude is NaN"
                if self.modes.mode == Mode.ARMED:
                    self.controller = self._new_controller()
                self.modes.takeoff(t, self.x[0:3], float(target), self.params.service("takeoff_speed_mps"))
                self.heading_hold = float(self.x[8])
            elif command == MSG.MAV_CMD_NAV_LAND:
                self.modes.land(t, self.x[0:3], self.params.service("land_speed_mps"))
                self.heading_hold = float(self.x[8])
            elif command == MSG.MAV_CMD_DO_SET_MODE:
                return self._set_mode(params, t)
            else:
                return MSG.MAV_RESULT_UNSUPPORTED, f"command {command} is not supported"
        except RefusedError as refusal:
            return MSG.MAV_RESULT_DENIED, str(refusal)
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _set_mode(self, params: list[float], t: float) -> tuple[int, str]:
        custom = params[1]
        if not math.isfinite(custom) or custom != int(custom) or int(custom) not in Mode._value2member_map_:
            return MSG.MAV_RESULT_DENIED, f"set mode: unknown custom mode {custom}"
        mode = Mode(int(custom))
        if mode == Mode.HOLD:
            self.modes.hold(t, self.x[0:3])
            self.heading_hold = float(self.x[8])
        elif mode == Mode.FORMATION:
            self.modes.formation()
        elif mode == Mode.LAND:
            self.modes.land(t, self.x[0:3], self.params.service("land_speed_mps"))
        else:
            return MSG.MAV_RESULT_DENIED, f"set mode {mode.name}: use arm/disarm or takeoff"
        return MSG.MAV_RESULT_ACCEPTED, ""

    # -- other GCS messages ----------------------------------------------------------------
    def on_message(self, msg, address) -> None:
        kind = msg.get_type()
        if kind.startswith("HELIFORM_FORMATION_") and msg.target_system in (0, self.system_id):
            self._formation_message(kind, msg, address)
        elif kind == "PARAM_REQUEST_LIST" and msg.target_system in (0, self.system_id):
            for name in self.params.names():
                self._param_value(name, address)
        elif kind == "PARAM_REQUEST_READ" and msg.target_system in (0, self.system_id):
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            names = self.params.names()
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self._param_value(names[msg.param_index], address)
                else:
                    self.statustext(f"param read: index {msg.param_index} out of range", MSG.MAV_SEVERITY_WARNING)
            elif name.rstrip("\x00") in names:
                self._param_value(name.rstrip("\x00"), address)
            else:
                self.statustext(f"param read: unknown parameter {name!r}", MSG.MAV_SEVERITY_WARNING)
        elif kind == "PARAM_SET" and msg.target_system in (0, self.system_id):
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\x00")
            try:
                self.params.set(name, float(msg.param_value), self.modes.armed)
                self.controller = self._new_controller() if not self.modes.armed else self.controller
                self.log(f"param {name} = {self.params.value(name):g}")
            except ParamError as exc:
                self.statustext(f"param refused: {exc}"[:50], MSG.MAV_SEVERITY_WARNING)
                self.log(f"param refused: {exc}")
            if name in self.params.names():
                self._param_value(name, address)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system in (0, self.system_id):
            target = np.array([msg.x, msg.y, msg.z], dtype=float)
            if msg.coordinate_frame != MSG.MAV_FRAME_LOCAL_NED or (msg.type_mask & 0b111):
                self.statustext("setpoint refused: only LOCAL_NED positions", MSG.MAV_SEVERITY_WARNING)
                return
            try:
                self.modes.hold(self.clock_us * 1e-6, self.x[0:3], target, self.params.service("takeoff_speed_mps"))
            except RefusedError as refusal:
                self.statustext(str(refusal), MSG.MAV_SEVERITY_WARNING)
                return
            self.setpoint = target
            self.heading_hold = float(self.x[8])
            self.gcs.send(MSG.MAVLink_position_target_local_ned_message(
                self.clock_us // 1000, MSG.MAV_FRAME_LOCAL_NED, msg.type_mask, *target, 0, 0, 0, 0, 0, 0, 0, 0))

    def _param_value(self, name: str, address) -> None:
        names = self.params.names()
        value = MSG.MAVLink_param_value_message(
            name.encode(), self.params.value(name), MSG.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
        )
        self.gcs.send(value, to=address)

    # -- formation changes (heliform dialect) ----------------------------------------------
    def _transition_end_us(self) -> int:
        """When the reshape of the slots in force ends (0 if none), us of link time."""
        if not self.slots.reshapes:
            return 0
        last = self.slots.reshapes[-1]
        return math.ceil((last.start_s + last.duration_s) * 1e6)

    def _formation_message(self, kind: str, msg, address) -> None:
        formations = self.formations
        if kind == "HELIFORM_FORMATION_SLOT":
            row = SlotRow((float(msg.north), float(msg.east), float(msg.down)), int(msg.in_neighbours),
                          bool(msg.leader_link))
            formations.add_row(msg.formation_id, msg.vehicle_id, row)
            return
        if kind == "HELIFORM_FORMATION_COMMIT":
            op = MSG.HELIFORM_FORMATION_OP_COMMIT
            try:
                change = formations.commit(msg.formation_id, msg.slot_count, msg.leader_system_id,
                                           msg.activation_time_usec, msg.transition_s, self.clock_us,
                                           self._transition_end_us())
            except FormationRefusedError as refusal:
                self._formation_ack(msg, address, op, refusal)
                return
            # subscribe to new in-neighbours now, so their states flow before the activation time
            self.link.subscribe([int(j) + 1 for j in change.graph.in_neighbours(self.index)])
            self._formation_ack(msg, address, op, None, change)
            if change is formations.pending:
                self.log(f"formation {change.formation_id} pending, in force at {change.activation_us / 1e6:.3f} s")
        elif kind == "HELIFORM_FORMATION_CANCEL":
            op = MSG.HELIFORM_FORMATION_OP_CANCEL
            try:
                formations.cancel(msg.formation_id)
            except FormationRefusedError as refusal:
                self._formation_ack(msg, address, op, refusal)
                return
            self._formation_ack(msg, address, op, None)

    def _formation_ack(self, msg, address, op: int, refusal: FormationRefusedError | None,
                       change: FormationChange | None = None) -> None:
        """HELIFORM_FORMATION_ACK to the requester; a refusal also goes out as a STATUSTEXT."""
        if refusal is None:
            result, reason, detail = MSG.MAV_RESULT_ACCEPTED, MSG.HELIFORM_FORMATION_REASON_NONE, 0
        else:
            result, reason, detail = MSG.MAV_RESULT_DENIED, refusal.reason, refusal.detail
            self.errors["commands_refused"] += 1
        activation = change.activation_us if change is not None else 0
        if refusal is not None:  # the reason first: a GCS holding the ACK has its text too
            self.statustext(str(refusal), MSG.MAV_SEVERITY_WARNING)
        self.gcs.send(MSG.MAVLink_heliform_formation_ack_message(
            msg.formation_id, op, result, reason, detail, activation, msg.get_srcSystem(), msg.get_srcComponent()),
            to=address)

    def _activate_due_formation(self, t_us: int) -> None:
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

    def _formation_status(self):
        """HELIFORM_FORMATION_STATUS now (definitions in docs/protocol.md)."""
        t_us = self.clock_us
        t = t_us * 1e-6
        delta, _, _ = self.slots.sample(t)
        slot = delta[self.index]
        flags = 0
        error = math.nan
        leader = self.link.latest(self.fleet.leader_system_id)
        if leader is not None:
            fields = leader.sample.fields
            ahead_s = (t_us - leader.sample.t_us) * 1e-6
            p0 = fields[0:3] + fields[3:6] * ahead_s
            error = float(np.linalg.norm(self.x[0:3] - p0 - slot))
            if abs(ahead_s) <= 1.0:
                flags |= MSG.HELIFORM_FORMATION_FLAGS_LEADER_HEARD
        age_max_us = 0
        for sender in self._waited_ids():
            last = self.link.latest(sender)
            age_max_us = max(age_max_us, 2**62 if last is None else t_us - last.sample.t_us)
        if age_max_us <= self.controller.outer_us:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_NEIGHBOURS_FRESH
        outer, inner = self.controller.outer, self.controller.inner
        outer_d = inner_d = math.nan
        observers = isinstance(outer, FormationLaw) and isinstance(inner, AttitudeController)
        if observers and self.controller.config.use_observer:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_OBSERVERS_ENABLED
            outer_d, inner_d = float(np.linalg.norm(outer.d_hat)), float(np.linalg.norm(inner.d_hat))
            if math.isfinite(outer_d):
                flags |= MSG.HELIFORM_FORMATION_FLAGS_OUTER_OBSERVER_OK
            if math.isfinite(inner_d):
                flags |= MSG.HELIFORM_FORMATION_FLAGS_INNER_OBSERVER_OK
        consensus = math.nan
        if self.modes.mode == Mode.FORMATION and isinstance(outer, FormationLaw):
            consensus = float(np.linalg.norm(outer.errors[0:3]))
        pending = self.formations.pending
        if pending is not None:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_PENDING
        if self._transition_end_us() > t_us:
            flags |= MSG.HELIFORM_FORMATION_FLAGS_TRANSITION
        return MSG.MAVLink_heliform_formation_status_message(
            t_us, self.formations.active_id, 0 if pending is None else pending.formation_id,
            0 if pending is None else pending.activation_us, error, consensus, outer_d, inner_d, *slot,
            mask_of(self.neighbour_ids), min(65535, age_max_us // 1000), flags, len(self.neighbour_ids),
            1 if self.uses_leader else 0, int(self.modes.mode))

    # -- telemetry -------------------------------------------------------------------------
    def heartbeat_modes(self) -> tuple[int, int, int]:
        base = MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.modes.armed:
            base |= MSG.MAV_MODE_FLAG_SAFETY_ARMED
        status = MSG.MAV_STATE_ACTIVE if self.modes.armed else MSG.MAV_STATE_STANDBY
        if not self.plant.up:
            status = MSG.MAV_STATE_CRITICAL if self.modes.armed else MSG.MAV_STATE_UNINIT
        return base, int(self.modes.mode), status

    def telemetry(self, msg_id: int, time_boot_ms: int):
        x = self.x
        if msg_id == MSG.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS:
            return self._formation_status()
        if msg_id == MSG.MAVLINK_MSG_ID_ATTITUDE:
            return MSG.MAVLink_attitude_message(time_boot_ms, *x[6:9], *x[9:12])
        if msg_id == MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return MSG.MAVLink_local_position_ned_message(time_boot_ms, *x[0:6])
        if msg_id == MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self.global_position(time_boot_ms, x[0:3], x[3:6], x[8])
        if msg_id == MSG.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            return self._timing_values(time_boot_ms)
        if msg_id == MSG.MAVLINK_MSG_ID_SYS_STATUS:
            pc = self.plant.counters
            errors = (pc.malformed + pc.bad_crc + pc.rejected + pc.stale + self.gcs.counters.malformed
                      + self.gcs.counters.refused_signing)
            sensors = MSG.MAV_SYS_STATUS_SENSOR_3D_GYRO | MSG.MAV_SYS_STATUS_SENSOR_GPS
            health = sensors if self.plant.up else 0
            return MSG.MAVLink_sys_status_message(
                sensors, sensors, health, self.load_permille, 0, -1, -1, 0, min(errors, 65535),
                min(self.overruns, 65535), min(self.neighbour_waits_failed, 65535),
                min(self.link.counters().rejected_total, 65535), min(self.errors["commands_refused"], 65535))
        return None

    def _timing_values(self, time_boot_ms: int) -> list:
        """NAMED_VALUE_FLOAT: loop jitter p99 (us, wall) and overruns per loop, skipped states."""
        values = []
        for key, timing in self.loop_timing.items():
            summary = timing.summary()
            jitter = summary["jitter_p99_us"]
            values.append((f"{key.upper()[:3]}_JIT99", math.nan if jitter is None else jitter))
            values.append((f"{key.upper()[:3]}_OVRN", float(summary["overruns"])))
        values.append(("SKIPPED", float(self.skipped_states)))
        values.append(("SIGN_REF", float(self.gcs.counters.refused_signing)))
        return [MSG.MAVLink_named_value_float_message(time_boot_ms, name.encode(), value) for name, value in values]

    def warm_up(self) -> None:
        """Compile (or load from the cache) every kernel of the controller before joining the lockstep.

        A first call compiles for seconds; in lockstep the world would time out waiting for it.
        """
        scratch = self._new_controller()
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
        try:
            self.link.close()
        finally:
            super().close()


