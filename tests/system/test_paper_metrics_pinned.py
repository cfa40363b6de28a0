"""The paper scenario's metrics, in process and as a lockstep fleet, bit for bit as recorded.

``tests/data/paper_metrics.json`` holds the ``metrics`` of ``report.json`` from ``heli-fleet sim --scenario
paper`` and ``heli-fleet up --scenario paper --speed max`` as they were before the code was reorganised by
role (commit 97f5fa1). A change that moves any of them is a change of behaviour, not of structure: it has to
say so and record new figures here.
"""

from __future__ import annotations

import json
import random

import pytest

from heliform import jit
from tests.support import ROOT

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="recorded with the numba kernels")

PINNED = json.loads((ROOT / "tests" / "data" / "paper_metrics.json").read_text())


@pytest.mark.parametrize(("runner", "args"), [
    ("sim", ["sim", "--scenario", "paper", "--no-plots", "--quiet"]),
    ("up", ["up", "--scenario", "paper", "--no-plots", "--speed", "max"]),
])
def test_the_paper_runs_give_the_recorded_metrics_bit_for_bit(runner, args, run_cli, tmp_path):
    out = tmp_path / runner
    offset = ["--port-offset", str(random.randrange(100, 2000))] if runner == "up" else []
    done = run_cli("gcs_tools.cli.fleet", *args, *offset, "--out", str(out), timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    metrics = json.loads((out / "report.json").read_text())["metrics"]
    assert metrics == PINNED[runner]
