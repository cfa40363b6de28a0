"""Fleet runs that several system test modules read."""

from __future__ import annotations

import random

import pytest

from tests.support import fleet_up


@pytest.fixture(scope="session")
def paper_fleet_runs(tmp_path_factory) -> list:
    """The paper scenario as a lockstep fleet (``heli-fleet up``, 30 s) three times: one heli-fcs
    per vehicle; two vehicles per process (the first with the leader; fcs.host); all four and the
    leader in one process (one shared plant connection; busy polling, which heli-fleet up chooses
    when the two busy processes have a core each). The same flight is expected, bit for bit
    (tests/system/test_fleet_up.py), and the recorded metrics (test_paper_metrics_pinned.py).
    Returns the three run directories."""
    offset = random.randrange(500, 880, 30)
    dirs = []
    for k, per_process in enumerate((1, 2, 4)):
        out = tmp_path_factory.mktemp(f"up_{per_process}")
        fleet_up(out, offset + 10 * k, 30.0, per_process=per_process)
        dirs.append(out)
    return dirs
