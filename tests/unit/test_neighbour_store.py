"""The neighbour sample store against forged states (pure: no Zenoh, samples filed by hand)."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.neighbour_store import Plausibility, SampleStore
from fcs.state_codec import KIND_LEADER, KIND_VEHICLE, STATUS_ARMED, STATUS_IN_FORMATION, StateSample

TICK = 5000
FLYING = STATUS_ARMED | STATUS_IN_FORMATION


def state(t_us: int, p=(0.0, 0.0, -10.0), v=(1.0, 0.0, 0.0), seq: int | None = None, kind: int = KIND_VEHICLE,
          sender: int = 2, status: int = FLYING) -> StateSample:
    """A sample of a vehicle flying at ``v`` from ``p`` at t = 0 (p moved on to ``t_us``)."""
    t = t_us * 1e-6
    n = 9 if kind == KIND_VEHICLE else 10
    fields = np.zeros(n)
    fields[0:3] = np.asarray(p) + np.asarray(v) * t
    fields[3:6] = v
    fields.flags.writeable = False
    return StateSample(kind=kind, sender=sender, seq=t_us // TICK if seq is None else seq, t_us=t_us, fields=fields,
                       status=status)


def store(**kw) -> SampleStore:
    s = SampleStore(max_ahead_us=2 * TICK, plausibility=Plausibility(), **kw)
    s.add_sender(2, KIND_VEHICLE, "v/2")
    s.add_sender(100, KIND_LEADER, "leader")
    return s


def test_a_flood_of_far_future_samples_is_refused_and_cannot_evict_the_genuine_ones():
    s = store()
    s.count_published(0)  # this process is at t = 0
    s.accept(2, state(0), 0.0)
    for k in range(16):
        s.accept(2, state(10**9 + k * TICK, seq=1000 + k), 0.0)  # forged: 1000 s ahead
    s.accept(2, state(TICK, seq=1), 0.0)
    c = s.counters()
    assert (c.future, c.evicted, c.received) == (16, 0, 2)
    assert s.wait_for(0, 0.0, senders=[2]) and s.wait_for(TICK, 0.0, senders=[2])  # both genuine samples are there
    assert s.latest(2).sample.t_us == TICK


def test_a_sample_one_tick_ahead_is_inside_the_lockstep_lookahead_and_kept():
    s = store()
    s.count_published(0)
    s.accept(2, state(TICK), 0.0)
    s.accept(2, state(2 * TICK), 0.0)
    s.accept(2, state(3 * TICK), 0.0)  # beyond 2 ticks ahead
    assert (s.counters().received, s.counters().future) == (2, 1)


def test_future_samples_filed_before_this_process_had_a_time_are_dropped_at_its_first_wait():
    s = store()
    for k in range(5):
        s.accept(2, state(10**9 + k * TICK, seq=k), 0.0)  # nothing to judge by yet: filed
    s.accept(2, state(0, seq=9), 0.0)
    assert s.wait_for(0, 0.0, senders=[2])
    assert s.counters().future == 5 and not s.has(2, 10**9)


@pytest.mark.parametrize(("name", "p", "v", "refused"), [
    ("on its track", (0.0, 0.0, -10.0), (1.0, 0.0, 0.0), False),
    ("0.5 m off: estimation noise", (0.5, 0.0, -10.0), (1.0, 0.0, 0.0), False),
    ("10 m off", (10.0, 0.0, -10.0), (1.0, 0.0, 0.0), True),
    ("velocity 8 m/s off", (0.0, 0.0, -10.0), (1.0, 8.0, 0.0), True),
])
def test_a_jump_the_airframe_cannot_fly_in_one_tick_is_refused(name, p, v, refused):
    s = store()
    s.count_published(0)
    s.accept(2, state(0), 0.0)
    s.accept(2, state(TICK, p=p, v=v), 0.0)
    assert s.counters().implausible == int(refused), name
    assert s.has(2, TICK) is (not refused)
    assert s.implausible(2, 0, 2 * TICK) is refused


def test_the_genuine_sample_after_a_refused_forgery_is_accepted_and_answers_it():
    s = store()
    s.count_published(0)
    s.accept(100, state(0, kind=KIND_LEADER, sender=100), 0.0)
    s.accept(100, state(TICK, p=(10.0, 0.0, -10.0), kind=KIND_LEADER, sender=100, seq=50), 0.0)  # forged, early
    s.accept(100, state(TICK, kind=KIND_LEADER, sender=100, seq=1), 0.0)  # the leader's own
    assert s.counters().implausible == 1 and s.counters().conflicts == 0
    assert s.wait_for(TICK, 0.0, senders=[100])
    assert s.leader_array(100)[0] == pytest.approx(TICK * 1e-6)
    assert not s.implausible(100, 0, 2 * TICK)


def test_a_far_jump_becomes_plausible_when_enough_time_has_passed_to_fly_it():
    s = store(buffer_len=16)
    s.count_published(0)
    s.accept(2, state(0), 0.0)
    s.count_published(2_000_000)
    s.accept(2, state(2_000_000, p=(20.0, 0.0, -10.0)), 0.0)  # 20 m in 2 s: 30 m/s^2 allows 60 m
    assert s.counters().implausible == 0


def test_two_different_samples_for_one_sender_and_time_are_a_conflict_and_the_first_stays():
    s = store()
    s.count_published(0)
    s.accept(2, state(TICK, seq=1), 0.0)
    s.accept(2, state(TICK, seq=1), 0.0)  # the same again: a duplicate
    s.accept(2, state(TICK, p=(0.2, 0.0, -10.0), seq=7), 0.0)  # plausible, but a different state
    s.accept(2, state(TICK, seq=8, status=STATUS_ARMED), 0.0)  # the same state, another status
    c = s.counters()
    assert (c.duplicates, c.conflicts, c.received) == (1, 2, 1)
    assert s.take_conflicts() == [(2, TICK), (2, TICK)]
    assert s.take_conflicts() == []
    assert s.sample(2, TICK).fields[0] == pytest.approx(TICK * 1e-6)


def test_without_a_lookahead_and_a_plausibility_check_the_store_files_what_it_gets():
    s = SampleStore()
    s.add_sender(2, KIND_VEHICLE, "v/2")
    s.count_published(0)
    s.accept(2, state(0), 0.0)
    s.accept(2, state(10**9, p=(1e4, 0.0, 0.0)), 0.0)
    assert s.counters().received == 2


def test_a_refused_forgery_that_takes_the_next_sequence_number_does_not_make_the_genuine_sample_a_duplicate():
    s = store()
    s.count_published(0)
    s.accept(100, state(0, kind=KIND_LEADER, sender=100, seq=0), 0.0)
    s.accept(100, state(TICK, p=(0.0, 10.0, -10.0), kind=KIND_LEADER, sender=100, seq=1), 0.0)  # forged
    s.accept(100, state(TICK, kind=KIND_LEADER, sender=100, seq=1), 0.0)  # the leader's, same number
    c = s.counters()
    assert (c.implausible, c.duplicates, c.received) == (1, 0, 2)
    assert s.has(100, TICK)


class SteppingClock:
    """A wall clock that moves ``step_s`` forward at every reading, so a wait runs out after a known number of
    readings whatever the machine's speed."""

    def __init__(self, step_s: float) -> None:
        self.now, self.step_s, self.readings = 0.0, step_s, 0

    def __call__(self) -> float:
        self.now += self.step_s
        self.readings += 1
        return self.now


@pytest.mark.parametrize(("timeout_s", "step_s", "readings"), [
    (0.3, 0.1, 4),    # deadline at 0.4: readings at 0.2 and 0.3 wait on, 0.4 gives up
    (0.3, 0.31, 2),   # the first reading after the start is past the deadline
    (0.0, 0.01, 2),   # no time to wait: one look, then give up
])
def test_wait_for_gives_up_exactly_when_its_clock_passes_the_deadline_and_counts_a_timeout(timeout_s, step_s,
                                                                                          readings):
    clock = SteppingClock(step_s)
    s = store(clock=clock)
    s.accept(100, state(0, kind=KIND_LEADER, sender=100), 0.0)  # the leader is there, vehicle 2 is not
    assert not s.wait_for(0, timeout_s)
    assert (s.missing(0), s.counters().timeouts, clock.readings) == ([2], 1, readings)


def test_wait_for_returns_at_once_without_reading_the_clock_again_when_every_sample_is_there():
    clock = SteppingClock(1.0)
    s = store(clock=clock)
    s.accept(2, state(0), 0.0)
    s.accept(100, state(0, kind=KIND_LEADER, sender=100), 0.0)
    assert s.wait_for(0, 0.3)
    assert (s.counters().timeouts, clock.readings) == (0, 1)
