"""Fleet runs that several system test modules read."""

from __future__ import annotations

import random

import pytest

from tests.support import fleet_up

LAYOUT_S = 15.0  # simulated s the second and third layouts fly


@pytest.fixture(scope="session")
def paper_fleet_runs(tmp_path_factory) -> list:
    """The paper scenario as a lockstep fleet (``heli-fleet up``) in three process layouts: one
    heli-fcs per vehicle (30 s); two vehicles per process, the first with the leader (fcs.host);
    all four and the leader in one process (one shared plant connection; busy polling, which
    heli-fleet up chooses when the two busy processes have a core each). The other two layouts fly
    the first 15 s, the convergence and the settled formation, which must be the first run's flight
    bit for bit (tests/system/test_fleet_up.py); the first run's metrics are pinned
    (test_paper_metrics_pinned.py). Returns the three run directories."""
    offset = random.randrange(500, 880, 30)
    dirs = []
    for k, (per_process, duration) in enumerate(((1, 30.0), (2, LAYOUT_S), (4, LAYOUT_S))):
        out = tmp_path_factory.mktemp(f"up_{per_process}")
        fleet_up(out, offset + 10 * k, duration, per_process=per_process)
        dirs.append(out)
    return dirs
