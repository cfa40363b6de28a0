"""The formation reference clamped to the envelope (fcs.formation_clamp): implied points below the floor, above the
ceiling or past the fence are moved to the limit and stopped there; inside, the inputs come back untouched."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.envelope import Envelope
from fcs.formation_clamp import clamp_formation_inputs

ENVELOPE = Envelope(alt_min_m=1.0, alt_max_m=120.0, max_hor_dist_m=1000.0)
#: slots of three followers: 0 two metres below the leader, 1 level with it, 2 five metres north
DELTA = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])


def _leader(p, v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([*p, *v, *a, 0.3])


def test_inside_the_envelope_the_same_arrays_come_back() -> None:
    leader = _leader([0.0, 0.0, -10.0], [1.0, 0.0, -0.5])
    neighbours = np.array([[5.0, 0.0, -10.0, 1.0, 0.0, 0.0, 0.0, 0.0, -9.81]])
    out_nb, out_leader, clamped = clamp_formation_inputs(ENVELOPE, DELTA, 0, [2], neighbours, leader)
    assert out_nb is neighbours and out_leader is leader and clamped == 0


def test_a_leader_that_would_put_the_slot_below_the_floor_is_raised_to_it_and_stopped_vertically() -> None:
    # the leader descends to 2.5 m: slot 0 (2 m below) would be at 0.5 m, under GF_ALT_MIN 1 m
    leader = _leader([3.0, 4.0, -2.5], [1.0, 2.0, 0.8], [0.1, 0.2, 0.3])
    _, out, clamped = clamp_formation_inputs(ENVELOPE, DELTA, 0, [], None, leader)
    assert clamped == 1
    np.testing.assert_array_equal(out[0:3], [3.0, 4.0, -3.0])  # slot then at exactly 1 m
    np.testing.assert_array_equal(out[3:9], [1.0, 2.0, 0.0, 0.1, 0.2, 0.0])  # horizontal motion kept
    assert out[9] == 0.3 and leader[2] == -2.5  # heading kept, the input untouched


def test_a_neighbour_falling_under_the_floor_is_held_at_the_floor_for_the_follower() -> None:
    # follower 1 (level with the leader) hears follower 0 (slot 2 m lower) at 0.2 m, falling at 3 m/s:
    # it implies follower 1 at 2.2 m (fine); follower 0 hearing follower 1 at 2.5 m implies 0.5 m (clamped)
    neighbours = np.array([[0.0, 0.0, -2.5, 0.5, 0.0, 3.0, 0.0, 0.0, -9.81]])
    out, _, clamped = clamp_formation_inputs(ENVELOPE, DELTA, 0, [1], neighbours, None)
    assert clamped == 1
    np.testing.assert_array_equal(out[0], [0.0, 0.0, -3.0, 0.5, 0.0, 0.0, 0.0, 0.0, -9.81])


@pytest.mark.parametrize(("p", "expected"), [
    ([0.0, 0.0, -130.0], [0.0, 0.0, -120.0]),  # ceiling
    ([1200.0, 0.0, -10.0], [995.0, 0.0, -10.0]),  # fence: slot 2 is 5 m further north, so the leader stops at 995
])
def test_the_ceiling_and_the_fence_bound_the_implied_point(p, expected) -> None:
    _, out, clamped = clamp_formation_inputs(ENVELOPE, DELTA, 2, [], None, _leader(p, [1.0, 0.0, -1.0]))
    assert clamped == 1
    np.testing.assert_allclose(out[0:3], expected, atol=1e-9)
