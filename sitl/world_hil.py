"""The world's HIL face: the participants' links, their sockets, and waiting for their answers.

One :class:`sitl.hil_link.HilLink` per participant (followers, then the leader), all polled on
one thread with a wake-up socket (:meth:`HilFace.stop` from a signal handler or another thread).
A poll waits at most :data:`POLL_MAX_S`, so a world waiting for a slow controller still serves
its loop (progress, stop requests) every second.
"""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from heliform.busy_poll import wait_readable
from heliform.fleet import Fleet
from heliform.link.endpoints import SerialEndpoint, listen_endpoint
from heliform.link_budget import check_budget, fleet_link_budget
from sitl.contact_motion import contact_motion
from sitl.fleet import FleetPlant
from sitl.hil_link import HilLink
from sitl.hil_messages import (
    MSG_HIL_GPS,
    MSG_HIL_SENSOR,
    MSG_HIL_STATE_QUATERNION,
    Home,
    encode_hil_gps_fix,
    encode_hil_sensor_reading,
)
from sitl.sensors import FleetSensors
from sitl.world_gcs import CRITICAL, GcsStream
from sitl.world_participants import Participant, label

__all__ = ["HilFace"]

_ZERO_ROW = [0.0] * 12
#: Longest wait of one poll, s: the world's loop comes round at least this often.
POLL_MAX_S = 1.0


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


class HilFace:
    """The participants' HIL links of one world, polled together.

    Parameters
    ----------
    fleet : Fleet
        Ports, transport, listen host, message rates, ``[world] leader``.
    vehicles : list of int
        The followers' system ids, in plant-row order.
    plant : FleetPlant
        The world's plant (the states the ticks carry).
    home : Home
        The geodetic origin of the HIL messages.
    g : float
        Gravity for the sensors' specific force, m/s^2.
    gcs : GcsStream
        The world's GCS stream (heartbeat on every poll, announcements).
    log : callable
        ``log(text)``.
    serial_links : dict of int -> SerialEndpoint
        Participants on a serial line (checked against the link budget, ``LinkBudgetError``).
    sensors : FleetSensors, optional
        The followers' sensor models (a scenario whose ``[sensors] profile`` is not ``truth``):
        ``HIL_SENSOR`` and ``HIL_GPS`` then carry their readings (:meth:`send_ticks`,
        :meth:`preroll`) instead of the exact values at the fleet's ``hil_sensor_hz``/``hil_gps_hz``.

    Attributes
    ----------
    participants : list of Participant
        The followers, then the leader (if ``[world] leader``).
    lockstep : list of Participant
        Those the clock waits for (``flying``).
    rejoining : bool
        A dropped participant's controller is up again (taken back at the next step).
    running : bool
        The world is stepping (a link coming up is then a controller up *again*).
    stopping : bool
        :meth:`stop` was called.
    wait_s : float
        Wall seconds spent blocked in :meth:`poll`.
    """

    def __init__(self, fleet: Fleet, vehicles: list[int], plant: FleetPlant, home: Home, g: float,
                 gcs: GcsStream, log: Callable[[str], None], serial_links: dict[int, SerialEndpoint],
                 sensors: FleetSensors | None = None) -> None:
        self.fleet = fleet
        self.sensors = sensors
        self._sensed_us = -1  # the last lockstep time the sensors were read at
        self._imu_prev = np.empty_like(plant.x)  # the true states at that time (sitl.contact_motion)
        self.plant = plant
        self.home = home
        self.gcs = gcs
        self.log = log
        self.participants: list[Participant] = []
        ids = [(i, "follower", row) for row, i in enumerate(vehicles)]
        if fleet.world_leader:
            ids.append((fleet.leader_system_id, "leader", None))
        unknown = sorted(set(serial_links) - {sid for sid, _, _ in ids})
        if unknown:
            raise ValueError(f"--vehicle-link for system ids {unknown}: the fleet has {[sid for sid, _, _ in ids]}")
        if serial_links:
            budget = fleet_link_budget(fleet)
            for endpoint in serial_links.values():
                check_budget(budget, endpoint)  # LinkBudgetError (a ValueError) with the numbers
        self._links: dict[int, HilLink] = {}  # by system id: who may ride on another's connection
        for sid, role, row in ids:
            port = fleet.plant_port(sid)
            endpoint = serial_links.get(sid) or listen_endpoint(fleet.transport, fleet.world_listen_host, port)
            self._links[sid] = link = HilLink(sid, endpoint, home=self.home, g=g, name=label(role, sid), port=port,
                                              on_change=self._sockets_changed, on_up=self._link_up, log=self.log,
                                              peers=self._links)
            self.participants.append(Participant(sid, role, row, link))
        self._by_link = {p.link: p for p in self.participants}
        self.lockstep: list[Participant] = []
        self.rejoining = False
        self.running = False
        self.stopping = False
        self.wait_s = 0.0
        self._sensor = _Schedule(max(1, round(1e6 / fleet.hil_sensor_hz)))
        self._gps = _Schedule(max(1, round(1e6 / fleet.hil_gps_hz)))
        self._state = _Schedule(max(1, round(1e6 / fleet.hil_state_hz)))
        self._rlist: list[socket.socket] | None = None
        self._owners: dict[socket.socket, HilLink | None] = {}
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None

    # -- sockets -----------------------------------------------------------------------------------
    def open(self) -> None:
        """Bind every link and the wake-up socket pair; OSError names the participant and the port
        (the caller closes on error)."""
        for p in self.participants:
            try:
                p.link.open()
            except OSError as exc:
                where = f"{self.fleet.transport} {self.fleet.world_listen_host}:{p.link.port}"
                raise OSError(exc.errno, f"{p.label}: cannot listen on {where}: {exc.strerror or exc}") from None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._rlist = None

    def close(self) -> None:
        """Close every link and the wake-up sockets (idempotent)."""
        for p in self.participants:
            p.link.close()
        for s in (self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._wake_r = self._wake_w = None
        self._rlist = None

    def stop(self) -> None:
        """Set :attr:`stopping` and wake a blocked :meth:`poll` (safe from a signal handler or another thread)."""
        self.stopping = True
        w = self._wake_w
        if w is not None:
            with contextlib.suppress(OSError):
                w.send(b"x")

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

    def poll(self, timeout: float, spin_s: float = 0.0) -> None:
        """Wait up to ``timeout`` s for input and handle it (polling without sleeping for the first
        ``spin_s``: :mod:`heliform.busy_poll`), at most :data:`POLL_MAX_S`."""
        now = time.perf_counter()
        timeout = min(timeout, POLL_MAX_S)
        rlist = self._rlist if self._rlist is not None else self._rebuild()
        for p in self.lockstep:
            if p.link.has_backlog:
                p.link.flush()
        try:
            ready = wait_readable(rlist, max(0.0, timeout), spin_s)
        except (OSError, ValueError):  # a socket closed under us: rebuild next time
            self._rlist = None
            ready = []
        self.wait_s += time.perf_counter() - now
        owners = self._owners
        for s in ready:
            link = owners.get(s)
            if link is not None:
                link.on_readable(s)
            elif s is self._wake_r:
                with contextlib.suppress(OSError):
                    s.recv(4096)

    def sleep_until(self, target: float) -> None:
        """Serve the links until ``time.perf_counter() >= target`` or :meth:`stop`; a world already
        late still reads what has arrived, so a stalled world catches up on fresh inputs."""
        polled = False
        while not self.stopping:
            now = time.perf_counter()
            if now >= target:
                if not polled:
                    self.poll(0.0)
                return
            self.poll(target - now)
            polled = True

    def wait_answers(self, due: list[Participant], timeout: float, spin_s: float) -> list[Participant] | None:
        """Serve the links until every one of ``due`` has answered its tick, for ``timeout`` wall s at most.

        Returns
        -------
        list of Participant or None
            ``[]`` when all answered, the late ones at the deadline, None on :meth:`stop`.
        """
        deadline = time.perf_counter() + timeout
        while due:
            late = [p for p in due if not p.link.answered]
            if not late:
                break
            if self.stopping:  # SIGINT/SIGTERM while waiting: end without this step
                return None
            now = time.perf_counter()
            if now >= deadline:
                return late
            self.poll(deadline - now, spin_s)
        return []

    # -- messages ----------------------------------------------------------------------------------
    def announce(self, text: str, exclude: Participant | None = None) -> None:
        """Log ``text`` and send it as a CRITICAL STATUSTEXT to the GCS and every other link."""
        self.log(text)
        self.gcs.statustext(text)
        for p in self.participants:
            if p is not exclude and p.link.connected:
                p.link.statustext(CRITICAL, text)

    def _link_up(self, link: HilLink) -> None:
        p = self._by_link[link]
        if self.running:
            self.log(f"{p.label}: controller up again at t={self.plant.t:.3f} s")
            if p in self.lockstep and not link.answered and p.last_tick:
                link.send(p.last_tick)  # it missed this step's messages
            elif p.status == "dropped":
                self.rejoining = True  # taken back at the next step (sitl.world_stepping.Stepper._admit_rejoined)
        else:
            self.log(f"{p.label}: up (HEARTBEAT seen)")

    # -- modelled sensors -----------------------------------------------------------------------
    def _sensor_frames(self, p: Participant, tau_us: int, x, a_ned) -> list[bytes]:
        """Read ``p``'s sensors at ``tau_us`` (sensors' clock): its ``HIL_GPS`` (when a fix is
        delivered) and ``HIL_SENSOR`` frames (none of those it turned off)."""
        r = self.sensors.read(p.row, tau_us, x, a_ned)
        link = p.link
        parts = []
        if r.fix is not None and link.sends(MSG_HIL_GPS):
            f = r.fix
            parts.append(encode_hil_gps_fix(link.mav, tau_us, f.p_ned, f.v_ned, f.eph_m, f.epv_m, f.fix_type,
                                            f.satellites, self.home))
        if link.sends(MSG_HIL_SENSOR):
            parts.append(encode_hil_sensor_reading(link.mav, tau_us, r.accel, r.gyro, r.mag, r.baro_m, self.home))
        return parts

    def preroll(self) -> None:
        """Before the first step: the sensors' pre-roll (``sitl.sensors.FleetSensors``), every
        follower held at its start state at rest, sent as ``HIL_GPS``/``HIL_SENSOR`` only (no
        ``ODOMETRY``, no answers awaited) so the controllers' estimators align before t = 0."""
        sensors = self.sensors
        if sensors is None:
            return
        still = np.zeros(3)
        followers = [p for p in self.participants if p.row is not None]
        out: dict[int, list[bytes]] = {p.system_id: [] for p in followers}
        for tau_us in range(0, sensors.preroll_us, sensors.inner_us):
            for p in followers:
                out[p.system_id] += self._sensor_frames(p, tau_us, self.plant.x[p.row], still)
        for p in followers:
            if out[p.system_id]:
                p.link.send(b"".join(out[p.system_id]), len(out[p.system_id]))
        self.log(f"sensors ({sensors.profile.name}): {sensors.preroll_us / 1e6:g} s pre-roll sent, "
                 f"IMU every {sensors.inner_us} us")

    def send_ticks(self, t_us: int, expect: int | None, due: list[Participant]) -> None:
        """Send every one of ``due`` its messages for ``t_us`` (those of its rates that are due),
        expecting the answer stamped ``expect`` (None: any)."""
        plant = self.plant
        sensors = self.sensors
        sensed = sensors is not None and t_us % sensors.inner_us == 0 and t_us != self._sensed_us
        if sensors is None:
            sensor = self._sensor.due(t_us)
            gps = self._gps.due(t_us)
        else:
            sensor = gps = False
        state = self._state.due(t_us)
        a_rows = None
        exact = (sensor or state) and any(p.link.sends(MSG_HIL_SENSOR) or p.link.sends(MSG_HIL_STATE_QUATERNION)
                                          for p in due if p.row is not None)
        if sensed or exact:
            d = plant.derivative_now()
            a = d[:, 3:6]
            a[plant.on_ground] = 0.0  # the ground holds it: no acceleration
            x = plant.x
            if sensed:  # what the ground did since the last sample, as the IMUs integrate it
                if self._sensed_us >= 0:
                    x = contact_motion(x, self._imu_prev, (t_us - self._sensed_us) * 1e-6, plant.touched, a)
                self._imu_prev[:] = plant.x
                plant.touched[:] = False
            a_rows = a.tolist()
        rows = plant.x.tolist()
        frames: dict[int, list[bytes]] = {}
        if sensed:  # every follower's sensors are read at every IMU sample, due or not (their streams)
            self._sensed_us = t_us
            tau_us = t_us + sensors.preroll_us
            for p in self.participants:
                if p.row is not None:  # rows of arrays: a list would cost the IMU kernel numba's slow typing
                    frames[p.system_id] = self._sensor_frames(p, tau_us, x[p.row], a[p.row])
        for p in due:  # a shared connection takes its links' messages of this tick in one write
            p.link.cork()
        for p in due:
            link = p.link
            link.expect(expect)
            if p.row is None:
                p.last_tick = link.tick(t_us, _ZERO_ROW)
            else:
                p.last_tick = link.tick(t_us, rows[p.row], a_rows[p.row] if a_rows else None,
                                        sensor=sensor, gps=gps, state=state, before=frames.get(p.system_id, ()))
        for p in due:
            p.link.uncork()
