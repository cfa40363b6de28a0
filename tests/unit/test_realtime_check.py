"""The real-time arming check's window: the share of plant states a loop skipped lately."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.realtime_check import GroundLoop, SkipWindow


def feed(window: SkipWindow, seconds: float, flown_per_s: int, skipped_per_s: int, start_s: float = 0.0,
         counts: tuple[int, int] = (0, 0), step_s: float = 0.01) -> tuple[int, int]:
    """Note ``seconds`` of steady counts every ``step_s``; return the cumulative (flown, skipped)."""
    flown, skipped = counts
    steps = round(seconds / step_s)
    for k in range(1, steps + 1):
        flown += round(flown_per_s * step_s)
        skipped += round(skipped_per_s * step_s)
        window.note(start_s + k * step_s, flown, skipped)
    return flown, skipped


@pytest.mark.parametrize(("flown_per_s", "skipped_per_s", "share"), [
    (1000, 0, 0.0),     # keeping up
    (500, 500, 0.5),    # half the states skipped
    (100, 900, 0.9),    # far behind
])
def test_a_steady_loop_reports_the_share_it_skips(flown_per_s, skipped_per_s, share) -> None:
    window = SkipWindow(window_s=2.0)
    feed(window, 5.0, flown_per_s, skipped_per_s)
    seen, span = window.fraction()
    assert seen == pytest.approx(share, abs=0.01)
    assert 2.0 <= span <= 2.2


def test_the_window_forgets_a_bad_start_once_the_loop_keeps_up() -> None:
    window = SkipWindow(window_s=2.0)
    counts = feed(window, 3.0, 100, 900)
    assert window.fraction()[0] > 0.8
    feed(window, 2.5, 1000, 0, start_s=3.0, counts=counts)
    assert window.fraction()[0] == 0.0


@pytest.mark.parametrize("seconds", [0.0, 0.3])
def test_under_half_a_second_of_history_gives_no_verdict(seconds) -> None:
    window = SkipWindow()
    feed(window, seconds, 100, 900)
    assert window.fraction() is None


def test_snapshots_are_kept_every_tenth_of_a_second_at_most() -> None:
    window = SkipWindow(window_s=2.0, every_s=0.1)
    feed(window, 10.0, 1000, 0, step_s=0.001)
    assert len(window._snapshots) <= 22


def test_the_ground_loop_makes_one_solo_controller_and_steps_it_at_the_vehicles_position() -> None:
    made, steps = [], []

    class Recorder:
        def set_solo(self, solo: bool) -> None:
            self.solo = solo

        def step(self, t_us, x, neighbours, ref) -> None:
            steps.append((t_us, neighbours, ref.copy()))

    def new() -> Recorder:
        made.append(Recorder())
        return made[-1]

    loop = GroundLoop(new)
    x = np.zeros(12)
    x[0:3], x[8] = [1.0, 2.0, -0.1], 0.5
    for t_us in (0, 1000, 2000):
        loop.step(t_us, x)
    assert len(made) == 1 and made[0].solo
    assert [s[0] for s in steps] == [0, 1000, 2000] and all(s[1] is None for s in steps)
    np.testing.assert_array_equal(steps[-1][2], [1.0, 2.0, -0.1, 0, 0, 0, 0, 0, 0, 0.5])
