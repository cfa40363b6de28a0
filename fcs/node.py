"""What every heliform MAVLink node does: plant link, GCS face, telemetry scheduling.

A node (a follower's flight controller, or the virtual leader) implements the tick protocol
(:class:`fcs.tick.TickNode`) a single-threaded loop drives (:class:`fcs.host.NodeHost`, which
may serve several nodes in one process):

1. wait (select) for the plant link and the GCS socket;
2. for every state from the world: begin it (:meth:`fcs.tick.StateSteps.begin`: a follower
   publishes its own sample), run the node's control step on it and answer with
   HIL_ACTUATOR_CONTROLS for the same time (lockstep; in real time a backlog of more than
   ``CATCH_UP_STATES`` states is skipped to the newest, counted), then do what can wait until
   the world has its answer (``after_answer``: publishing under the ``previous`` neighbour
   rule);
3. for every GCS message: answer it through the node's dispatch table keyed by MAVLink
   message id (:attr:`MavlinkNode.handlers`: COMMAND_ACK for every command, PARAM_VALUE for
   every parameter request, TIMESYNC, ...);
4. send the HEARTBEAT when it is due on the wall clock (1 Hz of wall time at any lockstep
   speed: a client drops a vehicle after a few wall seconds without one), and the other
   telemetry streams that are due on the link's clock: simulated time while the
   world is stepping; the wall clock when no state has arrived for half a second and the
   plant link is down (in real time: whenever no state came), so a ground station still sees
   the telemetry of a vehicle whose plant link is down. Each stream
   comes due at its period plus a phase of its own (:data:`STREAM_PHASE_NODE_US` per system id,
   :data:`STREAM_PHASE_STREAM_US` per stream), so the nodes of one process do not all send
   their telemetry after the same state: that work is done while the world steps, and is free
   only while it is shorter than the world's step.

The heartbeat comes from this loop, never from a thread that does not know whether the
controller is healthy (conventions.md section 3).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import ClassVar, TextIO

from pymavlink.dialects.v20 import common as mavlink

from fcs.autopilot_info import autopilot_version
from fcs.gcs_link import GcsLink
from fcs.plant_link import PlantLink, PlantSample
from fcs.realtime_check import SkipWindow
from fcs.tick import Shutdown, StateSteps
from heliform import __version__
from heliform.airframe import Airframe
from heliform.fleet import Fleet
from heliform.geodesy import ned_to_geodetic
from heliform.link.endpoints import connect_endpoint
from heliform.schedule import LoopSchedule
from heliform.signing import load_signing_key

__all__ = ["MavlinkNode", "Shutdown"]

MSG = mavlink
RESULT_TEXT = {0: "accepted", 1: "temporarily rejected", 2: "denied", 3: "unsupported", 4: "failed"}

#: Default stream periods (microseconds of the link clock; the HEARTBEAT's of the wall clock);
#: MAV_CMD_SET_MESSAGE_INTERVAL changes them.
DEFAULT_STREAMS_US = {
    MSG.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000,
    MSG.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    MSG.MAVLINK_MSG_ID_ATTITUDE: 100_000,
    MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 100_000,
    MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 200_000,
    MSG.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1_000_000,  # loop timing (followers; docs/protocol.md)
}

#: Commands a client sends by itself, to poll (MAVSDK asks for AUTOPILOT_VERSION and HOME_POSITION every 2 s
#: until it has them, MAVProxy for the home every few seconds, QGroundControl for versions and cameras): a
#: refusal is answered in the COMMAND_ACK and logged once per command and message id, never a STATUSTEXT
#: (a refused command a pilot sends, arming, a mode, a takeoff, still gets its STATUSTEXT).
POLLING_COMMANDS = frozenset({
    MSG.MAV_CMD_REQUEST_MESSAGE, MSG.MAV_CMD_SET_MESSAGE_INTERVAL, MSG.MAV_CMD_GET_MESSAGE_INTERVAL,
    MSG.MAV_CMD_GET_HOME_POSITION, MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MSG.MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MSG.MAV_CMD_REQUEST_FLIGHT_INFORMATION, MSG.MAV_CMD_REQUEST_CAMERA_INFORMATION,
    MSG.MAV_CMD_REQUEST_CAMERA_SETTINGS, MSG.MAV_CMD_REQUEST_STORAGE_INFORMATION,
    MSG.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS, MSG.MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION,
    MSG.MAV_CMD_REQUEST_VIDEO_STREAM_STATUS,
})
#: At most this many distinct polling refusals are logged (then only counted: ``errors["polls_refused"]``).
POLLS_TOLD_MAX = 256
#: The older commands that ask for one message: the message each asks for (answered as MAV_CMD_REQUEST_MESSAGE).
REQUEST_COMMANDS = {
    MSG.MAV_CMD_GET_HOME_POSITION: MSG.MAVLINK_MSG_ID_HOME_POSITION,
    MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
}

#: Phase of a node's telemetry streams per system id, and of its streams one to the next, us of
#: the link clock (modulo each stream's period).
STREAM_PHASE_NODE_US = 2_500
STREAM_PHASE_STREAM_US = 1_000

#: Real time: up to this many waiting states are all flown in order (catch-up, so every loop tick
#: runs and the fixed steps of observers and filters stay true); beyond it, only the newest.
CATCH_UP_STATES = 8


#: A GCS message handler of the dispatch table: (message, sender address) -> None.
Handler = Callable[[object, tuple], None]


class MavlinkNode(StateSteps):
    """Base class of the vehicle and leader services: the tick protocol (:class:`fcs.tick.TickNode`)
    around a subclass's flight code (:class:`fcs.tick.StateSteps`).

    Parameters
    ----------
    fleet : Fleet
        The fleet file.
    system_id : int
        This node's MAVLink system id.
    airframe : Airframe
        Actuator scaling on the plant link.
    log : file, optional
        Event log (default stderr); flushed on every line.
    plant : PlantLink, optional
        The link to the world (default: the fleet's port for this system id; ``heli-fcs
        --plant`` gives another, e.g. a serial line).
    """

    mav_type = MSG.MAV_TYPE_HELICOPTER
    #: The streams this node has and their default periods (subclasses add their own).
    default_streams_us: ClassVar[dict[int, int]] = DEFAULT_STREAMS_US

    def __init__(self, fleet: Fleet, system_id: int, airframe: Airframe, log: TextIO | None = None,
                 plant: PlantLink | None = None) -> None:
        self.fleet = fleet
        self.system_id = system_id
        self.log_stream = log or sys.stderr
        if plant is None:
            endpoint = connect_endpoint(fleet.transport, fleet.world_host, fleet.plant_port(system_id))
            plant = PlantLink(endpoint, system_id, airframe)
        self.plant = plant
        endpoints = list(fleet.gcs_addresses)
        endpoints.append(("127.0.0.1", fleet.api_base_port + system_id))
        key = load_signing_key(fleet.signing_key_path) if fleet.signing_key_path is not None else None
        self.gcs = GcsLink(system_id, fleet.gcs_bind_host, endpoints, signing_key=key,
                           signing_state_path=fleet.params_dir / f"signing_{system_id}.json")
        self._setup_signing_told = 0.0  # when a refused SETUP_SIGNING was last reported (wall)
        self._refused_told = (0, 0.0)  # signing refusals last reported, and when (wall)
        self.streams_us = dict(self.default_streams_us)
        self.next_due_us: dict[int, int] = {}
        self._telemetry_due_us = 0  # link time of the next stream due (0: look at every stream)
        self._heartbeat_due = 0.0  # time.monotonic() of the next HEARTBEAT (0: at once)
        self.clock_us = 0  # the link clock
        self._clock_wall = time.monotonic()
        self._wall_base_us = 0
        self.started_wall = time.monotonic()
        self.errors: dict[str, int] = {"commands_refused": 0, "commands_unsupported": 0, "not_for_us": 0}
        self.overruns = 0
        self.skipped_states = 0  # real time: states not flown because a newer one had arrived
        #: real time: the share of states skipped lately (the arming check of fcs.realtime_check)
        self.rt_skips = SkipWindow() if fleet.clock == "realtime" else None
        self.load_permille = 0
        self.samples = 0
        self.compute_s = 0.0  # wall time in the control step of every state (neighbour waits included)
        self.running = True
        self._join_deadline = 0.0  # set by run(): after it, connect even if not every member is up
        self._next_join = 0.0
        self._join_warned = False
        self._text_id = 0  # id of the last chunked STATUSTEXT
        self.last_state_us: int | None = None  # time of the last state begun
        self._schedule = LoopSchedule.from_scenario(fleet.scenario)
        self._begun_s = 0.0  # wall time in the current state's work so far
        self._answer: tuple = ([0.0] * 4, False)  # the current state's (inputs, armed), for answer_state
        self.answered_at = 0.0  # time.perf_counter() when the current state's answer went out
        self._plant_lost = False  # the plant link dropped while reading: say so after the states
        self.command_origin: tuple = (None, None)  # (message, address) of the command being handled
        self._polls_told: set[tuple[int, float]] = set()  # (command, param1) of the polling refusals logged
        #: GCS messages by MAVLink message id; subclasses add theirs (:meth:`handle`). Others are ignored.
        self.handlers: dict[int, Handler] = {
            MSG.MAVLINK_MSG_ID_COMMAND_LONG: self._command,
            MSG.MAVLINK_MSG_ID_COMMAND_INT: self._command,
            MSG.MAVLINK_MSG_ID_HEARTBEAT: self._gcs_heartbeat,
            MSG.MAVLINK_MSG_ID_TIMESYNC: self._timesync,
            MSG.MAVLINK_MSG_ID_SETUP_SIGNING: self._setup_signing,
        }

    def handle(self, handler: Handler, *msg_ids: int) -> None:
        """Route the GCS messages of ``msg_ids`` to ``handler``."""
        for msg_id in msg_ids:
            self.handlers[msg_id] = handler

    # -- logging ---------------------------------------------------------------------------
    def log(self, text: str) -> None:
        self.log_stream.write(f"[{self.clock_us / 1e6:10.3f} s] sys {self.system_id}: {text}\n")
        self.log_stream.flush()

    def statustext(self, text: str, severity: int = MSG.MAV_SEVERITY_INFO) -> None:
        """Send a STATUSTEXT to the ground (and log it).

        Texts over 50 characters go out in chunks of 50 with a common ``id`` and ``chunk_seq``
        0, 1, ... (the MAVLink 2 convention GCSs reassemble); a short text has ``id`` 0.
        """
        self.log(text)
        data = text.encode("ascii", "replace")
        if len(data) <= 50:
            self.gcs.send(MSG.MAVLink_statustext_message(severity, data))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
        for seq, chunk in enumerate(chunks):
            self.gcs.send(MSG.MAVLink_statustext_message(severity, chunk, self._text_id, seq))

    def expects_state(self, t_us: int) -> bool:
        """Whether the world sends this node the state of ``t_us`` in lockstep (:mod:`heliform.schedule`)."""
        if self.fleet.exchange == "every_step":
            return True
        if self.system_id == self.fleet.leader_system_id:
            return self._schedule.leader_due(t_us)
        return self._schedule.follower_due(t_us)

    # -- what subclasses give besides their StateSteps -------------------------------------
    def heartbeat_modes(self) -> tuple[int, int, int]:  # pragma: no cover - interface
        """(base_mode, custom_mode, system_status)."""
        raise NotImplementedError

    def telemetry(self, msg_id: int, time_boot_ms: int):  # pragma: no cover - interface
        """The message (or list of messages) for stream ``msg_id`` now, or None."""
        return None

    def on_command(self, command: int, params: list[float], msg) -> tuple[int, str]:
        """Handle a COMMAND_LONG/INT not handled here; return (MAV_RESULT, reason)."""
        return MSG.MAV_RESULT_UNSUPPORTED, f"command {command} is not supported"

    def on_tick(self) -> None:
        """Called once per loop iteration (after samples and messages)."""

    def warm_up(self) -> None:
        """Called once before the loop (compile kernels, ...)."""

    def ready_to_join(self) -> bool:
        """Only once every other member of the fleet is subscribed (its liveliness token is up).

        A sample published before a subscriber is declared is lost, so nobody may join the
        lockstep (which starts when all are connected to the world) before all have subscribed.
        Subclasses keep their neighbour link in ``self.link``.
        """
        others = [i for i in [*self.fleet.system_ids, self.fleet.leader_system_id] if i != self.system_id]
        return all(self.link.alive(i) for i in others)

    def _try_join(self) -> None:
        """Connect the plant link when ready, at most every 0.5 s; say so once if it takes too long."""
        now = time.monotonic()
        if now < self._next_join:
            return
        self._next_join = now + 0.5
        overdue = now > self._join_deadline
        if (self.ready_to_join() or overdue) and self.plant.connect(0.0):
            self.log("plant link up")
            return
        if overdue and not self._join_warned:
            self._join_warned = True
            self.statustext("plant link: world not reachable", MSG.MAV_SEVERITY_CRITICAL)

    # -- the tick protocol (fcs.tick.TickNode; fcs.host.NodeHost drives one node or several) --
    def start(self, connect_timeout_s: float) -> None:
        """Before the loop: warm up, and start the clock of the join deadline."""
        self.warm_up()
        self._join_deadline = time.monotonic() + connect_timeout_s
        self.log(f"plant link: will {self.plant.endpoint.opening()}")

    def sockets(self, now: float) -> list:
        """What the loop waits on for this node at ``now`` (``time.monotonic()``): the GCS socket
        unless a flood paused it (:attr:`fcs.gcs_link.GcsLink.resume_at`) and, when up, the plant link."""
        out = [self.gcs.sock] if now >= self.gcs.resume_at else []
        if self.plant.sock is not None:
            out.append(self.plant.sock)
        return out

    def receive_states(self, readable) -> list[PlantSample]:
        """The states that arrived on the plant link (``readable``: what select returned), in order.

        With the link down, try to connect it (:meth:`_try_join`); with nothing to read, keep
        it alive. Real time, far behind: only the newest state (the skipped ones are counted).
        """
        plant = self.plant
        if plant.readable(readable):
            samples = plant.receive()
            if len(samples) > CATCH_UP_STATES and self.fleet.clock == "realtime":
                # real time, far behind: fly the newest state only; answering the older ones
                # would only delay the answer that matters (docs/hil.md)
                self.skipped_states += len(samples) - 1
                samples = samples[-1:]
            self._plant_lost = plant.sock is None
            return samples
        if plant.sock is None and self.running:
            self._try_join()
        else:
            plant.keep_alive()
        return []

    def serve_ground(self, readable) -> None:
        """Step 4, after the states: the GCS messages, the node's own tick, the telemetry that is due."""
        if self._plant_lost:
            self._plant_lost = False
            self.statustext("plant link lost", MSG.MAV_SEVERITY_CRITICAL)
        if self.gcs.sock in readable:
            for msg, address in self.gcs.receive():
                self._gcs_message(msg, address)
            self._report_signing_refusals()
        self._advance_wall_clock()
        self.on_tick()
        self._send_due_telemetry()
        self._send_due_heartbeat()

    def _report_signing_refusals(self) -> None:
        """A STATUSTEXT (and a log line) when frames were refused for their signature, at most every 10 s."""
        refused = self.gcs.counters.refused_signing
        told, when = self._refused_told
        now = time.monotonic()
        if refused > told and now - when >= 10.0:
            c = self.gcs.counters
            self._refused_told = (refused, now)
            self.statustext(f"signing on: refused {c.unsigned} unsigned and {c.bad_signature} badly signed frames",
                            MSG.MAV_SEVERITY_WARNING)

    def begin_state(self, sample: PlantSample) -> None:
        """Step 3a: the link clock moves to the state, then :meth:`begin` (the publish)."""
        started = time.perf_counter()
        if sample.t_us < self.clock_us:  # the world starts (or restarts) behind the wall-clock fallback:
            self.next_due_us.clear()  # the streams restart from this time, not from where that clock got
            self._telemetry_due_us = 0
        self.clock_us = sample.t_us
        self._clock_wall = time.monotonic()
        self.last_state_us = sample.t_us
        self.begin(sample)
        self._begun_s = time.perf_counter() - started

    def control_state(self, sample: PlantSample) -> None:
        """Step 3b: the control step (:meth:`control`) on the begun state; the answer is kept for
        :meth:`answer_state`."""
        start = time.perf_counter()
        self._answer = self.control(sample)
        self._begun_s += time.perf_counter() - start

    def answer_state(self, sample: PlantSample) -> None:
        """Step 3c: the answer to the world, and the state's accounting (:attr:`answered_at`)."""
        start = time.perf_counter()
        u, armed = self._answer
        self.plant.send_controls(sample.t_us, u, armed)
        self.answered_at = time.perf_counter()
        spent = self._begun_s + self.answered_at - start
        self.samples += 1
        self.compute_s += spent
        if self.rt_skips is not None:
            self.rt_skips.note(time.monotonic(), self.samples, self.skipped_states)
        permille = 1000 * spent / 1e-3
        self.load_permille = int(permille) if permille < 1000 else 1000
        if spent > 1e-3:
            self.overruns += 1

    def after_state(self) -> None:
        """Step 3d, after the answer (and, in a process of several nodes, after all their answers:
        the world waits for every one of them): :meth:`after_answer`, then the telemetry that is due."""
        self.after_answer()
        self._send_due_telemetry()

    def _advance_wall_clock(self) -> None:
        """With no state for 0.5 s, let the link clock follow the wall clock (heartbeats go on);
        in lockstep only while the plant link is down: with it up the link clock is the world's,
        and a world that holds (waiting for a participant, or at a mission gate) holds it."""
        now = time.monotonic()
        if self.fleet.clock == "lockstep" and self.plant.sock is not None:
            self._clock_wall = now
            return
        if now - self._clock_wall > 0.5:
            self.clock_us += int((now - self._clock_wall) * 1e6)
            self._clock_wall = now

    def _send_due_telemetry(self) -> None:
        t = self.clock_us
        if t < self._telemetry_due_us:  # nothing due yet (checked at every state: keep it cheap)
            return
        boot_ms = t // 1000
        earliest = None
        for k, (msg_id, period) in enumerate(self.streams_us.items()):
            if period <= 0 or msg_id == MSG.MAVLINK_MSG_ID_HEARTBEAT:  # the heartbeat: on the wall clock
                continue
            due = self.next_due_us.get(msg_id, 0)
            if t >= due:
                phase = (self.system_id * STREAM_PHASE_NODE_US + k * STREAM_PHASE_STREAM_US) % period
                due = self.next_due_us[msg_id] = ((t - phase) // period + 1) * period + phase
                self._send_telemetry(self.telemetry(msg_id, boot_ms))
            earliest = due if earliest is None else min(earliest, due)
        self._telemetry_due_us = earliest if earliest is not None else 1 << 62

    def _send_due_heartbeat(self) -> None:
        """The HEARTBEAT at its period of wall time (1 s by default), however fast the link clock runs:
        MAVSDK drops a system after 3 wall s without one, so at 0.3x a simulated 1 Hz would flap."""
        period = self.streams_us.get(MSG.MAVLINK_MSG_ID_HEARTBEAT, 0)
        now = time.monotonic()
        if period <= 0 or now < self._heartbeat_due:
            return
        # the next one a period after this one was due (no drift), or after now when far behind
        self._heartbeat_due = max(self._heartbeat_due + period * 1e-6, now + 0.5 * period * 1e-6)
        self._send_telemetry(self._heartbeat())

    def _send_telemetry(self, msg, to: tuple[str, int] | None = None) -> None:
        """Send what :meth:`telemetry` gave (a message, a list of them, or None: nothing) to the
        stream's addresses, or only to ``to``."""
        for one in msg if isinstance(msg, list) else [msg]:
            if one is not None:
                self.gcs.send(one, to=to)

    def _heartbeat(self):
        base_mode, custom_mode, status = self.heartbeat_modes()
        # PX4's autopilot id: how MAVSDK, QGroundControl and MAVProxy decode custom_mode (heliform.px4_mode)
        return MSG.MAVLink_heartbeat_message(
            self.mav_type, MSG.MAV_AUTOPILOT_PX4, base_mode, custom_mode, status, 3
        )

    def global_position(self, time_boot_ms: int, p_ned, v_ned, heading_rad: float):
        """GLOBAL_POSITION_INT of a local state, around the fleet's home (flat earth)."""
        f = self.fleet
        lat, lon, alt = ned_to_geodetic(p_ned, f.home_lat_deg, f.home_lon_deg, f.home_alt_m)
        heading = round(math.degrees(heading_rad) % 360.0 * 100) % 36000
        return MSG.MAVLink_global_position_int_message(
            time_boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), round(-p_ned[2] * 1000),
            *(round(v * 100) for v in v_ned), heading,
        )

    # -- GCS messages ----------------------------------------------------------------------
    def _gcs_message(self, msg, address) -> None:
        """One GCS message through the dispatch table (:attr:`handlers`)."""
        handler = self.handlers.get(msg.get_msgId())
        if handler is None:
            return
        try:
            handler(msg, address)
        except Exception as exc:  # a message must never take the node down
            self.errors["handler_errors"] = self.errors.get("handler_errors", 0) + 1
            self.log(f"error handling {msg.get_type()}: {exc!r}")

    def _gcs_heartbeat(self, msg, address) -> None:
        if msg.type == MSG.MAV_TYPE_GCS:  # not the heartbeats a hub relays from other nodes
            self.gcs.last_gcs_heartbeat = time.monotonic()

    def _timesync(self, msg, address) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.clock_us * 1000)
            self.gcs.send(MSG.MAVLink_timesync_message(now_ns, msg.ts1), to=address)

    def _setup_signing(self, msg, address) -> None:
        """SETUP_SIGNING is refused, always: the key comes from the fleet file, never from a link
        (the MAVLink spec allows it only over a secure channel; an unsigned UDP link is none). The
        refusal is counted, and logged with the sender at most every 10 s."""
        self.errors["setup_signing_refused"] = self.errors.get("setup_signing_refused", 0) + 1
        now = time.monotonic()
        if now - self._setup_signing_told >= 10.0:
            self._setup_signing_told = now
            link = "a signed" if self.fleet.signing_key_path is not None else "an unsigned"
            self.statustext(f"SETUP_SIGNING from {address[0]}:{address[1]} refused ({link} link): the key is "
                            "set by [gcs] signing_key_file only", MSG.MAV_SEVERITY_WARNING)

    def _command(self, msg, address) -> None:
        if msg.target_system not in (0, self.system_id):
            self.errors["not_for_us"] += 1
            return
        if msg.get_type() == "COMMAND_LONG":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        else:
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        command = msg.command
        self.command_origin = (msg, address)  # who asked (the audit log, a forced disarm's STATUSTEXT)
        if command == MSG.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, reason = self._set_interval(params)
        elif command == MSG.MAV_CMD_REQUEST_MESSAGE:
            result, reason = self._request_message(params, address)
        elif command in REQUEST_COMMANDS:
            result, reason = self._request_message([float(REQUEST_COMMANDS[command]), *params[1:]], address)
        elif command == MSG.MAV_CMD_GET_MESSAGE_INTERVAL:
            result, reason = self._get_interval(params, address)
        elif command in POLLING_COMMANDS:
            result, reason = MSG.MAV_RESULT_UNSUPPORTED, f"command {command} is not supported"
        else:
            result, reason = self.on_command(command, params, msg)
        if result != MSG.MAV_RESULT_ACCEPTED:
            self._refused(command, params, result, reason)
        ack = MSG.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.gcs.send(ack, to=address)

    def _refused(self, command: int, params: list[float], result: int, reason: str) -> None:
        """Count a refusal and say why: a pilot's command in a WARNING STATUSTEXT (sent before the ACK, so a
        GCS holding the ACK has its text too), a client's polling (:data:`POLLING_COMMANDS`) in the log only."""
        reason = reason or f"command {command} {RESULT_TEXT.get(result, result)}"
        if command in POLLING_COMMANDS:
            self.errors["polls_refused"] = self.errors.get("polls_refused", 0) + 1
            key = (command, params[0] if math.isfinite(params[0]) else -1.0)
            # once each (clients repeat them every few seconds), and a bounded number of them (a fuzzer's)
            if key not in self._polls_told and len(self._polls_told) < POLLS_TOLD_MAX:
                self._polls_told.add(key)
                self.log(f"{reason} (polling: answered in the ACK only, not told again)")
            return
        key = "commands_unsupported" if result == MSG.MAV_RESULT_UNSUPPORTED else "commands_refused"
        self.errors[key] += 1
        self.statustext(reason, MSG.MAV_SEVERITY_WARNING)

    def _set_interval(self, params: list[float]) -> tuple[int, str]:
        msg_id, interval = params[0], params[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval)) or msg_id != int(msg_id):
            return MSG.MAV_RESULT_DENIED, "set message interval: invalid message id or interval"
        msg_id = int(msg_id)
        if msg_id not in self.default_streams_us:
            return MSG.MAV_RESULT_DENIED, f"set message interval: message {msg_id} is not streamed"
        if interval == -1:
            self.streams_us[msg_id] = 0
        elif interval == 0:
            self.streams_us[msg_id] = self.default_streams_us[msg_id]
        elif interval < 1000 or interval > 60_000_000:
            return MSG.MAV_RESULT_DENIED, f"set message interval: {interval:g} us outside [1000, 6e7]"
        else:
            self.streams_us[msg_id] = int(interval)
        self.next_due_us[msg_id] = self.clock_us
        self._telemetry_due_us = 0
        self._heartbeat_due = 0.0 if msg_id == MSG.MAVLINK_MSG_ID_HEARTBEAT else self._heartbeat_due
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _request_message(self, params: list[float], address: tuple[str, int]) -> tuple[int, str]:
        """MAV_CMD_REQUEST_MESSAGE: the message goes to the requester only (the link it was asked on)."""
        msg_id = params[0]
        if not math.isfinite(msg_id) or msg_id != int(msg_id):
            return MSG.MAV_RESULT_DENIED, "request message: invalid message id"
        msg_id = int(msg_id)
        if msg_id == MSG.MAVLINK_MSG_ID_HEARTBEAT:
            msg = self._heartbeat()
        elif msg_id == MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            msg = autopilot_version(self.fleet.name, self.system_id, __version__)
        else:
            msg = self.telemetry(msg_id, self.clock_us // 1000)
        if msg is None:
            return MSG.MAV_RESULT_DENIED, f"request message: {msg_id} not available"
        self._send_telemetry(msg, to=address)
        return MSG.MAV_RESULT_ACCEPTED, ""

    def _get_interval(self, params: list[float], address: tuple[str, int]) -> tuple[int, str]:
        """MAV_CMD_GET_MESSAGE_INTERVAL: MESSAGE_INTERVAL to the requester (us; -1 off, 0 not a stream of this node)."""
        msg_id = params[0]
        if not math.isfinite(msg_id) or msg_id != int(msg_id) or not 0 <= msg_id < 1 << 16:
            return MSG.MAV_RESULT_DENIED, "get message interval: invalid message id"
        period = self.streams_us.get(int(msg_id))
        interval = 0 if period is None else (period if period > 0 else -1)
        self.gcs.send(MSG.MAVLink_message_interval_message(int(msg_id), interval), to=address)
        return MSG.MAV_RESULT_ACCEPTED, ""

    def close(self) -> None:
        self.running = False
        self.plant.close()
        self.gcs.close()
        self.log_stream.flush()
