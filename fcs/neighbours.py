"""The neighbour-state layer over Eclipse Zenoh: share your state, get your neighbours' states.

One :class:`NeighbourLink` per process (a follower or the leader). It opens one Zenoh session
(client mode by default, connecting to the fleet's routers, scouting off) and uses three kinds
of key under the fleet prefix ``heliform/<fleet>``::

    heliform/<fleet>/vehicle/<id>/state    a follower's state (fcs.state_codec, 92 bytes)
    heliform/<fleet>/leader/state          the leader's state (100 bytes)
    heliform/<fleet>/alive/<id>            liveliness token of every process (followers and leader)

Lockstep rule (``clock = "lockstep"``): at an outer tick ``t_us`` every process first publishes
its own state for ``t_us`` (:meth:`~NeighbourLink.publish`), then waits for a sample stamped
exactly ``t_us`` from every sender it subscribed to (:meth:`~NeighbourLink.wait_for`), then
reads them (:meth:`~NeighbourLink.neighbour_array`, :meth:`~NeighbourLink.leader_array`). The
world does not advance past ``t_us`` until every vehicle has answered, so nobody can be more
than one tick ahead; a sample that arrives early (for ``t_us`` + one tick) waits in a small
per-sender buffer keyed by time and is never used for ``t_us``. Real-time mode
(``clock = "realtime"``) reads the newest sample and its age instead
(:meth:`~NeighbourLink.latest`).

Startup: :meth:`~NeighbourLink.subscribe` declares the subscribers first and the liveliness token
after them. Declarations travel in order over the one link to the router, so a publisher that
sees a subscriber's token knows that subscriber's subscriptions are in place. Samples published
before that are lost, by design of pub/sub: before the first tick every process must
:meth:`~NeighbourLink.wait_alive` for every process that subscribes to it (simplest: every
other process of the fleet, followers and leader). Waiting for your *in*-neighbours is not
enough: it is the publisher that has to know its subscribers exist.

Callbacks run on Zenoh's threads; all shared state is guarded by one condition variable, on
which :meth:`~NeighbourLink.wait_for` sleeps (no polling).

This module is the Zenoh wiring; the parts are :mod:`fcs.neighbour_keys` (the key layout),
:mod:`fcs.neighbour_store` (the per-sender buffers, the lockstep waits and the counters) and
:mod:`fcs.neighbour_liveliness` (the liveliness tokens: loss detection).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import zenoh

from fcs.neighbour_keys import alive_key, leader_key, vehicle_key
from fcs.neighbour_liveliness import Liveliness, LivelinessTracker
from fcs.neighbour_store import DEFAULT_BUFFER_LEN, U32, Latest, LinkCounters, Plausibility, SampleStore
from fcs.shared_session import SharedSession
from fcs.state_codec import KIND_LEADER, KIND_VEHICLE, DecodeError, StateSample, decode, encode_leader, encode_vehicle
from heliform.protocol import DEFAULT_LEADER_SYSTEM_ID
from heliform.zenoh_config import DEFAULT_LEASE_MS, lockstep_publisher_options, zenoh_config

if TYPE_CHECKING:
    from heliform.fleet import Fleet
    from heliform.zenoh_security import SessionSecurity

__all__ = [
    "DEFAULT_BUFFER_LEN",
    "DEFAULT_LEADER_ID",
    "DEFAULT_LEASE_MS",
    "Latest",
    "LinkCounters",
    "Liveliness",
    "NeighbourLink",
    "Plausibility",
    "alive_key",
    "leader_key",
    "vehicle_key",
    "zenoh_config",
]

#: The leader's system id when no fleet file says otherwise (``[leader] system_id``).
DEFAULT_LEADER_ID = DEFAULT_LEADER_SYSTEM_ID


class NeighbourLink:
    """One process's view of the shared states (see the module docstring).

    Parameters
    ----------
    system_id : int
        Own system id: a follower 1..n, or the leader's id (then this link publishes leader
        samples on the leader key).
    fleet : Fleet, optional
        Gives the key prefix (``fleet.key_prefix()``), the routers (``fleet.zenoh_connect``) and
        the leader's id. Explicit arguments below override it.
    prefix : str, optional
        Key prefix, e.g. ``"heliform/demo"`` (required without ``fleet``).
    connect : sequence of str, optional
        Endpoints to connect to (required in client mode without ``fleet``).
    leader_id : int, optional
        The leader's system id (default ``fleet.leader_system_id``, else 100).
    mode : {"client", "peer"}
        Client (the deployment: every process connects to the routers) or peer (tests, two
        processes without a router; give ``listen`` on one side).
    listen : sequence of str
        Endpoints to listen on (peer mode).
    lease_ms : int
        Transport lease, ms (see :func:`zenoh_config`).
    connect_timeout_s : float
        How long to retry when no router answers yet, s (0: fail at once).
    buffer_len : int
        Distinct sample times kept per sender.
    max_ahead_us : int, optional
        Refuse samples stamped more than this ahead of this process's own time, microseconds
        (:class:`fcs.neighbour_store.SampleStore`; default: no limit).
    plausibility : Plausibility, optional
        Refuse samples the sender cannot have flown to from its previous state (default: no check).
    security : SessionSecurity, optional
        Credentials and CA this session presents (:mod:`heliform.zenoh_security`). Default:
        the fleet's ``[zenoh.security]`` for this process's user (``vehicle<id>`` or
        ``leader``), none without a fleet.
    session : SharedSession, optional
        Use this session, shared with the other nodes of the process, instead of opening one
        (:mod:`fcs.shared_session`: samples among them are delivered in-process, the rest of
        the fleet's through Zenoh). The link does not close it. The session's own settings
        stand: ``mode``, ``listen``, ``lease_ms``, ``connect_timeout_s`` and ``security`` are
        then ignored.

    Raises
    ------
    zenoh.ZError
        No router answered within ``connect_timeout_s`` (or it refused the credentials or the
        TLS handshake), or a listen endpoint is in use.
    heliform.config.ConfigError
        The fleet's security files for this process are missing or malformed.
    """

    def __init__(
        self,
        system_id: int,
        fleet: Fleet | None = None,
        *,
        prefix: str | None = None,
        connect: Sequence[str] | None = None,
        leader_id: int | None = None,
        mode: str = "client",
        listen: Sequence[str] = (),
        lease_ms: int = DEFAULT_LEASE_MS,
        connect_timeout_s: float = 5.0,
        buffer_len: int = DEFAULT_BUFFER_LEN,
        security: SessionSecurity | None = None,
        session: SharedSession | None = None,
        max_ahead_us: int | None = None,
        plausibility: Plausibility | None = None,
    ):
        if mode not in ("client", "peer"):
            raise ValueError(f"mode {mode!r}: a NeighbourLink is a client or a peer")
        store = SampleStore(buffer_len, max_ahead_us, plausibility)  # checks buffer_len
        if prefix is None:
            if fleet is None:
                raise ValueError("give a fleet or a key prefix")
            prefix = fleet.key_prefix()
        if connect is None:
            connect = fleet.zenoh_connect if fleet is not None else ()
        if mode == "client" and not connect:
            raise ValueError("a client needs connect endpoints")
        if leader_id is None:
            leader_id = fleet.leader_system_id if fleet is not None else DEFAULT_LEADER_ID
        if not 1 <= system_id <= 0xFFFF:
            raise ValueError(f"system id {system_id} outside 1..65535")
        self.system_id = int(system_id)
        self.prefix = prefix.rstrip("/")
        self.leader_id = int(leader_id)
        self.is_leader = self.system_id == self.leader_id
        self.buffer_len = int(buffer_len)
        self._kind = KIND_LEADER if self.is_leader else KIND_VEHICLE
        self._encode = encode_leader if self.is_leader else encode_vehicle
        self._own_key = leader_key(self.prefix) if self.is_leader else vehicle_key(self.prefix, self.system_id)

        self._store = store
        self._cond = store.cond  # also guards the sequence number and the liveliness tracker
        self._announce_lock = threading.Lock()
        self._live = LivelinessTracker()
        self._subscribers: list[zenoh.Subscriber] = []  # in the order declared
        self._seq = 0
        self._token = None

        self._shared = session
        self._local_callbacks: list[tuple[str, object]] = []  # (key, callback) given to the shared session
        if session is None:
            if security is None and fleet is not None and fleet.zenoh_security is not None:
                from heliform.zenoh_security import node_user

                security = fleet.zenoh_security.node_session(node_user(self.system_id, self.leader_id))
            config = zenoh_config(
                mode, listen=listen, connect=connect, lease_ms=lease_ms, connect_timeout_s=connect_timeout_s,
                security=security,
            )
            self._session = zenoh.open(config)
        else:
            self._session = session.session
        # with a shared session, Zenoh carries samples to and from other processes only
        self._origin = zenoh.Locality.REMOTE if session is not None else zenoh.Locality.ANY
        try:
            self._publisher = self._session.declare_publisher(
                self._own_key, allowed_destination=self._origin, **lockstep_publisher_options())
            self._live_sub = self._session.liveliness().declare_subscriber(
                alive_key(self.prefix, "*"), self._on_liveliness, history=True
            )
        except BaseException:
            if self._shared is None:
                self._session.close()
            raise

    # ------------------------------------------------------------------ declarations

    def subscribe(self, ids: Sequence[int], leader: bool = False) -> None:
        """Declare which senders this process needs, then announce it (liveliness token).

        Parameters
        ----------
        ids : sequence of int
            Follower system ids (the in-neighbours).
        leader : bool
            Also subscribe to the leader's state.

        Notes
        -----
        May be called again to add senders; :meth:`wait_for` waits for all of them.
        """
        wanted = [(int(i), KIND_VEHICLE, vehicle_key(self.prefix, int(i))) for i in ids]
        if leader:
            wanted.append((self.leader_id, KIND_LEADER, leader_key(self.prefix)))
        for sender, kind, key in wanted:
            if sender == self.system_id:
                raise ValueError(f"system id {sender} is this process")
            if not self._store.add_sender(sender, kind, key):
                continue
            self._subscribers.append(self._session.declare_subscriber(
                key, lambda s, sender=sender, kind=kind: self._on_sample(sender, kind, s), allowed_origin=self._origin
            ))
            if self._shared is not None:
                def local(payload: bytes, sample: StateSample, sender: int = sender, kind: int = kind) -> None:
                    self._on_payload(sender, kind, payload, time.monotonic(), sample)

                self._shared.subscribe_local(key, local)
                self._local_callbacks.append((key, local))
        self.announce()

    def announce(self) -> None:
        """Declare this process's liveliness token ``<prefix>/alive/<id>`` (idempotent)."""
        with self._announce_lock:  # not the condition's lock: Zenoh may call back while declaring
            if self._token is not None or self._store.closed:
                return
            self._token = self._session.liveliness().declare_token(alive_key(self.prefix, self.system_id))

    @property
    def subscribed(self) -> list[int]:
        """System ids this link waits for (the leader's included if subscribed), sorted."""
        return self._store.subscribed()

    # ------------------------------------------------------------------ publishing

    def publish(self, t_us: int, fields: np.ndarray, status: int = 0) -> None:
        """Put this process's state for simulated time ``t_us``.

        Parameters
        ----------
        t_us : int
            Simulated time of the state, microseconds.
        fields : (9,) or (10,) array_like of float
            A follower's p_ned (m), v_ned (m/s), commanded acceleration (m/s^2); or the leader's
            p_ned, v_ned, a_ned and heading (rad).
        status : int
            Status bits (``fcs.state_codec.STATUS_*``).

        Raises
        ------
        ValueError
            Wrong number of fields, a NaN or infinite field, unknown status bits (nothing is
            sent and the sequence number does not move).
        RuntimeError
            The link is closed.
        """
        if self._token is None:
            self.announce()
        with self._cond:
            if self._store.closed:
                raise RuntimeError("link closed")
            seq = self._seq
            payload = self._encode(self.system_id, seq, int(t_us), fields, status)  # raises before seq moves
            self._seq = (seq + 1) % U32
        self._publisher.put(payload)
        if self._shared is not None:  # the co-hosted subscribers get the sample as decoding would give it
            values = np.array(fields, dtype=np.float64)
            values.flags.writeable = False
            sample = StateSample(kind=self._kind, sender=self.system_id, seq=seq, t_us=int(t_us), fields=values,
                                 status=status)
            self._shared.deliver(self._own_key, payload, sample)
        self._store.count_published(int(t_us))

    # ------------------------------------------------------------------ callbacks (Zenoh threads)

    def _on_sample(self, sender: int, kind: int, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        self._on_payload(sender, kind, sample.payload.to_bytes(), time.monotonic())

    def _on_payload(self, sender: int, kind: int, payload: bytes, arrived: float,
                    state: StateSample | None = None) -> None:
        """A sample on ``sender``'s key (a Zenoh thread, or in-process from a shared session, which
        hands over the publisher's ``state`` too: the decoding of ``payload``)."""
        if state is None:
            try:
                state = decode(payload, key_sender=sender, kind=kind)
            except DecodeError as exc:
                self._store.reject(exc.reason)
                return
        self._store.accept(sender, state, arrived)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        try:
            sender = int(str(sample.key_expr).rsplit("/", 1)[1])
        except (IndexError, ValueError):
            return
        if sender == self.system_id:
            return
        now = time.monotonic()
        present = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            self._live.update(sender, present, now)
            if not present:
                self._store.restart_sequence(sender)  # a restarted sender counts from 0 again
            self._cond.notify_all()

    # ------------------------------------------------------------------ lockstep

    def wait_for(self, t_us: int, timeout_s: float, give_up_on_lost: bool = False,
                 senders: Sequence[int] | None = None) -> bool:
        """Block until every subscribed sender's sample stamped exactly ``t_us`` has arrived.

        Parameters
        ----------
        t_us : int
            Simulated time, microseconds. Calls must not go back in time: samples for earlier
            times are dropped from the buffers (and later arrivals for them counted ``stale``).
        timeout_s : float
            Wall time to wait at most, s.
        give_up_on_lost : bool
            Also return False as soon as a sender that is still missing has lost its liveliness
            token (a dead neighbour cannot answer; waiting out the timeout would only delay the
            caller's own answer to the world).

        Returns
        -------
        bool
            True when all are there; False on timeout (see :meth:`missing`), on a lost sender
            (with ``give_up_on_lost``) or when closed.
        senders : sequence of int, optional
            Wait only for these subscribed senders (system ids; the leader's included), e.g.
            the neighbours a degraded graph still has. Default: every subscribed sender.
        """
        return self._store.wait_for(t_us, timeout_s, self._live.lost if give_up_on_lost else None, senders)

    def missing(self, t_us: int | None = None) -> list[int]:
        """Subscribed senders without a sample for ``t_us`` (default: the time last waited for)."""
        return self._store.missing(t_us)

    def has(self, sender: int, t_us: int | None = None) -> bool:
        """Whether ``sender``'s sample for ``t_us`` (default: the time last waited for) is buffered."""
        return self._store.has(sender, t_us)

    def neighbour_array(self, ids: Sequence[int], t_us: int | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """The followers' states for ``t_us``, one row per id, in the order of ``ids``.

        Parameters
        ----------
        ids : sequence of int
            Subscribed follower ids.
        t_us : int, optional
            Simulated time, microseconds (default: the time last waited for).
        out : (k, 9) float64 ndarray, optional
            Filled in place and returned.

        Returns
        -------
        (k, 9) float64 ndarray
            p_ned (m), v_ned (m/s), commanded acceleration (m/s^2), bit-exact as published.

        Raises
        ------
        LookupError
            A sender has no sample for ``t_us`` (or is not subscribed).
        """
        return self._store.neighbour_array(ids, t_us, out)

    def leader_array(self, t_us: int | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """The leader's state for ``t_us`` (default: the time last waited for).

        Returns
        -------
        (10,) float64 ndarray
            p_ned (m), v_ned (m/s), a_ned (m/s^2), heading (rad), bit-exact as published.

        Raises
        ------
        LookupError
            No leader sample for ``t_us`` (or the leader is not subscribed).
        """
        return self._store.leader_array(self.leader_id, t_us, out)

    def sample(self, sender: int, t_us: int | None = None) -> StateSample:
        """The buffered sample of ``sender`` for ``t_us`` (with its status and sequence number)."""
        return self._store.sample(sender, t_us)

    def take_conflicts(self) -> list[tuple[int, int]]:
        """Conflicts detected since the last call: (sender, t_us) that got two different samples."""
        return self._store.take_conflicts()

    def implausible(self, sender: int, since_us: int, until_us: int) -> bool:
        """Whether ``sender``'s sample for a time in [since_us, until_us) was refused as implausible
        (and no plausible one came for that time)."""
        return self._store.implausible(sender, since_us, until_us)

    # ------------------------------------------------------------------ real time

    def latest(self, sender: int) -> Latest | None:
        """The newest sample of ``sender`` (by simulated time) and its age; None if none arrived."""
        return self._store.latest(sender)

    def latest_neighbours(self, ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """The newest states of followers ``ids`` and their ages.

        Returns
        -------
        states : (k, 9) float64 ndarray
            Rows in the order of ``ids``; NaN for a sender never heard from.
        ages_s : (k,) float64 ndarray
            Wall time since each row's sample arrived, s; inf for a sender never heard from.
        """
        return self._store.latest_neighbours(ids)

    def latest_leader(self) -> tuple[np.ndarray, float]:
        """The newest leader state (NaN if none) and its age, s (inf if none)."""
        return self._store.latest_leader(self.leader_id)

    # ------------------------------------------------------------------ liveliness, counters

    def liveliness(self) -> dict[int, Liveliness]:
        """Every other process whose token this link has seen, by system id."""
        with self._cond:
            return self._live.snapshot()

    @property
    def liveliness_version(self) -> int:
        """A number that changes whenever a liveliness token of another process comes or goes."""
        return self._live.version

    def alive(self, sender: int) -> bool:
        """Whether ``sender``'s liveliness token is present."""
        with self._cond:
            return self._live.alive(sender)

    def wait_alive(self, ids: Sequence[int], timeout_s: float) -> bool:
        """Block until every process in ``ids`` has its liveliness token up (or timeout, s)."""
        return self._store.wait_until(lambda: self._live.all_alive(ids), timeout_s)

    def wait_lost(self, sender: int, timeout_s: float) -> bool:
        """Block until ``sender``'s token is deleted (or timeout, s); True if it is lost."""
        return self._store.wait_until(lambda: self._live.lost(sender), timeout_s)

    def counters(self) -> LinkCounters:
        """A snapshot of the counters."""
        return self._store.counters()

    # ------------------------------------------------------------------ lifetime

    @property
    def closed(self) -> bool:
        return self._store.closed

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent); wakes any waiter."""
        if not self._store.close():
            return
        if self._shared is None:
            self._session.close()  # undeclares the token (peers see it deleted at once), subscribers, publisher
            return
        for key, callback in self._local_callbacks:
            self._shared.unsubscribe_local(key, callback)
        for entity in [self._token, self._publisher, self._live_sub,
                       *self._subscribers]:
            if entity is not None:
                with contextlib.suppress(zenoh.ZError):
                    entity.undeclare()

    def __enter__(self) -> NeighbourLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        role = "leader" if self.is_leader else "vehicle"
        return f"NeighbourLink({role} {self.system_id} on {self.prefix!r}, senders {self.subscribed})"
