"""The received neighbour states: one buffer per sender, keyed by simulated time (pure code, no Zenoh).

A :class:`SampleStore` holds what a :class:`fcs.neighbours.NeighbourLink` has accepted: per
sender a small buffer of decoded samples keyed by their time ``t_us`` (lockstep mode) and the
newest sample with its arrival time (real-time mode), plus the link's counters. It decides
what a new sample is (accepted, a duplicate, out of order, stale, or pushing an old time out
of a full buffer) and answers the lockstep questions: has every sender's sample for ``t_us``
arrived (:meth:`SampleStore.wait_for`), and what are they.

All state is guarded by one condition variable, :attr:`SampleStore.cond`, which the link's
other state (sequence numbers, liveliness) shares: Zenoh's threads deliver samples and
liveliness changes concurrently, and :meth:`SampleStore.wait_for` sleeps on it (no polling).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from fcs.state_codec import KIND_LEADER, KIND_VEHICLE, LEADER_FIELDS, NEIGHBOUR_FIELDS, REASONS, StateSample

__all__ = ["DEFAULT_BUFFER_LEN", "U32", "Latest", "LinkCounters", "Plausibility", "SampleStore", "SenderBuffer"]

#: Samples kept per sender (distinct times); older times are evicted first.
DEFAULT_BUFFER_LEN = 16
#: Sequence numbers are unsigned 32-bit and wrap.
U32 = 1 << 32
_HALF = 1 << 31


@dataclass
class LinkCounters:
    """Counters of one link (a snapshot).

    Attributes
    ----------
    published : int
        Own samples put.
    received : int
        Samples accepted into a buffer.
    duplicates : int
        A sequence number seen twice in a row, or a second sample for a time already buffered
        (the first one is kept).
    out_of_order : int
        A sequence number older than the newest seen from that sender (still buffered if its
        time is new and not stale).
    stale : int
        Samples for a time before the one last waited for (dropped).
    evicted : int
        Buffered samples dropped unused because the buffer was full.
    future : int
        Samples stamped further ahead of this process's time than the lockstep allows
        (``max_ahead_us``): refused, so they can never push genuine samples out of the buffer.
    implausible : int
        Samples whose position or velocity the airframe cannot have reached from the sender's
        previous accepted state in the elapsed time (refused).
    conflicts : int
        A second, different sample for a sender and time already buffered (the first one stays;
        :meth:`SampleStore.take_conflicts` reports them).
    timeouts : int
        :meth:`NeighbourLink.wait_for` calls that returned False.
    rejected : dict of str to int
        Payloads that failed :func:`fcs.state_codec.decode`, by reason (every reason present).
    """

    published: int = 0
    received: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    stale: int = 0
    evicted: int = 0
    future: int = 0
    implausible: int = 0
    conflicts: int = 0
    timeouts: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))

    @property
    def rejected_total(self) -> int:
        """Payloads that failed to decode."""
        return sum(self.rejected.values())

    @property
    def refused_total(self) -> int:
        """Everything refused for its content: undecodable, from the future, implausible, conflicting."""
        return self.rejected_total + self.future + self.implausible + self.conflicts


@dataclass(frozen=True, eq=False)
class Latest:
    """The newest sample of one sender (real-time mode).

    Attributes
    ----------
    sample : StateSample
        The sample (``fields``, ``t_us``, ``seq``, ``status``).
    age_s : float
        Wall time since it arrived, s.
    """

    sample: StateSample
    age_s: float


class SenderBuffer:
    """What the store keeps of one sender: its samples by time, its last sequence number, its newest sample.

    Parameters
    ----------
    kind : int
        ``fcs.state_codec.KIND_VEHICLE`` or ``KIND_LEADER``.
    key : str
        The Zenoh key its samples arrive on.
    """

    __slots__ = ("buffer", "key", "kind", "last_seq", "latest", "latest_at", "refused", "trusted")

    def __init__(self, kind: int, key: str):
        self.kind = kind
        self.key = key
        self.buffer: dict[int, StateSample] = {}
        self.last_seq: int | None = None
        self.latest: StateSample | None = None
        self.latest_at = 0.0
        #: times of samples refused as implausible and not (yet) answered by an accepted one
        self.refused: dict[int, None] = {}
        #: whether the newest accepted sample is the reference of the plausibility check
        self.trusted = False


@dataclass(frozen=True)
class Plausibility:
    """What a sender's airframe can fly between two of its samples.

    A sample at ``t`` is plausible against the sender's previous accepted one (``p0``, ``v0`` at
    ``t0``, ``dt = t - t0``) when ``|p - p0 - v0 dt| <= a_max dt^2 / 2 + tolerance_m`` and
    ``|v - v0| <= a_max dt + tolerance_mps`` (Euclidean norms, NED, m and m/s).

    Attributes
    ----------
    max_accel_mps2 : float
        Largest acceleration the airframe flies, m/s^2.
    tolerance_m : float
        Allowance for estimation noise on the position, m.
    tolerance_mps : float
        Allowance on the velocity (estimation noise, a leader's path switching), m/s.
    """

    max_accel_mps2: float = 30.0
    tolerance_m: float = 1.0
    tolerance_mps: float = 5.0

    def allows(self, before: StateSample, after: StateSample) -> bool:
        """Whether ``after`` can follow ``before`` (``after.t_us > before.t_us``)."""
        dt = (after.t_us - before.t_us) * 1e-6
        p0, v0 = before.fields[0:3], before.fields[3:6]
        jump = float(np.linalg.norm(after.fields[0:3] - p0 - v0 * dt))
        dv = float(np.linalg.norm(after.fields[3:6] - v0))
        a = self.max_accel_mps2
        return jump <= 0.5 * a * dt * dt + self.tolerance_m and dv <= a * dt + self.tolerance_mps


def _same(a: StateSample, b: StateSample) -> bool:
    """Whether two samples carry the same state (status and fields, bit for bit)."""
    return a.status == b.status and a.fields.tobytes() == b.fields.tobytes()


class SampleStore:
    """Per-sender sample buffers and the link's counters, guarded by :attr:`cond` (see the module docstring).

    Parameters
    ----------
    buffer_len : int
        Distinct sample times kept per sender (>= 2: this tick and the next).
    max_ahead_us : int, optional
        Refuse samples stamped more than this ahead of this process's own time (the newest of
        its own published time and the time last waited for), microseconds. Default: no limit.
    plausibility : Plausibility, optional
        Refuse samples the sender's airframe cannot have flown to (default: no check).

    Attributes
    ----------
    cond : threading.Condition
        Guards everything here and the owning link's own shared state; notified on every
        accepted sample, liveliness change and on close.
    """

    def __init__(self, buffer_len: int = DEFAULT_BUFFER_LEN, max_ahead_us: int | None = None,
                 plausibility: Plausibility | None = None, clock: Callable[[], float] = time.monotonic):
        if buffer_len < 2:
            raise ValueError("buffer_len must be at least 2 (this tick and the next)")
        if max_ahead_us is not None and max_ahead_us < 0:
            raise ValueError("max_ahead_us must be >= 0")
        self.buffer_len = int(buffer_len)
        self.max_ahead_us = max_ahead_us
        self.plausibility = plausibility
        self._clock = clock  # wall seconds, monotonic: the waits' deadlines (injectable for tests)
        self._own_t: int | None = None  # the newest own sample's time
        self._conflicts: list[tuple[int, int]] = []  # (sender, t_us) not yet taken
        self.cond = threading.Condition(threading.Lock())
        self.senders: dict[int, SenderBuffer] = {}
        self._counters = LinkCounters()
        self._floor_t: int | None = None  # the time last waited for; older samples are stale
        self.closed = False

    # ------------------------------------------------------------------ senders

    def add_sender(self, sender: int, kind: int, key: str) -> bool:
        """Start buffering ``sender``'s samples; False if it already is.

        Raises
        ------
        RuntimeError
            The store (its link) is closed.
        """
        with self.cond:
            if self.closed:
                raise RuntimeError("link closed")
            if sender in self.senders:
                return False
            self.senders[sender] = SenderBuffer(kind, key)
            return True

    def subscribed(self) -> list[int]:
        """The senders buffered, sorted."""
        with self.cond:
            return sorted(self.senders)

    def restart_sequence(self, sender: int) -> None:
        """Forget ``sender``'s last sequence number (a restarted sender counts from 0 again).

        The caller holds :attr:`cond`.
        """
        entry = self.senders.get(sender)
        if entry is not None:
            entry.last_seq = None
            entry.trusted = False  # a restarted sender's first state is judged by nothing before it

    # ------------------------------------------------------------------ arrivals

    def reject(self, reason: str) -> None:
        """Count a payload that failed to decode, by reason."""
        with self.cond:
            self._counters.rejected[reason] += 1

    def count_published(self, t_us: int | None = None) -> None:
        """Count one own sample put (for simulated time ``t_us``: this process's time moves on)."""
        with self.cond:
            self._counters.published += 1
            if t_us is not None and (self._own_t is None or t_us > self._own_t):
                self._own_t = int(t_us)

    def _now(self) -> int | None:
        """This process's time: the newest of its own sample's and the one last waited for."""
        known = [t for t in (self._own_t, self._floor_t) if t is not None]
        return max(known) if known else None

    def accept(self, sender: int, state: StateSample, arrived: float) -> None:
        """File a decoded sample of ``sender`` that arrived at ``time.monotonic()`` = ``arrived`` (s)."""
        with self.cond:
            entry = self.senders.get(sender)
            if entry is None or self.closed:
                return
            c = self._counters
            ahead = None if entry.last_seq is None else (state.seq - entry.last_seq) % U32
            last = entry.latest
            if ahead == 0 and last is not None and last.t_us == state.t_us and _same(last, state):
                c.duplicates += 1  # the same sample again (a sequence number reused for another
                return  # time or state goes on to the checks below: it may be a forger's)
            held = entry.buffer.get(state.t_us)
            if held is not None:
                if _same(held, state):
                    c.duplicates += 1
                else:  # two different states for one instant: somebody forges
                    c.conflicts += 1
                    self._conflicts.append((sender, state.t_us))
                    self.cond.notify_all()
                return
            if self._floor_t is not None and state.t_us < self._floor_t:
                c.stale += 1
                return
            now = self._now()
            if self.max_ahead_us is not None and now is not None and state.t_us > now + self.max_ahead_us:
                c.future += 1
                return
            if not self._plausible(entry, state):
                c.implausible += 1
                entry.refused[state.t_us] = None
                while len(entry.refused) > self.buffer_len:
                    del entry.refused[next(iter(entry.refused))]
                return
            entry.refused.pop(state.t_us, None)
            entry.trusted = True
            if ahead is not None and ahead >= _HALF:
                c.out_of_order += 1
            elif ahead != 0:
                entry.last_seq = state.seq
            entry.buffer[state.t_us] = state
            if len(entry.buffer) > self.buffer_len:
                del entry.buffer[min(entry.buffer)]
                c.evicted += 1
            if entry.latest is None or state.t_us >= entry.latest.t_us:
                entry.latest = state
                entry.latest_at = arrived
            c.received += 1
            self.cond.notify_all()

    def _plausible(self, entry: SenderBuffer, state: StateSample) -> bool:
        """Whether ``state`` can follow the sender's accepted state just before it."""
        if self.plausibility is None or not entry.trusted:
            return True
        earlier = [t for t in entry.buffer if t < state.t_us]
        if earlier:
            before = entry.buffer[max(earlier)]
        elif entry.latest is not None and entry.latest.t_us < state.t_us:
            before = entry.latest
        else:
            return True  # nothing earlier to judge by (an out-of-order sample)
        return self.plausibility.allows(before, state)

    def take_conflicts(self) -> list[tuple[int, int]]:
        """The conflicts (sender, t_us) detected since the last call, oldest first."""
        with self.cond:
            taken, self._conflicts = self._conflicts, []
            return taken

    def implausible(self, sender: int, since_us: int, until_us: int) -> bool:
        """Whether a sample of ``sender`` stamped in [since_us, until_us) was refused as implausible
        and no accepted sample answered it for that time."""
        with self.cond:
            entry = self.senders.get(sender)
            return entry is not None and any(since_us <= t < until_us for t in entry.refused)

    # ------------------------------------------------------------------ lockstep

    def wait_for(self, t_us: int, timeout_s: float, lost: Callable[[int], bool] | None = None,
                 senders: Sequence[int] | None = None) -> bool:
        """Block until every sender's sample stamped exactly ``t_us`` is buffered (:meth:`NeighbourLink.wait_for`).

        Parameters
        ----------
        t_us : int
            Simulated time, microseconds; never earlier than the last call's.
        timeout_s : float
            Wall time to wait at most, s.
        lost : callable, optional
            ``lost(sender)``, called with :attr:`cond` held: give up as soon as it holds for a
            sender still missing.
        senders : sequence of int, optional
            Wait only for these senders (default: all).
        """
        t_us = int(t_us)
        deadline = self._clock() + timeout_s
        with self.cond:
            if self._floor_t is not None and t_us < self._floor_t:
                raise ValueError(f"wait_for({t_us}) after wait_for({self._floor_t}): time runs forward")
            self._floor_t = t_us
            horizon = None if self.max_ahead_us is None else max(t_us, self._own_t or t_us) + self.max_ahead_us
            for entry in self.senders.values():
                for t in [t for t in entry.buffer if t < t_us]:
                    del entry.buffer[t]
                for t in [t for t in entry.buffer if horizon is not None and t > horizon]:
                    del entry.buffer[t]  # came before this process had a time to judge it by
                    self._counters.future += 1
            while not self.closed:
                missing = [s for s, entry in self.senders.items()
                           if t_us not in entry.buffer and (senders is None or s in senders)]
                if not missing:
                    return True
                if lost is not None and any(lost(s) for s in missing):
                    break
                remaining = deadline - self._clock()
                if remaining <= 0.0:
                    break
                self.cond.wait(remaining)
            self._counters.timeouts += 1
            return False

    def wait_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Block (on :attr:`cond`) until ``condition()`` holds; False on timeout (s) or close."""
        deadline = self._clock() + timeout_s
        with self.cond:
            while not self.closed:
                if condition():
                    return True
                remaining = deadline - self._clock()
                if remaining <= 0.0:
                    return False
                self.cond.wait(remaining)
            return False

    def missing(self, t_us: int | None = None) -> list[int]:
        """Senders without a sample for ``t_us`` (default: the time last waited for)."""
        with self.cond:
            t = self._time(t_us)
            return sorted(s for s, entry in self.senders.items() if t not in entry.buffer)

    def has(self, sender: int, t_us: int | None = None) -> bool:
        """Whether ``sender``'s sample for ``t_us`` (default: the time last waited for) is buffered."""
        with self.cond:
            entry = self.senders.get(sender)
            return entry is not None and self._time(t_us) in entry.buffer

    def neighbour_array(self, ids: Sequence[int], t_us: int | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """The followers' ``(k, 9)`` states for ``t_us``, rows in the order of ``ids`` (see NeighbourLink)."""
        rows = np.empty((len(ids), NEIGHBOUR_FIELDS)) if out is None else out
        if rows.shape != (len(ids), NEIGHBOUR_FIELDS):
            raise ValueError(f"out has shape {rows.shape}, expected {(len(ids), NEIGHBOUR_FIELDS)}")
        with self.cond:
            t = self._time(t_us)
            for row, sender in enumerate(ids):
                rows[row] = self._sample(sender, t, KIND_VEHICLE).fields
        return rows

    def leader_array(self, leader_id: int, t_us: int | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """The leader's ``(10,)`` state for ``t_us`` (:meth:`NeighbourLink.leader_array`)."""
        value = np.empty(LEADER_FIELDS) if out is None else out
        with self.cond:
            value[...] = self._sample(leader_id, self._time(t_us), KIND_LEADER).fields
        return value

    def sample(self, sender: int, t_us: int | None = None) -> StateSample:
        """The buffered sample of ``sender`` for ``t_us`` (with its status and sequence number)."""
        with self.cond:
            entry = self.senders.get(sender)
            return self._sample(sender, self._time(t_us), entry.kind if entry else KIND_VEHICLE)

    def _time(self, t_us: int | None) -> int:
        if t_us is not None:
            return int(t_us)
        if self._floor_t is None:
            raise LookupError("no time given and wait_for was never called")
        return self._floor_t

    def _sample(self, sender: int, t_us: int, kind: int) -> StateSample:
        entry = self.senders.get(sender)
        if entry is None or entry.kind != kind:
            what = "the leader" if kind == KIND_LEADER else f"vehicle {sender}"
            raise LookupError(f"{what} is not subscribed")
        state = entry.buffer.get(t_us)
        if state is None:
            raise LookupError(f"no sample from {sender} for t = {t_us} us")
        return state

    # ------------------------------------------------------------------ real time

    def latest(self, sender: int) -> Latest | None:
        """The newest sample of ``sender`` (by simulated time) and its age; None if none arrived."""
        with self.cond:
            entry = self.senders.get(sender)
            if entry is None or entry.latest is None:
                return None
            return Latest(entry.latest, self._clock() - entry.latest_at)

    def latest_neighbours(self, ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """The newest ``(k, 9)`` states of followers ``ids`` (NaN if never heard) and their ``(k,)`` ages, s (inf)."""
        states = np.full((len(ids), NEIGHBOUR_FIELDS), math.nan)
        ages = np.full(len(ids), math.inf)
        for row, sender in enumerate(ids):
            last = self.latest(sender)
            if last is not None:
                states[row] = last.sample.fields
                ages[row] = last.age_s
        return states, ages

    def latest_leader(self, leader_id: int) -> tuple[np.ndarray, float]:
        """The newest leader state (NaN if none) and its age, s (inf if none)."""
        last = self.latest(leader_id)
        if last is None:
            return np.full(LEADER_FIELDS, math.nan), math.inf
        return last.sample.fields.copy(), last.age_s

    # ------------------------------------------------------------------ counters, lifetime

    def counters(self) -> LinkCounters:
        """A snapshot of the counters."""
        with self.cond:
            c = self._counters
            return LinkCounters(
                published=c.published,
                received=c.received,
                duplicates=c.duplicates,
                out_of_order=c.out_of_order,
                stale=c.stale,
                evicted=c.evicted,
                future=c.future,
                implausible=c.implausible,
                conflicts=c.conflicts,
                timeouts=c.timeouts,
                rejected=dict(c.rejected),
            )

    def close(self) -> bool:
        """Mark closed and wake every waiter; False if it already was."""
        with self.cond:
            if self.closed:
                return False
            self.closed = True
            self.cond.notify_all()
            return True
